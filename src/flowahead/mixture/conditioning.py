"""Gaussian mixture regression: conditioning the mixture on chosen input dimensions.

For inputs x (indices I) and outputs y (indices O), component j gives
h_j(x) ~ pi_j N(x; mu_j^I, C_j^II) and y | x, j ~ N(mu_j^O + B_j (x - mu_j^I), S_j) with
B_j = C_j^OI (C_j^II)^-1 and S_j = C_j^OO - B_j C_j^IO. These per-component factors cost
O(D^3), so they are cached: the marginal ones ((C^II)^-1, log|C^II|) per input set, the
conditional ones (B, S, S^-1, log|S|) per (input, output) pair, and recomputed only for the
components that changed since (each component carries a stamp of its last change): an
online learner changes a few components per sample.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from flowahead.errors import DataError, InvalidParameterError
from flowahead.mixture.kernels import coordinate_bounds
from flowahead.mixture.numerics import (
    LOG_2PI,
    log_gaussian,
    log_student,
    normalise_log,
    regularised_precision,
    select_by_mass,
    student_cdf_pairs,
    symmetrise,
)
from flowahead.mixture.screening import NEGLIGIBLE_LOG, keep_mask, worth_screening
from flowahead.mixture.store import ComponentStore
from flowahead.mixture.validation import (
    as_samples,
    check_index_list,
    check_indices,
    check_probability,
)

Arrays = dict[str, np.ndarray | None]

_MAX_CACHED = 8  # distinct input sets (and input/output pairs) kept
_ROW_CHUNK_ELEMENTS = 2_000_000  # bounds the (n, K, d) temporaries of queries
_FACTOR_CHUNK_ELEMENTS = 4_000_000  # bounds the (m, D, D) temporaries when refactoring
#: p(j | x) below this share of the largest is left out of marginal CDFs.
NEGLIGIBLE_POSTERIOR = 1e-12


@dataclass(frozen=True)
class SlopePrior:
    """A common linear regression that every component's own regression is shrunk toward.

    Component j's slope B_j, fitted on its accumulated posterior sp_j, becomes
    B_j + s_j (B0 - B_j) with s_j = strength / (sp_j + strength): the posterior mean of a
    slope whose prior is B0 with the weight of ``strength`` pairs. A young component
    (a few pairs in tens of input dimensions) regresses like B0 around its own centre, an
    old one keeps its own slope. With an ``intercept`` c0 the prior is the whole line
    y = c0 + B0 x, and the component's level is shrunk with the same share: its output
    mean mu_j^O moves to mu_j^O + s_j (c0 + B0 mu_j^I - mu_j^O), so that its prediction is
    (1 - s_j) (mu_j^O + B_j (x - mu_j^I)) + s_j (c0 + B0 x). A component made of a pair or
    two then predicts mostly the line, not that pair's outcome. The component's centre in
    x, its probability given x and its conditional covariance are unchanged.

    Parameters
    ----------
    slope : ndarray (len(output_idx), len(input_idx))
        B0, e.g. the slope of one linear regression over all the data.
    strength : float
        Its weight, in pairs (0: the components' own regressions).
    intercept : ndarray (len(output_idx),), optional
        c0, that regression's intercept (None: the slopes alone are shrunk).

    Examples
    --------
    >>> p = SlopePrior(np.ones((1, 1)), 3.0)
    >>> p.shares(np.array([1.0, 3.0, 297.0]))
    array([0.75, 0.5 , 0.01])
    """

    slope: np.ndarray
    strength: float
    intercept: np.ndarray | None = None

    def __post_init__(self) -> None:
        slope = np.asarray(self.slope, dtype=np.float64)
        if slope.ndim != 2 or not np.isfinite(slope).all():
            raise DataError(f"slope must be a finite 2-D array, got shape {slope.shape}")
        if not (np.isfinite(self.strength) and self.strength >= 0):
            raise InvalidParameterError(
                f"strength must be finite and at least 0, got {self.strength}"
            )
        if self.intercept is not None:
            c0 = np.asarray(self.intercept, dtype=np.float64)
            if c0.shape != (slope.shape[0],) or not np.isfinite(c0).all():
                raise DataError(
                    f"intercept must be finite with shape ({slope.shape[0]},), got {c0.shape}"
                )
            object.__setattr__(self, "intercept", c0)
        object.__setattr__(self, "slope", slope)
        object.__setattr__(self, "strength", float(self.strength))

    def shares(self, sp: np.ndarray) -> np.ndarray:
        """s_j = strength / (sp_j + strength) for accumulated posteriors ``sp``."""
        return self.strength / (sp + self.strength)

    def check(self, dy: int, dx: int) -> None:
        if self.slope.shape != (dy, dx):
            raise DataError(
                f"slope prior must have shape (outputs, inputs) = ({dy}, {dx}), "
                f"got {self.slope.shape}"
            )


def chosen_components(store: ComponentStore, mass_threshold: float | None) -> np.ndarray:
    """Rows of the largest components holding ``mass_threshold`` of the prior mass."""
    if mass_threshold is not None:
        mass_threshold = check_probability("mass_threshold", mass_threshold, allow_one=True)
    return select_by_mass(store.sp[: store.k], mass_threshold)


@dataclass
class _Entry:
    """Cached per-component arrays: ``buffers`` have room for more rows than ``ids``."""

    ids: np.ndarray
    stamps: np.ndarray
    buffers: dict[str, np.ndarray]

    @property
    def arrays(self) -> Arrays:
        return {name: buf[: self.ids.size] for name, buf in self.buffers.items()}


class _RowCache:
    """Per-component arrays derived from the covariances, kept aligned with the components.

    ``get`` recomputes only the rows whose component changed (stamp) or is new (id). New
    components (creations) come last, as ids increase along rows, so they are appended in
    place (buffers grow by doubling); after merges and pruning the others are re-aligned.
    """

    def __init__(self, store: ComponentStore):
        self.store = store
        self._entries: OrderedDict[Any, _Entry] = OrderedDict()

    def get(self, key: Any, compute: Callable[[np.ndarray], Arrays]) -> Arrays:
        store = self.store
        ids, stamps = store.ids[: store.k], store.stamp[: store.k]
        entry = self._entries.get(key)
        if entry is None:
            fresh = compute(np.arange(store.k))
            entry = _Entry(ids.copy(), stamps.copy(), {n: v.copy() for n, v in fresh.items()})
        elif ids.size >= entry.ids.size and np.array_equal(ids[: entry.ids.size], entry.ids):
            self._update_and_append(entry, ids, stamps, compute)
        else:
            entry = self._realign(entry, ids, stamps, compute)
        self._entries[key] = entry
        self._entries.move_to_end(key)
        while len(self._entries) > _MAX_CACHED:
            self._entries.popitem(last=False)
        return entry.arrays

    @staticmethod
    def _update_and_append(entry: _Entry, ids, stamps, compute) -> None:
        """Same components plus possibly new ones at the end: refresh and append in place."""
        old = entry.ids.size
        rows = np.concatenate(
            [np.flatnonzero(entry.stamps != stamps[:old]), np.arange(old, ids.size)]
        )
        if rows.size == 0:
            return
        fresh = compute(rows)
        for name, buf in entry.buffers.items():
            if buf.shape[0] < ids.size:  # grow by doubling: appends cost O(1) amortised
                grown = np.empty((max(ids.size, 2 * buf.shape[0]), *buf.shape[1:]), buf.dtype)
                grown[:old] = buf[:old]
                entry.buffers[name] = buf = grown
            buf[rows] = fresh[name]
        entry.ids, entry.stamps = ids.copy(), stamps.copy()

    @staticmethod
    def _realign(old: _Entry, ids, stamps, compute) -> _Entry:
        reusable = np.zeros(ids.size, dtype=bool)
        pos = np.zeros(ids.size, dtype=np.intp)
        if old.ids.size:
            pos = np.minimum(np.searchsorted(old.ids, ids), old.ids.size - 1)
            reusable = (old.ids[pos] == ids) & (old.stamps[pos] == stamps)
        fresh_rows = np.flatnonzero(~reusable)
        fresh = compute(fresh_rows)
        buffers = {}
        for name, values in old.arrays.items():
            new = np.empty((ids.size, *values.shape[1:]), values.dtype)
            new[reusable] = values[pos[reusable]]
            new[fresh_rows] = fresh[name]
            buffers[name] = new
        return _Entry(ids.copy(), stamps.copy(), buffers)


def _in_chunks(store: ComponentStore, rows: np.ndarray, fn: Callable[[np.ndarray], Arrays]):
    """``fn`` over bounded chunks of ``rows``, results concatenated along rows."""
    step = max(1, _FACTOR_CHUNK_ELEMENTS // (store.dim * store.dim))
    if rows.size <= step:
        return fn(rows)
    parts = [fn(rows[start : start + step]) for start in range(0, rows.size, step)]
    return {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}


def _levels(
    mean_in: np.ndarray, mean_out: np.ndarray, sp: np.ndarray, prior: SlopePrior | None
) -> np.ndarray:
    """Components' output means (m, dy), with a prior intercept shrunk toward the prior's
    line at their input means (m, dx): mu^O + s_j (c0 + B0 mu^I - mu^O); ``sp`` (m,)."""
    if prior is None or prior.strength == 0.0 or prior.intercept is None:
        return mean_out
    line = prior.intercept + mean_in @ prior.slope.T
    return mean_out + prior.shares(sp)[:, None] * (line - mean_out)


def _shrunk(own: Any, err: np.ndarray, sp: np.ndarray, prior: SlopePrior | None) -> Any:
    """B (x - mu^I) given ``own`` = B_j (x - mu^I) and ``err`` = x - mu^I (..., dx): with a
    prior, (1 - s_j) B_j (x - mu^I) + s_j B0 (x - mu^I), ``sp`` broadcast against ``own``."""
    if prior is None or prior.strength == 0.0:
        return own
    s = prior.shares(sp)
    return (1.0 - s) * own + s * np.matmul(err, prior.slope.T)


class ConditionerCache:
    """Conditioning factors of one component store for its recently used input / output splits.

    With ``screen``, ``predict`` and ``predict_proba`` of one row skip the components that
    a bound shows to be negligible (see ``_screen``).
    """

    def __init__(self, store: ComponentStore):
        self.store = store
        self._marginals = _RowCache(store)
        self._conditionals = _RowCache(store)
        self._checked: dict[Any, Any] = {}  # validated index lists, by content

    def _indices(self, *lists: Any) -> Any:
        """check_indices / check_index_list, remembered by content: a control loop passes
        the same index lists every tick, and validating them costs more than a lookup."""
        arrays = [np.asarray(idx) for idx in lists]
        key = tuple((a.dtype.str, a.shape, a.tobytes()) for a in arrays)
        found = self._checked.get(key)
        if found is None:
            dim = self.store.dim
            if len(arrays) == 2:
                found = check_indices(arrays[0], arrays[1], dim)
            else:
                found = check_index_list("input_idx", arrays[0], dim)
            if len(self._checked) >= 4 * _MAX_CACHED:
                self._checked.clear()
            self._checked[key] = found
        return found

    # ------------------------------------------------------------------ factors

    def _whole_block(self, idx: np.ndarray) -> int | None:
        """The block whose indices are exactly ``idx`` (same order), if any."""
        store = self.store
        if len(store.blocks) == 1:
            return None
        for b, block in enumerate(store.blocks):
            if np.array_equal(block, idx):
                return b
        return None

    def marginal(self, in_idx: np.ndarray) -> Arrays:
        """(C^II)^-1 and log|C^II| of every component, up to date."""
        store = self.store
        block = self._whole_block(in_idx)
        if block is not None:  # block mode, inputs = one block: the tracked precision itself
            return {
                "prec_in": store.prec[block][: store.k],
                "logdet_in": store.logdet[block][: store.k],
            }

        def compute(rows: np.ndarray) -> Arrays:
            def part(chunk: np.ndarray) -> Arrays:
                cov = store.assemble("cov", chunk)[:, in_idx[:, None], in_idx[None, :]]
                _, prec, logdet = regularised_precision(cov)
                return {"prec_in": prec, "logdet_in": logdet}

            return _in_chunks(store, rows, part)

        return self._marginals.get(tuple(in_idx.tolist()), compute)

    def conditional(self, in_idx: np.ndarray, out_idx: np.ndarray, marginal: Arrays) -> Arrays:
        """B, S, S^-1 and log|S| of every component, up to date (``marginal`` must be).

        In block mode with inputs and outputs two whole blocks, B = 0 (``gain`` None) and S
        is the output block itself.
        """
        store = self.store
        b_in, b_out = self._whole_block(in_idx), self._whole_block(out_idx)
        if b_in is not None and b_out is not None:
            k = store.k
            return {
                "gain": None,
                "cov_out": store.cov[b_out][:k],
                "prec_out": store.prec[b_out][:k],
                "logdet_out": store.logdet[b_out][:k],
            }

        def compute(rows: np.ndarray) -> Arrays:
            def part(chunk: np.ndarray) -> Arrays:
                cov = store.assemble("cov", chunk)
                c_out_in = cov[:, out_idx[:, None], in_idx[None, :]]
                c_out = cov[:, out_idx[:, None], out_idx[None, :]]
                gain = np.matmul(c_out_in, marginal["prec_in"][chunk])
                cov_out = symmetrise(c_out - np.matmul(gain, np.swapaxes(c_out_in, 1, 2)))
                _, prec_out, logdet_out = regularised_precision(cov_out)
                return {
                    "gain": gain,
                    "cov_out": cov_out,
                    "prec_out": prec_out,
                    "logdet_out": logdet_out,
                }

            return _in_chunks(store, rows, part)

        key = (tuple(in_idx.tolist()), tuple(out_idx.tolist()))
        return self._conditionals.get(key, compute)

    # ------------------------------------------------------------------ queries

    def _responsibilities(
        self, X: np.ndarray, in_idx: np.ndarray, chosen: np.ndarray, marginal: Arrays, dy: int
    ) -> Iterator[tuple[slice, np.ndarray, np.ndarray, np.ndarray]]:
        """Chunks of (rows, x - mu^I (m, n, dx), unnormalised log h (n, m), the squared
        Mahalanobis distance of x under each input marginal (n, m)) over ``chosen``.

        Component-major layout: ``err @ P`` is one matrix product per component (BLAS-3 over
        the rows of a batch) instead of one matrix-vector product per row and component.
        """
        store = self.store
        pick = slice(None) if chosen.size == store.k else chosen
        prec_in, logdet_in = marginal["prec_in"][pick], marginal["logdet_in"][pick]
        mu_in = store.mean[: store.k][pick][:, in_idx]
        log_w = np.log(store.sp[: store.k][pick])
        step = max(1, _ROW_CHUNK_ELEMENTS // (chosen.size * (in_idx.size + dy)))
        for start in range(0, X.shape[0], step):
            err = X[None, start : start + step, :] - mu_in[:, None, :]
            d2 = np.einsum("knd,knd->nk", err, np.matmul(err, prec_in))
            log_h = log_w + log_gaussian(d2, logdet_in, in_idx.size)
            yield slice(start, start + step), err, log_h, d2

    def _variance_factor(self, d2: np.ndarray, chosen: np.ndarray, on: bool) -> np.ndarray:
        """1 + (1 + d2) / sp_j per row and chosen component (n, m), or 1 when not ``on``.

        The prediction variance of a least-squares line fitted on n points, at an input
        whose squared Mahalanobis distance from their mean is d2 (under their covariance),
        is the residual variance times 1 + (1 + d2) / n: the line's own uncertainty. A
        component is such a local regression fitted on its accumulated posterior sp_j.
        """
        if not on:
            return np.ones_like(d2)
        return 1.0 + (1.0 + d2) / self.store.sp[chosen][None, :]

    def _screen(
        self, X: np.ndarray, in_idx: np.ndarray, chosen: np.ndarray, marginal: Arrays, dy: int
    ) -> np.ndarray:
        """For a single query row: the chosen components whose h_j(x) is not negligible.

        Skipped ones have h_j below e^-40 / K of the best (screening.py), so predictions
        and responsibilities are unchanged beyond rounding (theirs are reported as 0).
        """
        return self._screened(X, in_idx, chosen, marginal, dy)[0]

    def _screened(
        self, X: np.ndarray, in_idx: np.ndarray, chosen: np.ndarray, marginal: Arrays, dy: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(kept, skipped, upper): ``_screen``'s kept components, the skipped ones and an
        upper bound on each skipped one's log h_j(x) (the constant of _responsibilities'
        log h included); nothing skipped for several rows or when screening does not pay."""
        store = self.store
        dx = in_idx.size
        nothing = chosen[:0], np.empty(0)
        if X.shape[0] != 1 or not worth_screening(chosen.size, dx * (dx + dy)):
            return (chosen, *nothing)
        mean_in = store.mean[chosen][:, in_idx]
        log_sp, logdet = np.log(store.sp[chosen]), marginal["logdet_in"][chosen]
        _, upper, probe = coordinate_bounds(
            X[0], mean_in, store.diag[chosen][:, in_idx], log_sp, logdet
        )
        e = X[0] - mean_in[probe]
        d2 = float(e @ marginal["prec_in"][chosen[probe]] @ e)
        keep = keep_mask(upper, log_sp[probe] - 0.5 * (logdet[probe] + d2), 0.0)
        if keep is None:
            return (chosen, *nothing)
        return chosen[keep], chosen[~keep], upper[~keep] - 0.5 * dx * LOG_2PI

    @staticmethod
    def _could_matter(
        log_h_bound: np.ndarray, logdet_out: np.ndarray, peak: np.ndarray, cut: np.ndarray
    ) -> np.ndarray:
        """Which skipped components' h_j(x) p_j(y | x) could exceed e^cut for some
        (spread, dof) pair: bounded by ``log_h_bound`` + ``peak`` - log|S_j| / 2, where
        ``peak`` (pairs,) is the log density at its own mean of an output density with
        |S| = 1 (no y exceeds it; the variance factor only lowers it)."""
        bound = peak[:, None] + (log_h_bound - 0.5 * logdet_out)[None, :]
        return (bound > cut[:, None]).any(axis=0)

    def _conditional_means(
        self,
        err,
        chosen,
        cond: Arrays,
        in_idx: np.ndarray,
        out_idx: np.ndarray,
        prior: SlopePrior | None,
    ) -> np.ndarray:
        """mu^O + B (x - mu^I) for each chosen component and row, (m, n, dy); with a slope
        prior, B_j + s_j (B0 - B_j) for B_j (and, with its intercept, the shrunk level
        ``_levels`` for mu^O)."""
        store = self.store
        pick = slice(None) if chosen.size == store.k else chosen
        mean = store.mean[: store.k][pick]
        sp = store.sp[: store.k][pick]
        mu_out = _levels(mean[:, in_idx], mean[:, out_idx], sp, prior)
        if cond["gain"] is None:
            if prior is None or prior.strength == 0.0:  # no slope at all: the output means
                return np.broadcast_to(mu_out[:, None, :], (*err.shape[:2], mu_out.shape[1]))
            own = np.zeros((*err.shape[:2], mu_out.shape[1]))
        else:
            own = np.matmul(err, np.swapaxes(cond["gain"][pick], 1, 2))
        return mu_out[:, None, :] + _shrunk(own, err, sp[:, None, None], prior)

    def _setup(self, X: Any, input_idx: Any, output_idx: Any, mass_threshold, prior=None):
        in_idx, out_idx = self._indices(input_idx, output_idx)
        rows = as_samples(X, in_idx.size, self.store.dtype, name="X")
        if prior is not None:
            prior.check(out_idx.size, in_idx.size)
        chosen = chosen_components(self.store, mass_threshold)
        marginal = self.marginal(in_idx)
        cond = self.conditional(in_idx, out_idx, marginal)
        return rows, in_idx, out_idx, chosen, marginal, cond

    def _targets(self, Y: Any, rows: np.ndarray, out_idx: np.ndarray) -> np.ndarray:
        """Y checked as output rows, one per input row."""
        targets = as_samples(Y, out_idx.size, self.store.dtype, name="Y")
        if targets.shape[0] != rows.shape[0]:
            raise DataError(
                f"X and Y must have the same number of rows ({rows.shape[0]} != {targets.shape[0]})"
            )
        return targets

    def predict(
        self,
        X,
        input_idx,
        output_idx,
        mode: str,
        mass_threshold,
        *,
        screen: bool,
        slope_prior: SlopePrior | None = None,
    ) -> np.ndarray:
        rows, in_idx, out_idx, chosen, marginal, cond = self._setup(
            X, input_idx, output_idx, mass_threshold, slope_prior
        )
        out = np.empty((rows.shape[0], out_idx.size), self.store.dtype)
        if screen:
            chosen = self._screen(rows, in_idx, chosen, marginal, out_idx.size)
        for part, err, log_h, _ in self._responsibilities(
            rows, in_idx, chosen, marginal, out_idx.size
        ):
            if mode == "map":
                best = np.argmax(log_h, axis=1)
                n = np.arange(best.size)
                comp, e = chosen[best], err[best, n]
                gain = cond["gain"]
                own = 0.0 if gain is None else np.einsum("nyd,nd->ny", gain[comp], e)
                sp, mean = self.store.sp[comp], self.store.mean[comp]
                level = _levels(mean[:, in_idx], mean[:, out_idx], sp, slope_prior)
                out[part] = level + _shrunk(own, e, sp[:, None], slope_prior)
            else:
                means = self._conditional_means(err, chosen, cond, in_idx, out_idx, slope_prior)
                out[part] = np.einsum("nk,knd->nd", normalise_log(log_h)[0], means)
        return out[0] if np.ndim(X) == 1 else out

    def predict_proba(self, X, input_idx, mass_threshold, *, screen: bool) -> np.ndarray:
        in_idx = self._indices(input_idx)
        rows = as_samples(X, in_idx.size, self.store.dtype, name="X")
        chosen = chosen_components(self.store, mass_threshold)
        marginal = self.marginal(in_idx)
        probs = np.zeros((rows.shape[0], self.store.k))
        if screen:
            chosen = self._screen(rows, in_idx, chosen, marginal, 0)
        for part, _, log_h, _ in self._responsibilities(rows, in_idx, chosen, marginal, 0):
            probs[part, chosen] = normalise_log(log_h)[0]
        return probs

    def predictive(
        self,
        x,
        input_idx,
        output_idx,
        mass_threshold,
        spread: float = 1.0,
        parameter_uncertainty: bool = False,
        slope_prior: SlopePrior | None = None,
    ):
        if np.ndim(x) != 1:
            raise DataError("predictive takes one input vector x of shape (len(input_idx),)")
        rows, in_idx, out_idx, chosen, marginal, cond = self._setup(
            x, input_idx, output_idx, mass_threshold, slope_prior
        )
        _, err, log_h, d2 = next(
            self._responsibilities(rows, in_idx, chosen, marginal, out_idx.size)
        )
        means = self._conditional_means(err, chosen, cond, in_idx, out_idx, slope_prior)
        factor = self._variance_factor(d2, chosen, parameter_uncertainty)[0]
        covs = cond["cov_out"][chosen] * (spread**2 * factor)[:, None, None]
        return normalise_log(log_h[0])[0], means[:, 0], covs

    def log_predictive(
        self,
        X,
        Y,
        input_idx,
        output_idx,
        mass_threshold,
        spread: Any = 1.0,
        dof: Any = np.inf,
        parameter_uncertainty: bool = False,
        slope_prior: SlopePrior | None = None,
        *,
        screen: bool = False,
    ) -> np.ndarray:
        """log p(y | x) per row, (n,); ``spread`` and ``dof`` equal-length 1-D arrays give
        one row of them per (spread, dof) pair, (len(spread), n).

        With ``screen``, a single row is scored on the components ``_screened`` keeps, and
        the skipped ones are checked to be negligible in the density too: each one's
        h_j(x) p_j(y | x) is at most its bound on h_j(x) times the peak of its density
        (the density at its own mean, which no y exceeds). A skipped component whose
        bound could reach e^-40 / (number skipped) of what the kept ones give (y far from
        all of them, near its prediction) gets its exact h_j(x), a far tighter bound, and
        is scored too if that still could; the others together stay below e^-40 of the
        density, so the result is the exhaustive one beyond rounding.
        """
        rows, in_idx, out_idx, chosen, marginal, cond = self._setup(
            X, input_idx, output_idx, mass_threshold, slope_prior
        )
        targets = self._targets(Y, rows, out_idx)
        spreads, dofs = np.atleast_1d(spread), np.atleast_1d(dof)  # checked by the caller
        dy = out_idx.size
        kept, skipped, upper = (chosen, chosen[:0], None)
        if screen:
            kept, skipped, upper = self._screened(rows, in_idx, chosen, marginal, dy)

        def scored(comps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            pick = slice(None) if comps.size == self.store.k else comps  # no copy of all
            prec_out, logdet_out = cond["prec_out"][pick], cond["logdet_out"][pick]
            num, den = np.empty((spreads.size, rows.shape[0])), np.empty(rows.shape[0])
            for part, err, log_h, d2 in self._responsibilities(rows, in_idx, comps, marginal, dy):
                means = self._conditional_means(err, comps, cond, in_idx, out_idx, slope_prior)
                resid = targets[None, part, :] - means
                c = self._variance_factor(d2, comps, parameter_uncertainty)  # S_j(x) = c S_j
                q = np.einsum("knd,knd->nk", resid, np.matmul(resid, prec_out)) / c
                logdet = logdet_out + dy * np.log(c)
                s, nu = spreads[:, None, None], dofs[:, None, None]  # every S_j times s**2
                dens = log_student(q[None] / s**2, logdet[None] + 2.0 * dy * np.log(s), dy, nu)
                num[:, part] = normalise_log(log_h[None] + dens)[1]
                den[part] = normalise_log(log_h)[1]
            return num, den

        num, den = scored(kept)
        if skipped.size:
            peak = log_student(0.0, 2.0 * dy * np.log(spreads), dy, dofs)  # at |S_j| = 1
            cut = num[:, 0] - NEGLIGIBLE_LOG - np.log(skipped.size)
            logdet_out = cond["logdet_out"][skipped]
            suspect = self._could_matter(upper, logdet_out, peak, cut)
            if suspect.any():  # the exact log h_j(x) of those: a far tighter bound
                upper = upper.copy()
                terms = self._responsibilities(rows, in_idx, skipped[suspect], marginal, 0)
                upper[suspect] = next(terms)[2][0]
                suspect = self._could_matter(upper, logdet_out, peak, cut)
            if suspect.any():
                num, den = scored(np.sort(np.concatenate([kept, skipped[suspect]])))
        out = num - den
        return out[0] if np.ndim(spread) == 0 and np.ndim(dof) == 0 else out

    def marginal_cdf(
        self,
        X,
        Y,
        input_idx,
        output_idx,
        mass_threshold,
        spread: Any = 1.0,
        dof: Any = np.inf,
        parameter_uncertainty: bool = False,
        slope_prior: SlopePrior | None = None,
        *,
        screen: bool = False,
    ) -> np.ndarray:
        """P(y_d <= Y_d | x) of each output dimension d under the conditional mixture, (n, dy);
        ``spread`` and ``dof`` equal-length 1-D arrays give one (n, dy) block per pair.

        The marginal of one output of a Gaussian mixture is the mixture of its components'
        one-dimensional marginals: sum_j p(j | x) Phi((y_d - m_jd(x)) / sqrt(S_j,dd)) (of a
        Student t mixture, each marginal a Student t with the same degrees of freedom).
        Components whose p(j | x) is below NEGLIGIBLE_POSTERIOR of the largest in every row
        of a chunk are left out of it: they move no probability beyond rounding. With
        ``screen``, a single row skips the components ``_screened`` shows to be below
        e^-40 / K of the largest before any is evaluated (a CDF is at most 1, so together
        they move at most e^-40 of probability).
        """
        rows, in_idx, out_idx, chosen, marginal, cond = self._setup(
            X, input_idx, output_idx, mass_threshold, slope_prior
        )
        targets = self._targets(Y, rows, out_idx)
        spreads, dofs = np.atleast_1d(spread), np.atleast_1d(dof)  # checked by the caller
        if screen:
            chosen = self._screen(rows, in_idx, chosen, marginal, out_idx.size)
        sd = np.sqrt(np.diagonal(cond["cov_out"], axis1=1, axis2=2)[chosen])  # (m, dy)
        out = np.empty((spreads.size, rows.shape[0], out_idx.size))
        for part, err, log_h, d2 in self._responsibilities(
            rows,
            in_idx,
            chosen,
            marginal,
            out_idx.size * spreads.size,  # (p, m, n, dy) below
        ):
            h = normalise_log(log_h)[0]  # (n, m); a row with no finite density is NaN
            negligible = h <= NEGLIGIBLE_POSTERIOR * h.max(axis=1, keepdims=True)
            keep = np.flatnonzero(~negligible.all(axis=0))  # NaN rows keep all: stay NaN
            means = self._conditional_means(
                err[keep], chosen[keep], cond, in_idx, out_idx, slope_prior
            )
            c = self._variance_factor(d2[:, keep], chosen[keep], parameter_uncertainty)
            z = (targets[None, part, :] - means) / (sd[keep, None, :] * np.sqrt(c.T)[:, :, None])
            u = student_cdf_pairs(z, spreads, dofs)  # (p, m, n, dy)
            out[:, part] = np.einsum("nk,pknd->pnd", h[:, keep], u)
        return out[0] if np.ndim(spread) == 0 and np.ndim(dof) == 0 else out
