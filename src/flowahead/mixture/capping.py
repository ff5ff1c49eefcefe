"""What happens at ``max_components``, and loading components given from outside.

Rule at the cap: when a creation makes K exceed max_components, the component with the
least accumulated posterior sp among those that existed before (ties: the oldest) is merged
into the component that gives its mean the highest posterior, by moment matching: masses
add, and the merged mean and covariance are those of the two-component mixture (projected
on the blocks in block mode). Why this rule:

* merging rather than dropping keeps every sample's mass in the model, and the least-sp
  component is the one whose merge moves the least mass;
* the component just created is never the one chosen, so a novel sample always gets its
  own component and the model keeps adapting to new regions (choosing it would freeze the
  set of components at the cap, since a new component has the least mass, sp = 1); a new
  component that gains no mass before the next novelty is then the smallest, and is merged.

The merged component keeps the id and age of the heavier of the two (ties: the older; its statistics
elsewhere, such as collision credit, mostly describe that one).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flowahead.errors import DataError
from flowahead.mixture.numerics import (
    log_gaussian,
    precision_from_covariance,
    regularised_precision,
)
from flowahead.mixture.screening import exact_pass
from flowahead.mixture.store import ComponentStore


def merge_smallest(store: ComponentStore, tick: int) -> tuple[int, int]:
    """Apply the cap rule to ``store`` after a creation at learning step ``tick``.

    Returns (removed id, id of the merged component); the merged one is stamped ``tick``.
    """
    k = store.k
    sp = store.sp[:k]
    small = int(np.argmin(sp[: k - 1]))  # the newest row, k - 1, is never chosen
    target = _best_absorber(store, small)
    heavier = sp[target] > sp[small] or (sp[target] == sp[small] and target < small)
    keeper, gone = (target, small) if heavier else (small, target)
    total = sp[small] + sp[target]
    share = np.array([sp[small], sp[target]]) / total
    pair = np.array([small, target])
    mean = share @ store.mean[pair]
    for b, sel in enumerate(store.selectors):
        offsets = store.mean[pair][:, sel] - mean[sel]
        scatter = store.cov[b][pair] + offsets[:, :, None] * offsets[:, None, :]
        merged = np.tensordot(share, scatter, axes=1)[None]
        merged, prec, logdet = regularised_precision(merged)
        store.cov[b][keeper] = merged[0]
        store.prec[b][keeper] = prec[0]
        store.logdet[b][keeper] = logdet[0]
    store.sync_diag(np.array([keeper]))
    store.mean[keeper] = mean
    store.sp[keeper] = total
    store.stamp[keeper] = tick
    store.since_refresh[keeper] = 0
    removed, kept = int(store.ids[gone]), int(store.ids[keeper])
    keep = np.ones(k, dtype=bool)
    keep[gone] = False
    store.keep(keep)
    return removed, kept


def _best_absorber(store: ComponentStore, small: int) -> int:
    """Row j != small maximising log pi_j + log N(mu_small; mu_j, C_j)."""
    k = store.k
    d2 = exact_pass(store, store.mean[small].copy()).d2
    score = np.log(store.sp[:k]) + log_gaussian(d2, store.total_logdet(), store.dim)
    score[small] = -np.inf
    return int(np.argmax(score))


def load_components(
    store: ComponentStore,
    sp: Any,
    means: np.ndarray,
    covariances: Any,
    ages: Any,
    max_components: int | None,
) -> int:
    """Fill an empty ``store`` with the given components (validated; ids 0..K-1).

    Returns K, the next free component id.
    """
    k, dim = means.shape
    sp_arr = np.asarray(sp, dtype=np.float64)
    cov = np.asarray(covariances, dtype=np.float64)
    age = np.ones(k, np.int64) if ages is None else np.asarray(ages)
    if sp_arr.shape != (k,) or not np.all(np.isfinite(sp_arr)) or np.any(sp_arr <= 0):
        raise DataError(f"sp must hold {k} positive finite masses")
    if cov.shape != (k, dim, dim) or not np.all(np.isfinite(cov)):
        raise DataError(f"covariances must be finite with shape ({k}, {dim}, {dim})")
    if not np.allclose(cov, np.swapaxes(cov, 1, 2), rtol=1e-10, atol=0.0):
        raise DataError("covariances must be symmetric")
    if age.shape != (k,) or age.dtype.kind not in "iu" or np.any(age < 1):
        raise DataError(f"ages must hold {k} integers >= 1")
    if not np.all(np.isfinite(means)):
        raise DataError("means contain NaN or infinite values")
    if max_components is not None and k > max_components:
        raise DataError(f"{k} components exceed max_components={max_components}")
    dt = store.dtype
    block_cov = [
        np.ascontiguousarray(cov[:, b[:, None], b[None, :]], dtype=dt) for b in store.blocks
    ]
    try:
        factors = [precision_from_covariance(c) for c in block_cov]
    except np.linalg.LinAlgError:
        raise DataError("covariances must be positive definite") from None
    store.reserve(k)
    for j in range(k):
        store.append(
            mean=means[j],
            sp=sp_arr[j],
            age=age[j],
            ids=j,
            stamp=0,
            since_refresh=0,
            cov=[c[j] for c in block_cov],
            prec=[f[0][j] for f in factors],
            logdet=[f[1][j] for f in factors],
        )
    return k
