"""IncrementalGMM: an online Gaussian mixture learnt one sample at a time (IGMN family).

The algorithm (decisions in docs/architecture.md): a chi-square (or
likelihood) novelty test creates components, otherwise every component with enough
posterior absorbs the sample by the exact weighted running mean and covariance (West's
recursion), whose precision and log-determinant follow by Sherman-Morrison and the matrix
determinant lemma, O(D^2) per updated component.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flowahead.errors import DataError, InvalidParameterError
from flowahead.mixture import capping, conditioning, kernels, persistence
from flowahead.mixture.conditioning import SlopePrior
from flowahead.mixture.numerics import (
    chi2_threshold,
    log_gaussian,
    normalise_log,
    regularised_precision,
)
from flowahead.mixture.screening import Pass, exact_pass, screened_pass, worth_screening
from flowahead.mixture.store import ComponentStore
from flowahead.mixture.validation import (
    COVARIANCE_MODES,
    NOVELTY_RULES,
    as_sample,
    as_samples,
    check_choice,
    check_dim,
    check_dtype,
    check_initial_std,
    check_positive,
    check_probability,
    parse_blocks,
)

# Rank-one updates of a component between exact re-computations of its precision from its
# covariance; float32 rounding is about 5e8 times coarser than float64, so it refreshes more often.
DEFAULT_REFRESH_EVERY = {np.dtype(np.float64): 256, np.dtype(np.float32): 16}
# Rows scored at once by score_samples / predict_proba (bounds the (n, K, D) temporaries).
_ROW_CHUNK_ELEMENTS = 4_000_000
# Screening is skipped while most recent attempts ended in the full pass anyway (e.g. when
# most samples are novel, any skipped component may decide novelty): the bounds would be
# wasted work. The share is a running average over attempts; a try every RETRY_EVERY steps
# notices when screening pays again. Results are the same either way (up to rounding).
_WASTE_RATE, _WASTE_LIMIT, _RETRY_EVERY = 0.1, 0.5, 16


class IncrementalGMM:
    """Online Gaussian mixture model, learnt one sample at a time.

    Parameters
    ----------
    dim : int
        Dimension D of the samples.
    initial_std : float or array_like of shape (dim,)
        Standard deviation(s) of a newly created component: C = diag(initial_std**2).
    novelty : {"chi2", "likelihood"}
        Rule that decides whether a sample creates a component. "chi2" (default): when no
        component has a squared Mahalanobis distance below the chi-square quantile
        chi2_D(1 - novelty_level). "likelihood" (the paper): when every component density
        N(z; mu_j, C_j) is below ``novelty_level``.
    novelty_level : float
        beta for "chi2" (default 1e-3: one sample in a thousand drawn from a component looks
        novel), the density threshold for "likelihood".
    covariance : {"full", "block"}
        "block" keeps the covariance block-diagonal (the paper's X and Y independent given
        the component); every block is updated with the same weight.
    blocks : int or sequence of index arrays, optional
        For "block": a split point s (blocks [0, s) and [s, dim)) or index arrays that
        partition range(dim).
    skip_posterior : float
        Components with posterior p(j|z) below this are not updated (paper: 1e-4).
    v_min, sp_min : float, optional
        Pruning: component j is removed when its age v_j > v_min and its accumulated
        posterior sp_j < sp_min. Give both or neither (neither: no pruning).
    max_components : int, optional
        Cap on the number of components. When a creation exceeds it, the older component
        with the least accumulated posterior sp is merged, preserving mass, mean and
        covariance, into the component that gives its mean the highest posterior (the new
        component is never the one chosen; see :mod:`flowahead.mixture.capping`).
    dtype : {numpy.float64, numpy.float32}
        Storage and arithmetic precision.
    refresh_every : int, optional
        Rank-one updates of a component between exact recomputations of its precision and
        log-determinant from its covariance (bounds rounding drift). Default 256 for
        float64, 16 for float32.
    screen : bool
        Skip the exact distance of components whose posterior a per-coordinate bound (in
        block mode then the smallest block's exact distance plus that bound on the others)
        shows to be negligible (below min(skip_posterior, e^-40) / K; see
        :mod:`flowahead.mixture.screening`). Results are unchanged beyond rounding; their
        posteriors are reported as 0. Single-row predictions, predictive densities and
        marginal CDFs skip the components a bound on their input marginal shows to be
        negligible (a density also checks that no skipped component could explain y).

    Attributes
    ----------
    n_components : int
        Number of components K.
    weights_ : ndarray (K,)
        Prior weights sp_j / sum(sp).
    means_ : ndarray (K, D)
    covariances_, precisions_ : ndarray (K, D, D)
        Block-diagonal in block mode.
    ages_ : ndarray (K,) int64
        Learning steps since each component's creation (1 at creation).
    sp_ : ndarray (K,)
        Accumulated posterior of each component (1 at creation).
    component_ids_ : ndarray (K,) int64
        Unique, increasing id of each component; ids are never reused.
    last_posterior_ : ndarray (K,) or None
        After ``learn_one``, p(j|z) over the current components (a created component gets
        1; posteriors of pruned components are dropped).
    n_samples_seen_ : int
        Samples learnt so far.

    Examples
    --------
    Two clusters of points (x, y), learnt one at a time, then y predicted from x:

    >>> rng = np.random.default_rng(0)
    >>> Z = np.vstack([rng.normal([0, 0], 0.1, (50, 2)), rng.normal([5, 10], 0.1, (50, 2))])
    >>> model = IncrementalGMM(2, initial_std=0.5).partial_fit(rng.permutation(Z))
    >>> model.n_components, model.weights_.round(2).tolist()
    (2, [0.5, 0.5])
    >>> model.predict([5.0], input_idx=[0], output_idx=[1]).round(2)
    array([10.])
    """

    def __init__(
        self,
        dim: int,
        *,
        initial_std: Any,
        novelty: str = "chi2",
        novelty_level: float = 1e-3,
        covariance: str = "full",
        blocks: Any = None,
        skip_posterior: float = 1e-4,
        v_min: float | None = None,
        sp_min: float | None = None,
        max_components: int | None = None,
        dtype: Any = np.float64,
        refresh_every: int | None = None,
        screen: bool = True,
    ) -> None:
        self.dim = check_dim(dim)
        self.initial_std = check_initial_std(initial_std, self.dim)
        self.novelty = check_choice("novelty", novelty, NOVELTY_RULES)
        if self.novelty == "chi2":
            self.novelty_level = check_probability("novelty_level", novelty_level)
        else:
            self.novelty_level = check_positive("novelty_level", novelty_level)
        self.covariance = check_choice("covariance", covariance, COVARIANCE_MODES)
        self.blocks = parse_blocks(self.covariance, blocks, self.dim)
        self.skip_posterior = check_probability("skip_posterior", skip_posterior, allow_one=True)
        if (v_min is None) != (sp_min is None):
            raise InvalidParameterError("pruning needs both v_min and sp_min (or neither)")
        self.v_min = None if v_min is None else check_positive("v_min", v_min, allow_zero=True)
        self.sp_min = None if sp_min is None else check_positive("sp_min", sp_min)
        self.max_components = (
            None
            if max_components is None
            else check_positive("max_components", max_components, integer=True)
        )
        self.dtype = check_dtype(dtype)
        self.refresh_every = (
            DEFAULT_REFRESH_EVERY[self.dtype]
            if refresh_every is None
            else check_positive("refresh_every", refresh_every, integer=True)
        )
        if not isinstance(screen, bool | np.bool_):
            raise InvalidParameterError(f"screen must be True or False, got {screen!r}")
        self.screen = bool(screen)
        self._store = ComponentStore(self.dim, self.blocks, self.dtype)
        self._threshold = self._novelty_threshold()
        self._next_id = 0
        self._tick = 0  # learning steps; stamps tell the prediction cache what changed
        self._screen_waste = 0.0  # running share of screenings that fell back to all
        self.n_samples_seen_ = 0
        self.last_posterior_: np.ndarray | None = None
        self._conditioners = conditioning.ConditionerCache(self._store)

    def _novelty_threshold(self) -> float:
        if self.novelty == "chi2":
            return chi2_threshold(self.dim, self.novelty_level)
        return float(np.log(self.novelty_level))

    def options(self) -> dict[str, Any]:
        """The constructor arguments, as plain Python values (what save stores)."""
        return {
            "dim": self.dim,
            "initial_std": self.initial_std.tolist(),
            "novelty": self.novelty,
            "novelty_level": self.novelty_level,
            "covariance": self.covariance,
            "blocks": None if self.covariance == "full" else [b.tolist() for b in self.blocks],
            "skip_posterior": self.skip_posterior,
            "v_min": self.v_min,
            "sp_min": self.sp_min,
            "max_components": self.max_components,
            "dtype": self.dtype.name,
            "refresh_every": self.refresh_every,
            "screen": self.screen,
        }

    # ------------------------------------------------------------------ learning

    def learn_one(self, z: Any) -> None:
        """Learn one sample ``z`` of length ``dim`` (river-style).

        Raises
        ------
        ValueError
            If ``z`` has the wrong length or holds NaN/inf; the model is left unchanged.
        """
        self._learn(as_sample(z, self.dim, self.dtype))

    def partial_fit(self, Z: Any) -> IncrementalGMM:
        """Learn the rows of ``Z`` (n, dim) in order, one at a time; return self.

        Every row is checked before the first is learnt, so bad input changes nothing.
        """
        rows = as_samples(Z, self.dim, self.dtype, name="Z")
        for z in rows:
            self._learn(z)
        return self

    def _learn(self, z: np.ndarray) -> None:
        store = self._store
        self._tick += 1
        self.n_samples_seen_ += 1
        k = store.k
        store.age[:k] += 1
        if k == 0:
            self._finish_step(self._one_hot(self._create(z)))
            return
        logdet = store.total_logdet()
        log_sp = np.log(store.sp[:k])
        if self._screen_pays(k):
            found = screened_pass(
                store, z, logdet, self.skip_posterior, self._novelty_candidates(logdet), log_sp
            )
            self._screen_waste += _WASTE_RATE * ((found.rows is None) - self._screen_waste)
        else:
            found = exact_pass(store, z)
        if self._is_novel(found.d2, logdet):
            self._finish_step(self._one_hot(self._create(z)))
            return
        posterior, rows = kernels.posterior(found.d2, log_sp, logdet, self.skip_posterior)
        if rows.size == 0:  # only with skip_posterior near 1: nothing is certain enough
            self._finish_step(posterior)
            return
        self._absorb(rows, posterior, found)
        self._finish_step(posterior)

    def _screen_pays(self, k: int) -> bool:
        """Whether to screen this step (see _WASTE_LIMIT)."""
        if not self.screen or not worth_screening(k, self._store.entries_per_component):
            return False
        return self._screen_waste < _WASTE_LIMIT or self._tick % _RETRY_EVERY == 0

    def _is_novel(self, d2: np.ndarray, logdet: np.ndarray) -> bool:
        if self.novelty == "chi2":
            return bool(d2.min() >= self._threshold)
        return bool(log_gaussian(d2, logdet, self.dim).max() < self._threshold)

    def _novelty_candidates(self, logdet: np.ndarray):
        """For screening: which skipped components could still make the sample not novel."""

        def could_explain(d2: np.ndarray, lower: np.ndarray) -> np.ndarray | None:
            if not self._is_novel(d2, logdet):
                return None  # the evaluated components already explain the sample
            if self.novelty == "chi2":
                return lower < self._threshold
            return log_gaussian(lower, logdet, self.dim) >= self._threshold

        return could_explain

    def _absorb(self, rows: np.ndarray, posterior: np.ndarray, found: Pass) -> None:
        """Update components ``rows`` with their posteriors (West's recursion), from the
        distances of ``found``; refresh those due (kernels.absorb)."""
        store = self._store
        due = kernels.absorb(
            rows,
            found.local(rows),
            posterior,
            found.err,
            found.prec_err,
            found.d2_blocks,
            store.sp,
            store.mean,
            tuple(store.cov),
            tuple(store.prec),
            tuple(store.logdet),
            tuple(store.blocks),
            store.diag,
            store.stamp,
            store.since_refresh,
            self._tick,
            self.refresh_every,
        )
        self._after_update(rows)
        if due.size:
            self._refresh(due)

    def _after_update(self, rows: np.ndarray) -> None:
        """A hook for reference learners, called after components ``rows`` were updated."""

    def _refresh(self, rows: np.ndarray) -> None:
        """Recompute precisions and log-determinants of ``rows`` exactly from covariances."""
        store = self._store
        for b in range(len(store.blocks)):
            cov, prec, logdet = regularised_precision(store.cov[b][rows])
            store.cov[b][rows] = cov  # a ridge, if rounding made one necessary
            store.prec[b][rows] = prec
            store.logdet[b][rows] = logdet
        store.sync_diag(rows)
        store.since_refresh[rows] = 0

    def _one_hot(self, row: int) -> np.ndarray:
        posterior = np.zeros(self._store.k)
        posterior[row] = 1.0
        return posterior

    def _create(self, z: np.ndarray) -> int:
        """Add a component centred on ``z``; return the row that now holds ``z``'s mass."""
        var = self.initial_std**2
        blocks = self.blocks
        self._store.append(
            mean=z,
            sp=1.0,
            age=1,
            ids=self._next_id,
            stamp=self._tick,
            since_refresh=0,
            cov=[np.diag(var[b]) for b in blocks],
            prec=[np.diag(1.0 / var[b]) for b in blocks],
            logdet=[np.sum(np.log(var[b])) for b in blocks],
        )
        new_id = self._next_id
        self._next_id += 1
        if self.max_components is not None and self._store.k > self.max_components:
            removed_id, kept_id = capping.merge_smallest(self._store, self._tick)
            if removed_id == new_id:
                new_id = kept_id
        return int(np.searchsorted(self._store.ids[: self._store.k], new_id))

    def _finish_step(self, posterior: np.ndarray) -> None:
        """Prune, and record the posterior over the surviving components."""
        store = self._store
        if self.v_min is not None:
            k = store.k
            keep = ~((store.age[:k] > self.v_min) & (store.sp[:k] < self.sp_min))
            if not keep.all():
                store.keep(keep)
                posterior = posterior[keep]
        self.last_posterior_ = posterior

    # ------------------------------------------------------------------ learned state

    @property
    def n_components(self) -> int:
        """Number of components K."""
        return self._store.k

    @property
    def weights_(self) -> np.ndarray:
        """Prior weights pi_j = sp_j / sum(sp), shape (K,)."""
        sp = self._store.sp[: self._store.k]
        return sp / sp.sum() if sp.size else sp.copy()

    @property
    def means_(self) -> np.ndarray:
        """Component means, shape (K, D) (a copy)."""
        return self._store.mean[: self._store.k].copy()

    @property
    def covariances_(self) -> np.ndarray:
        """Component covariances, shape (K, D, D) (a copy)."""
        return self._store.assemble("cov")

    @property
    def precisions_(self) -> np.ndarray:
        """Component precision matrices C^-1, shape (K, D, D) (a copy)."""
        return self._store.assemble("prec")

    @property
    def log_determinants_(self) -> np.ndarray:
        """log|C_j| as tracked by the determinant lemma, shape (K,)."""
        return self._store.total_logdet()

    @property
    def ages_(self) -> np.ndarray:
        """Learning steps since each component's creation, shape (K,)."""
        return self._store.age[: self._store.k].copy()

    @property
    def sp_(self) -> np.ndarray:
        """Accumulated posterior of each component, shape (K,)."""
        return self._store.sp[: self._store.k].copy()

    @property
    def component_ids_(self) -> np.ndarray:
        """Unique id of each component (increasing along the component axis, never reused)."""
        return self._store.ids[: self._store.k].copy()

    # ------------------------------------------------------------------ densities

    def _require_components(self) -> None:
        if self._store.k == 0:
            raise ValueError("the model has no components yet; learn at least one sample")

    def _joint_log_terms(self, Z: np.ndarray) -> np.ndarray:
        """log pi_j + log N(z; mu_j, C_j) for rows of Z, shape (n, K)."""
        store = self._store
        k = store.k
        log_w = np.log(store.sp[:k] / store.sp[:k].sum())
        logdet = store.total_logdet()
        out = np.empty((Z.shape[0], k))
        step = max(1, _ROW_CHUNK_ELEMENTS // (k * self.dim))
        for start in range(0, Z.shape[0], step):
            chunk = Z[start : start + step]
            err = chunk[None, :, :] - store.mean[:k, None, :]  # component-major: BLAS-3
            d2 = np.zeros((chunk.shape[0], k))
            for sel, prec in zip(store.selectors, store.prec, strict=True):
                e_b = err[:, :, sel]
                d2 += np.einsum("knd,knd->nk", e_b, np.matmul(e_b, prec[:k]))
            out[start : start + step] = log_w + log_gaussian(d2, logdet, self.dim)
        return out

    def score_samples(self, Z: Any) -> np.ndarray:
        """log p(z) of each row of ``Z`` (n, dim) or of one sample (dim,); shape (n,)."""
        self._require_components()
        rows = as_samples(Z, self.dim, self.dtype, name="Z")
        return normalise_log(self._joint_log_terms(rows))[1]

    def predict_proba(
        self, X: Any, input_idx: Any = None, mass_threshold: float | None = None
    ) -> np.ndarray:
        """Responsibilities p(j|x), shape (n, K), from the marginal on ``input_idx``.

        ``input_idx`` None uses every dimension (x is then a full sample). With
        ``mass_threshold`` only the largest components holding that share of the prior mass
        are considered; the others get 0.
        """
        self._require_components()
        if input_idx is None:
            rows = as_samples(X, self.dim, self.dtype, name="X")
            terms = self._joint_log_terms(rows)
            chosen = conditioning.chosen_components(self._store, mass_threshold)
            probs = np.zeros_like(terms)
            probs[:, chosen] = normalise_log(terms[:, chosen])[0]
            return probs
        return self._conditioners.predict_proba(X, input_idx, mass_threshold, screen=self.screen)

    # ------------------------------------------------------------------ prediction (GMR)

    def predict(
        self,
        X: Any,
        input_idx: Any,
        output_idx: Any,
        mode: str = "mean",
        mass_threshold: float | None = None,
        *,
        slope_prior: SlopePrior | None = None,
    ) -> np.ndarray:
        """Predict the output dimensions from the input dimensions.

        Parameters
        ----------
        X : array_like (len(input_idx),) or (n, len(input_idx))
        input_idx, output_idx : sequences of int
            Disjoint dimension indices to condition on and to predict.
        mode : {"mean", "map"}
            "mean": Gaussian mixture regression, E[y|x]. "map" (the paper): the conditional
            mean of the component most probable given x (its output mean in block mode).
        mass_threshold : float in (0, 1], optional
            Use only the largest components (by prior weight) holding this share of the
            mass (paper: 0.9).
        slope_prior : SlopePrior, optional
            Shrink each component's regression slope toward a common one, the more the
            fewer pairs it was fitted on (mixture.conditioning.SlopePrior); here and in
            :meth:`predictive`, :meth:`log_predictive` and :meth:`marginal_cdf`.

        Returns
        -------
        ndarray (len(output_idx),) or (n, len(output_idx))

        Examples
        --------
        One component of slope 1 (y = x plus noise) with the mass of 4 pairs; shrunk
        toward a slope of 0 with the weight of 4 pairs, half of its slope is left.

        >>> cov = [[[1.0, 1.0], [1.0, 2.0]]]
        >>> m = IncrementalGMM.from_components([4.0], [[0.0, 0.0]], cov, initial_std=1.0)
        >>> float(m.predict([0.5], [0], [1])[0])
        0.5
        >>> prior = SlopePrior(np.zeros((1, 1)), strength=4.0)
        >>> float(m.predict([0.5], [0], [1], slope_prior=prior)[0])
        0.25
        """
        check_choice("mode", mode, ("mean", "map"))
        self._require_components()
        return self._conditioners.predict(
            X,
            input_idx,
            output_idx,
            mode,
            mass_threshold,
            screen=self.screen,
            slope_prior=slope_prior,
        )

    def predictive(
        self,
        x: Any,
        input_idx: Any,
        output_idx: Any,
        mass_threshold: float | None = None,
        *,
        spread: float = 1.0,
        parameter_uncertainty: bool = False,
        slope_prior: SlopePrior | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The mixture p(y|x) for one input x: (weights (m,), means (m, dy), covs (m, dy, dy)).

        m is K, or the number of components kept by ``mass_threshold``. ``spread``
        multiplies every component's conditional standard deviations (its covariance by
        ``spread**2``), here and in :meth:`log_predictive` and :meth:`marginal_cdf`; there
        ``dof`` makes each component a Student t with those degrees of freedom and that
        covariance (infinite: the Gaussian). Both calibrate the predictive density and
        leave the means and the component probabilities as they are.

        ``parameter_uncertainty`` adds the uncertainty of each component's regression to
        its conditional covariance: S_j(x) = S_j (1 + (1 + d_j(x)**2) / sp_j), with d_j(x)
        the Mahalanobis distance of x from the component's input mean and sp_j its
        accumulated posterior, as the prediction variance of a least-squares line fitted on
        sp_j points (its residual variance, and that of the line at x). Here and in
        :meth:`log_predictive` and :meth:`marginal_cdf`.

        >>> m = IncrementalGMM(2, initial_std=1.0).partial_fit(np.zeros((1, 2)))
        >>> _, _, cov = m.predictive([0.0], [0], [1])
        >>> _, _, wider = m.predictive([0.0], [0], [1], parameter_uncertainty=True)
        >>> float(wider[0, 0, 0] / cov[0, 0, 0])   # one point: 1 + (1 + 0) / 1
        2.0
        """
        self._require_components()
        spread = check_positive("spread", spread)
        return self._conditioners.predictive(
            x, input_idx, output_idx, mass_threshold, spread, parameter_uncertainty, slope_prior
        )

    def log_predictive(
        self,
        X: Any,
        Y: Any,
        input_idx: Any,
        output_idx: Any,
        mass_threshold: float | None = None,
        *,
        spread: Any = 1.0,
        dof: Any = np.inf,
        parameter_uncertainty: bool = False,
        slope_prior: SlopePrior | None = None,
    ) -> np.ndarray:
        """log p(y|x) of the conditional mixture for each row pair of ``X``, ``Y``; shape (n,).

        ``spread``, ``dof``, ``parameter_uncertainty``: as in :meth:`predictive`;
        equal-length 1-D arrays of spreads and dofs give one row per pair, shape
        (len(spread), n).

        >>> from scipy.stats import multivariate_t
        >>> m = IncrementalGMM(2, initial_std=1.0).partial_fit(np.zeros((1, 2)))
        >>> ll = m.log_predictive([[0.0]], [[0.5]], [0], [1], spread=[1.0, 2.0], dof=[5.0, 5.0])
        >>> want = multivariate_t([0.0], [[4.0 * 3 / 5]], df=5).logpdf(0.5)
        >>> ll.shape, bool(np.isclose(ll[1, 0], want))
        ((2, 1), True)
        """
        self._require_components()
        spread, dof = _check_calibration(spread, dof)
        return self._conditioners.log_predictive(
            X,
            Y,
            input_idx,
            output_idx,
            mass_threshold,
            spread,
            dof,
            parameter_uncertainty,
            slope_prior,
            screen=self.screen,
        )

    def marginal_cdf(
        self,
        X: Any,
        Y: Any,
        input_idx: Any,
        output_idx: Any,
        mass_threshold: float | None = None,
        *,
        spread: Any = 1.0,
        dof: Any = np.inf,
        parameter_uncertainty: bool = False,
        slope_prior: SlopePrior | None = None,
    ) -> np.ndarray:
        """P(y_d <= Y_d | x) for each row pair and output dimension d, shape (n, len(output_idx)).

        The probability integral transform of the conditional mixture's one-dimensional
        marginals: uniform on held-out data when the density is calibrated, so the share of
        values within [0.05, 0.95] is the coverage of the 90% central predictive intervals.
        ``spread``, ``dof``, ``parameter_uncertainty``: as in :meth:`predictive`;
        equal-length 1-D arrays of spreads and dofs give one block per pair, shape
        (len(spread), n, len(output_idx)).

        >>> rng = np.random.default_rng(0)
        >>> x = rng.normal(size=4000)
        >>> z = np.c_[x, 2 * x + rng.normal(0, 0.5, 4000)]
        >>> m = IncrementalGMM(2, initial_std=1.0).partial_fit(z[:3000])
        >>> u = m.marginal_cdf(z[3000:, :1], z[3000:, 1:], [0], [1])
        >>> bool(0.85 < np.mean((u > 0.05) & (u < 0.95)) < 0.95)
        True
        >>> pairs = {"spread": [1.0, 2.0], "dof": [np.inf, 5.0]}
        >>> u2 = m.marginal_cdf(z[3000:, :1], z[3000:, 1:], [0], [1], **pairs)
        >>> u2.shape, bool(np.allclose(u2[0], u))
        ((2, 1000, 1), True)
        """
        self._require_components()
        spread, dof = _check_calibration(spread, dof)
        return self._conditioners.marginal_cdf(
            X,
            Y,
            input_idx,
            output_idx,
            mass_threshold,
            spread,
            dof,
            parameter_uncertainty,
            slope_prior,
            screen=self.screen,
        )

    # ------------------------------------------------------------------ persistence

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The whole state as named arrays (copies): what :meth:`save` writes to its .npz.

        :meth:`from_state_arrays` rebuilds the model exactly, so that it goes on learning
        bit for bit like this one.
        """
        counters = persistence.Counters(
            self._next_id,
            self._tick,
            self.n_samples_seen_,
            last_posterior=self.last_posterior_,
            screen_waste=self._screen_waste,
        )
        return persistence.state_arrays(self._store, self.options(), counters)

    @classmethod
    def from_state_arrays(
        cls, arrays: dict[str, np.ndarray], *, source: Any = None
    ) -> IncrementalGMM:
        """Rebuild a model from :meth:`state_arrays` (``source``: a file to name in errors).

        Raises
        ------
        DataError
            (a ValueError) If an array is missing or damaged, or of an unknown format version.
        """
        options = persistence.read_options(arrays, source)
        try:
            model = cls(**options)
        except (ValueError, TypeError) as exc:
            raise persistence.invalid_options(source, exc) from None
        counters = persistence.restore_components(model._store, arrays, source)
        model._next_id, model._tick = counters.next_id, counters.tick
        model.n_samples_seen_ = counters.n_samples_seen
        model.last_posterior_ = counters.last_posterior
        model._screen_waste = counters.screen_waste
        return model

    def save(self, path: Any) -> None:
        """Write the model to ``path`` (a versioned .npz, atomically); the round trip is exact."""
        persistence.save(path, self.state_arrays())

    @classmethod
    def load(cls, path: Any) -> IncrementalGMM:
        """Read a model written by :meth:`save`.

        Raises
        ------
        FileNotFoundError
            If there is no such file.
        DataError
            (a ValueError) If the file is corrupt, of another kind or of an unknown format
            version; the message names the file and the array.
        """
        return cls.from_state_arrays(persistence.load(path), source=path)

    @classmethod
    def from_components(
        cls,
        sp: Any,
        means: Any,
        covariances: Any,
        *,
        ages: Any = None,
        **options: Any,
    ) -> IncrementalGMM:
        """Build a model from given components (e.g. a batch fit) and go on learning online.

        Parameters
        ----------
        sp : array_like (K,)
            Accumulated posterior (mass) of each component; weights are sp / sum(sp).
        means : array_like (K, D)
        covariances : array_like (K, D, D)
            Symmetric positive definite; in block mode only the diagonal blocks are used.
        ages : array_like (K,), optional
            Default 1.
        **options
            Constructor arguments (``dim`` is taken from ``means``).
        """
        means_arr = np.asarray(means, dtype=np.float64)
        if means_arr.ndim != 2:
            raise DataError("means must have shape (K, D)")
        model = cls(means_arr.shape[1], **options)
        model._next_id = capping.load_components(
            model._store, sp, means_arr, covariances, ages, model.max_components
        )
        return model

    def __repr__(self) -> str:
        return (
            f"IncrementalGMM(dim={self.dim}, covariance={self.covariance!r}, "
            f"n_components={self.n_components}, n_samples_seen={self.n_samples_seen_})"
        )


def _check_calibration(spread: Any, dof: Any) -> tuple[Any, Any]:
    """Positive finite spreads and degrees of freedom above 2 (or infinite): two numbers,
    or two 1-D arrays of one length."""
    s, d = np.asarray(spread, dtype=np.float64), np.asarray(dof, dtype=np.float64)
    if s.ndim != d.ndim or s.ndim > 1 or s.shape != d.shape or s.size == 0:
        raise InvalidParameterError(
            "spread and dof must be two numbers or two 1-D arrays of the same length"
        )
    if not (np.isfinite(s).all() and (s > 0).all()):
        raise InvalidParameterError(f"spread must be positive, got {spread!r}")
    if np.isnan(d).any() or not (d > 2).all():
        raise InvalidParameterError(f"dof must be above 2 (or inf), got {dof!r}")
    return (float(s), float(d)) if s.ndim == 0 else (s, d)
