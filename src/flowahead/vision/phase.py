"""Phase-based optical flow (Gautama & Van Hulle 2002, after Pauwels et al.'s real-time
variant), on the CPU with OpenCV separable filtering and numpy.

At every level of an image pyramid (coarsest first), both frames are filtered by a bank of
complex Gabor filters; the second frame is first warped by the flow found so far. For each
orientation q, the temporal phase difference d_q gives the component velocity along the
filter's orientation: k_q . v = -d_q, with k_q the filter's tuning frequency vector (or,
as an option, the measured spatial phase gradient), because the phase of a moving pattern
is conserved. Unreliable components (weak responses, samples outside the image) are
dropped; pixels with enough valid components get v by least squares (the intersection of
constraints). A NaN-aware median between scales
removes outliers and fills small holes before the flow is passed to the next finer level.
Where a level has no reliable estimate the coarser one is kept, so the result is unknown
(NaN) only where no level found enough reliable components (textureless regions).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from flowahead.errors import InvalidParameterError
from flowahead.vision.frames import as_unit_float, check_pair


def gabor_bank(
    n_orientations: int = 8, frequency: float = math.pi / 2, taps: int = 11, sigma: float = 2.0
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Separable complex Gabor filters, one (kernel_x, kernel_y) pair per orientation.

    Orientation q has angle q * pi / n over [0, pi); the 2-D filter
    exp(-(x^2 + y^2) / (2 sigma^2)) exp(i w (x cos t + y sin t)) is the product of the two
    1-D complex kernels. The one with the higher frequency is made zero-mean, which makes
    the 2-D filter blind to the local mean brightness.
    """
    if taps < 3 or taps % 2 == 0:
        raise InvalidParameterError(f"taps must be an odd number >= 3, got {taps}")
    x = np.arange(taps, dtype=np.float64) - taps // 2
    gauss = np.exp(-(x**2) / (2 * sigma**2))
    gauss /= gauss.sum()
    bank = []
    for q in range(n_orientations):
        theta = q * math.pi / n_orientations
        wx, wy = frequency * math.cos(theta), frequency * math.sin(theta)
        # sepFilter2D correlates; the conjugate makes it a convolution with exp(+i w x).
        kx = gauss * np.exp(-1j * wx * x)
        ky = gauss * np.exp(-1j * wy * x)
        if abs(wx) >= abs(wy):
            kx = kx - kx.sum() * gauss
        else:
            ky = ky - ky.sum() * gauss
        bank.append((kx, ky))
    return bank


def gabor_responses(image: np.ndarray, bank: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Complex responses (Q, H, W) complex64 of a float32 image to a separable bank.

    The vertical pass goes first: orientations t and pi - t share their vertical kernel, so
    nine column passes serve all eight orientations; the row passes that follow are cheap.
    """
    out = np.empty((len(bank), *image.shape), dtype=np.complex64)
    border = cv2.BORDER_REFLECT_101

    def rows(src: np.ndarray, k: np.ndarray) -> np.ndarray:
        return cv2.filter2D(src, cv2.CV_32F, k.astype(np.float32)[None, :], borderType=border)

    def cols(src: np.ndarray, k: np.ndarray) -> np.ndarray:
        return cv2.filter2D(src, cv2.CV_32F, k.astype(np.float32)[:, None], borderType=border)

    vertical: dict[bytes, tuple[np.ndarray, np.ndarray | None]] = {}
    for q, (kx, ky) in enumerate(bank):
        key = ky.tobytes()
        if key not in vertical:
            vertical[key] = (cols(image, ky.real), cols(image, ky.imag) if ky.imag.any() else None)
        v_re, v_im = vertical[key]
        # (v_re + i v_im) * (a + i b) = (v_re*a - v_im*b) + i (v_re*b + v_im*a), per row.
        a, b = kx.real, kx.imag
        real, imag = rows(v_re, a), (rows(v_re, b) if b.any() else 0.0)
        if v_im is not None:
            if b.any():
                real = real - rows(v_im, b)
            imag = imag + rows(v_im, a)
        out[q].real = real
        out[q].imag = imag
    return out


def nan_median_filter(values: np.ndarray, size: int = 3) -> np.ndarray:
    """Median over each ``size`` x ``size`` window of the finite values (NaN if none).

    Pixels outside the image count as missing. The window values are sorted by a
    compare-exchange network over whole shifted images (missing values as +inf), which is
    much faster in numpy than sorting every window.
    """
    values = np.asarray(values, dtype=np.float32)
    h, w = values.shape
    pad = size // 2
    padded = np.pad(values, pad, mode="constant", constant_values=np.inf)
    padded[~np.isfinite(padded)] = np.inf
    taps = [padded[i : i + h, j : j + w].copy() for i in range(size) for j in range(size)]
    for end in range(len(taps) - 1, 0, -1):  # bubble network: largest values sink to the end
        for k in range(end):
            low = np.minimum(taps[k], taps[k + 1])
            np.maximum(taps[k], taps[k + 1], out=taps[k + 1])
            taps[k] = low
    ordered = np.stack(taps)
    count = np.isfinite(ordered).sum(axis=0)
    lo = (np.maximum(count - 1, 0) // 2)[None]
    hi = (count // 2).clip(max=len(taps) - 1)[None]
    med = 0.5 * (np.take_along_axis(ordered, lo, 0)[0] + np.take_along_axis(ordered, hi, 0)[0])
    med[count == 0] = np.nan
    return med


def _phase_gradient(r: np.ndarray, axis: int) -> np.ndarray:
    """Local frequency (rad/px) along ``axis`` (2 = x, 1 = y) by central phase differences."""
    n = r.shape[axis]
    fwd = [slice(None)] * 3
    bwd = [slice(None)] * 3
    mid = [slice(None)] * 3
    fwd[axis], bwd[axis], mid[axis] = slice(2, n), slice(0, n - 2), slice(1, n - 1)
    grad = np.empty(r.shape, dtype=np.float32)
    grad[tuple(mid)] = 0.5 * np.angle(r[tuple(fwd)] * np.conj(r[tuple(bwd)]))
    first, last = [slice(None)] * 3, [slice(None)] * 3
    first[axis], last[axis] = slice(0, 1), slice(n - 1, n)
    inner_first, inner_last = [slice(None)] * 3, [slice(None)] * 3
    inner_first[axis], inner_last[axis] = slice(1, 2), slice(n - 2, n - 1)
    grad[tuple(first)] = grad[tuple(inner_first)]
    grad[tuple(last)] = grad[tuple(inner_last)]
    return grad


class PhaseFlow:
    """Phase-based dense optical flow on a Gabor filter bank and an image pyramid.

    Parameters
    ----------
    levels : int
        Pyramid levels (5 at 320x240); fewer where the coarsest level would be smaller
        than the filter.
    n_orientations : int
        Gabor orientations over [0, pi) (8).
    frequency : float
        Peak spatial frequency of the filters in rad/px (pi / 2).
    taps : int
        Filter length in pixels (11).
    sigma : float
        Gaussian envelope width in pixels.
    min_amplitude : float
        A component is unreliable where either frame's response amplitude is below this
        share of the level's mean amplitude.
    measured_gradient : bool
        Constrain the motion with the measured spatial phase gradient (Fleet & Jepson)
        instead of each filter's tuning frequency (component velocities, Gautama & Van
        Hulle); it also rejects components whose local frequency is off-tuning. Better
        on some smooth-texture motions (a yawing camera), worse on Middlebury and on the
        simulated runs, and ~15% slower.
    max_frequency_error : float
        With ``measured_gradient``: a component is unreliable where its local frequency
        vector deviates from the filter's tuning by more than this share of ``frequency``.
    min_components : int
        Fewer valid components than this leave the pixel unknown (4).
    min_abs_amplitude : float
        Absolute amplitude floor (frames on a 0-1 scale), above 8-bit quantisation noise.
    keep_coarse : bool
        Where a level finds no reliable estimate, keep the coarser level's one (if it had
        one) instead of marking the pixel unknown.
    interpolation : int
        OpenCV interpolation used to warp the second frame (bicubic: bilinear warping
        biases the phase of fine structure by up to ~0.05 px).
    median_size : int
        Window of the NaN-aware median applied at every scale (0 or 1 turns it off).
    iterations : int
        Warp-and-refine passes per level.
    """

    name = "phase"

    def __init__(
        self,
        *,
        levels: int = 5,
        n_orientations: int = 8,
        frequency: float = math.pi / 2,
        taps: int = 11,
        sigma: float = 2.0,
        min_amplitude: float = 0.05,
        measured_gradient: bool = False,
        max_frequency_error: float = 0.45,
        min_components: int = 4,
        min_abs_amplitude: float = 5e-4,
        keep_coarse: bool = True,
        interpolation: int = cv2.INTER_CUBIC,
        median_size: int = 3,
        iterations: int = 1,
    ) -> None:
        if levels < 1 or iterations < 1:
            raise InvalidParameterError("phase: levels and iterations must be at least 1")
        if not 2 <= min_components <= n_orientations:
            raise InvalidParameterError(
                f"phase: min_components must lie in 2..{n_orientations}, got {min_components}"
            )
        if not 0.0 < frequency < math.pi:
            raise InvalidParameterError(
                f"phase: frequency must lie in (0, pi) rad/px, got {frequency}"
            )
        self.levels = levels
        self.frequency = frequency
        self.taps = taps
        self.min_amplitude = min_amplitude
        self.min_abs_amplitude = min_abs_amplitude
        self.keep_coarse = keep_coarse
        self.interpolation = interpolation
        self.measured_gradient = measured_gradient
        self.max_frequency_error = max_frequency_error
        self.min_components = min_components
        self.median_size = median_size
        self.iterations = iterations
        self._bank = gabor_bank(n_orientations, frequency, taps, sigma)
        self._grids: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        angles = np.arange(n_orientations) * math.pi / n_orientations
        self._tuning = (frequency * np.cos(angles), frequency * np.sin(angles))

    # -------------------------------------------------------------- one level
    def _residual(self, r1: np.ndarray, r2: np.ndarray, inside: np.ndarray) -> np.ndarray:
        """Least-squares residual flow (H, W, 2) from the phase constraints; NaN if unreliable."""
        amp1, amp2 = np.abs(r1), np.abs(r2)
        floor = max(self.min_amplitude * float(amp1.mean()), self.min_abs_amplitude)
        valid = (amp1 > floor) & (amp2 > floor) & inside[None]
        dphi = np.angle(r2 * np.conj(r1))
        m = valid.astype(np.float32)
        if self.measured_gradient:
            tx = self._tuning[0][:, None, None].astype(np.float32)
            ty = self._tuning[1][:, None, None].astype(np.float32)
            kx, ky = _phase_gradient(r1, 2), _phase_gradient(r1, 1)
            tol = (self.max_frequency_error * self.frequency) ** 2
            m *= ((kx - tx) ** 2 + (ky - ty) ** 2) < tol
            mkx, mky = m * kx, m * ky
            a11, a12, a22 = (mkx * kx).sum(0), (mkx * ky).sum(0), (mky * ky).sum(0)
            b1, b2 = -(mkx * dphi).sum(0), -(mky * dphi).sum(0)
        else:  # component velocities along each filter's tuning k_q: sums over q are dots
            tx, ty = (t.astype(np.float32) for t in self._tuning)
            mdphi = m * dphi

            def dot(c: np.ndarray, x: np.ndarray) -> np.ndarray:
                # einsum's own loop: BLAS threads stall on a shared, busy machine.
                return np.einsum("q,qhw->hw", c, x)

            a11, a12, a22 = dot(tx * tx, m), dot(tx * ty, m), dot(ty * ty, m)
            b1, b2 = -dot(tx, mdphi), -dot(ty, mdphi)
        n_valid = m.sum(0)
        det = a11 * a22 - a12 * a12
        ok = (n_valid >= self.min_components) & (det > 1e-3 * (a11 + a22) ** 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = (a22 * b1 - a12 * b2) / det
            v = (a11 * b2 - a12 * b1) / det
        res = np.stack((u, v), axis=-1).astype(np.float32)
        res[~ok] = np.nan
        return res

    def _median(self, flow: np.ndarray) -> np.ndarray:
        if self.median_size <= 1:
            return flow
        return np.stack(
            [nan_median_filter(flow[..., c], self.median_size) for c in range(2)], axis=-1
        )

    # -------------------------------------------------------------- pyramid
    def _pixel_grid(self, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
        key = (h, w)
        if key not in self._grids:  # reused by every pair of the same size
            gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
            self._grids[key] = (gy, gx)
        return self._grids[key]

    def _n_levels(self, shape: tuple[int, int]) -> int:
        n = 1
        while n < self.levels and min(shape) / 2**n >= self.taps:
            n += 1
        return n

    def __call__(self, prev: np.ndarray, curr: np.ndarray) -> np.ndarray:
        """Flow (H, W, 2) float32 in pixels from ``prev`` to ``curr``; NaN = unreliable."""
        check_pair(prev, curr)
        pyr1, pyr2 = [as_unit_float(prev)], [as_unit_float(curr)]
        for _ in range(self._n_levels(pyr1[0].shape) - 1):
            pyr1.append(cv2.pyrDown(pyr1[-1]))
            pyr2.append(cv2.pyrDown(pyr2[-1]))
        flow = np.zeros((*pyr1[-1].shape, 2), dtype=np.float32)
        known = np.zeros(pyr1[-1].shape, dtype=bool)  # pixels with a reliable estimate so far
        for level in range(len(pyr1) - 1, -1, -1):
            img1, img2 = pyr1[level], pyr2[level]
            h, w = img1.shape
            if flow.shape[:2] != (h, w):
                scale = np.array([w / flow.shape[1], h / flow.shape[0]], dtype=np.float32)
                flow = cv2.resize(flow, (w, h), interpolation=cv2.INTER_LINEAR) * scale
                known = cv2.resize(known.view(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
                known = known.astype(bool) & self.keep_coarse
            r1 = gabor_responses(img1, self._bank)
            gy, gx = self._pixel_grid(h, w)
            for _ in range(self.iterations):
                map_x, map_y = gx + flow[..., 0], gy + flow[..., 1]
                warped = cv2.remap(
                    img2, map_x, map_y, self.interpolation, borderMode=cv2.BORDER_REPLICATE
                )
                inside = (map_x >= 0) & (map_x <= w - 1) & (map_y >= 0) & (map_y <= h - 1)
                r2 = gabor_responses(warped, self._bank)
                estimate = self._median(flow + self._residual(r1, r2, inside))
                found = np.isfinite(estimate[..., 0])
                flow = np.where(found[..., None], estimate, flow)
                known |= found
        flow[~known] = np.nan
        return flow
