"""Alignment: the delay between an action and its visible effect on the flow, by likelihood.

What "delay" means here. flow[t] measures the motion during the frame interval (t-1, t]. A
command issued at frame m reaches the wheels d frames later (the transport delay), so the
first flow interval holding the new motion is (m + d, m + d + 1]: the change
OF_t - OF_{t-1} is caused by the action A_{t-1-d}. For each candidate delay d the estimator
learns, online, one incremental Gaussian mixture of

    X_t = (S_{t-1}, A_{t-1-d}[, V_{t-1}]),   Y_t = S_t - S_{t-1},

where S_t is the flow grid reduced to its leading principal components (the ego-motion
modes; the delay is a property of the whole motion, and a low-dimensional summary makes the
mixture learn it in minutes rather than hours). The score of d is the prequential
log-likelihood sum_t log p_{t-1}(Y_t | X_t): each pair is scored by the model learnt from
the pairs before it, then learnt, which is the model evidence of an online learner and
needs no held-out split. Every candidate scores the same frames, so the curve is
comparable across d; its argmax is the estimate. Only the action's alignment differs
between candidates, so only a correctly aligned action explains when the flow changes.
All features are standardised and the mixtures start components at 0.6 standard
deviations: narrower kernels make the curve jagged (its argmax then wanders by a few
frames at full resolution), broader ones flatten it.

The forecasting horizon that goes with delay d is T = d + 1 (DelayEstimate.horizon_frames):
flow[t + T] is then driven by the current action A_t.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flowahead.anticipation.features import encode_action
from flowahead.errors import DataError, InvalidParameterError
from flowahead.io.recording import Recording
from flowahead.mixture import IncrementalGMM
from flowahead.progress import track

DEFAULT_MAX_DELAY_S = 1.0


def candidate_delays(max_delay_s: float, rate_hz: float) -> np.ndarray:
    """Candidate delays 0 .. D frames, D the first whole frame at or beyond ``max_delay_s``.

    Rounding up keeps the largest delay asked for among the candidates (0.47 s at 15 Hz is
    7.05 frames: 8 is a candidate, where rounding to 7 would leave the truth outside the
    range); a product that is a whole number up to float error (0.8 s x 15 Hz =
    12.000000000000002) is that number.

    >>> candidate_delays(0.8, 15.0).tolist()[-1], candidate_delays(0.47, 15.0).tolist()[-1]
    (12, 8)
    """
    if not (np.isfinite(max_delay_s) and max_delay_s > 0):
        raise InvalidParameterError(
            f"max delay must be a positive number of seconds, got {max_delay_s}"
        )
    return np.arange(0, int(math.ceil(max_delay_s * rate_hz - 1e-9)) + 1)


@dataclass(frozen=True)
class DelayEstimate:
    """The log-likelihood curve over candidate delays and its argmax.

    Attributes
    ----------
    candidates_frames : (c,) int
        Candidate delays d in frames.
    log_likelihood : (c,) float
        Prequential log-likelihood of each candidate (nats, same frames for all).
    best_frames : int
        argmax of the curve.
    best_s : float
        best_frames / rate_hz.
    true_frames : float or None
        The Recording's actuation_delay_s * rate_hz where known (simulated runs).
    rate_hz : float
        Frame rate.
    n_pairs : int
        Pairs scored per candidate.
    """

    candidates_frames: np.ndarray
    log_likelihood: np.ndarray
    best_frames: int
    best_s: float
    true_frames: float | None
    rate_hz: float
    n_pairs: int

    @property
    def horizon_frames(self) -> int:
        """The forecasting horizon this delay implies: best_frames + 1.

        flow[t + T] is the motion during (t + T - 1, t + T], driven by the action
        A_{t + T - 1 - d}; T = d + 1 makes the current action A_t the one that causes the
        predicted flow.
        """
        return int(self.best_frames) + 1

    def curve(self) -> list[dict[str, float]]:
        """The curve as metrics.json's alignment.curve: [{delay_frames, log_likelihood}]."""
        return [
            {"delay_frames": int(d), "log_likelihood": float(ll)}
            for d, ll in zip(self.candidates_frames, self.log_likelihood, strict=True)
        ]

    def to_metrics(self) -> dict[str, Any]:
        """The metrics.json "alignment" section."""
        return {
            "estimated_delay_frames": int(self.best_frames),
            "true_delay_frames": self.true_frames,
            "curve": self.curve(),
            "estimated_delay_s": self.best_s,
            "horizon_frames": self.horizon_frames,
        }


def flow_modes(flow: np.ndarray, n_modes: int) -> np.ndarray:
    """Leading principal components of the flattened grid flow, each scaled to unit std.

    Frames with non-finite cells get NaN rows.
    """
    f = np.asarray(flow, dtype=np.float64).reshape(flow.shape[0], -1)
    ok = np.isfinite(f).all(axis=1)
    if ok.sum() < max(10, n_modes + 1):
        raise DataError(f"too few frames with finite flow ({int(ok.sum())}) to align")
    centre = f[ok].mean(axis=0)
    _, _, vt = np.linalg.svd(f[ok] - centre, full_matrices=False)
    modes = np.full((f.shape[0], n_modes), np.nan)
    modes[ok] = (f[ok] - centre) @ vt[:n_modes].T
    scale = np.std(modes[ok], axis=0)
    return modes / np.where(scale > 0, scale, 1.0)


def _stream_inputs(recording: Recording, flow_stream: str) -> np.ndarray:
    flow = getattr(recording, flow_stream, None)
    if flow is None:
        raise DataError(
            f"recording has no '{flow_stream}' stream; run `flowahead flow` on it first"
        )
    return flow


def prequential_log_likelihood(
    x: np.ndarray,
    y: np.ndarray,
    *,
    initial_std: float,
    novelty_level: float,
    skip: int,
    block: int = 1,
) -> float:
    """Sum of log p(y | x) under an IGMM learnt online, over rows after the first ``skip``.

    Rows are scored ``block`` at a time by the model learnt from every row before the
    block, then learnt one by one (block 1: strictly prequential; larger blocks score in
    batches, which is much faster and changes the evidence very little).
    """
    z = np.concatenate([x, y], axis=1)
    xi, yi = np.arange(x.shape[1]), np.arange(x.shape[1], z.shape[1])
    model = IncrementalGMM(
        z.shape[1], initial_std=initial_std, covariance="full", novelty_level=novelty_level
    )
    model.partial_fit(z[:skip])
    total = 0.0
    for start in range(skip, z.shape[0], block):
        stop = min(start + block, z.shape[0])
        if model.n_components:
            total += float(np.sum(model.log_predictive(x[start:stop], y[start:stop], xi, yi)))
        model.partial_fit(z[start:stop])
    return total


def estimate_delay(
    recording: Recording,
    candidates: Any = None,
    *,
    flow_stream: str = "flow",
    n_modes: int = 4,
    use_velocity: bool = False,
    initial_std: float = 0.6,
    novelty_level: float = 1e-3,
    skip_s: float = 15.0,
    block_frames: int = 1,
    action_encoding: str = "onehot",
    progress: bool = True,
) -> DelayEstimate:
    """Estimate the action-to-flow delay of a Recording by maximum likelihood.

    Parameters
    ----------
    recording : Recording
        Needs flow (or ``flow_stream``), action, command, velocity.
    candidates : iterable of int, optional
        Candidate delays in frames (default 0 .. 1 s).
    flow_stream : str
        "flow" (estimated) or "flow_gt" (simulator ground truth).
    n_modes : int
        Principal components of the flow grid the model sees.
    use_velocity : bool
        Also condition on the measured velocity V_{t-1} (the motion state).
    initial_std, novelty_level : float
        Of the mixtures, in the standardised feature units.
    skip_s : float
        Seconds at the start that are learnt but not scored (every model starts empty).
    block_frames : int
        Scoring block of the prequential likelihood (1: strict; see
        prequential_log_likelihood).
    action_encoding : {"onehot", "command"}
        How the action enters the models: one-hot of the five actions, or the continuous
        command (v, w) (teleop).
    progress : bool
        Show a progress bar over candidates.

    Returns
    -------
    DelayEstimate
    """
    rate = recording.rate_hz
    if candidates is None:
        candidates = candidate_delays(DEFAULT_MAX_DELAY_S, rate)
    cand = np.array(sorted({int(c) for c in candidates}), dtype=np.int64)
    if cand.size == 0 or cand.min() < 0:
        raise InvalidParameterError("candidate delays must be non-negative integers (frames)")
    s = flow_modes(_stream_inputs(recording, flow_stream), n_modes)
    first = int(cand.max()) + 2  # every candidate scores frames t = first .. N-1
    t = np.arange(first, recording.n_frames)
    seg = recording.segment_ids
    ok = np.isfinite(s[t]).all(axis=1) & np.isfinite(s[t - 1]).all(axis=1)
    ok &= seg[t] == seg[t - first + 1]  # every candidate's action and S_t in one segment
    t = t[ok]
    skip = int(round(skip_s * rate))
    if t.size <= skip + 10:
        raise DataError(
            f"recording too short to align: {recording.n_frames} frames, need more than "
            f"{first + skip + 10} with flow"
        )
    y = s[t] - s[t - 1]
    y = y / np.std(y, axis=0)
    state = [s[t - 1]]
    if use_velocity:
        vel = np.asarray(recording.velocity, dtype=np.float64)[t - 1]
        state.append(vel / np.maximum(np.std(vel, axis=0), 1e-6))
    block = max(1, int(block_frames))
    scores = np.empty(cand.size)
    for i in track(range(cand.size), "aligning") if progress else range(cand.size):
        d = cand[i]
        act = encode_action(
            recording.action[t - 1 - d], recording.command[t - 1 - d], action_encoding
        )
        act = act / np.maximum(act.std(axis=0), 0.2)  # features.FeatureScaler's rule
        x = np.concatenate([*state, act], axis=1)
        scores[i] = prequential_log_likelihood(
            x, y, initial_std=initial_std, novelty_level=novelty_level, skip=skip, block=block
        )
    best = int(cand[int(np.argmax(scores))])
    true_s = recording.attrs.get("actuation_delay_s")
    return DelayEstimate(
        candidates_frames=cand,
        log_likelihood=scores,
        best_frames=best,
        best_s=best / rate,
        true_frames=None if true_s is None else round(float(true_s) * rate, 9),
        rate_hz=rate,
        n_pairs=int(t.size - skip),
    )
