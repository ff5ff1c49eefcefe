"""Procedural, seamlessly tiling textures with detail at every scale.

Optical flow can only be measured where the image has structure, so every surface of the
simulated room carries a texture whose spectrum spans coarse blotches down to texel-sized
grain. Noise is synthesised in the Fourier domain with a 1/f^beta amplitude spectrum, which
makes it multi-scale by construction and periodic, so repeated tiles show no seams.
"""

from __future__ import annotations

import colorsys

import numpy as np

from flowahead.errors import InvalidParameterError

TEXTURE_KINDS = ("floor", "wall", "ceiling", "wood", "fabric", "metal", "plastic", "person")


def fractal_noise(rng: np.random.Generator, size: int, beta: float = 1.6) -> np.ndarray:
    """Periodic noise with power spectrum ~ 1/f^(2 beta), normalised to [0, 1].

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness.
    size : int
        Side of the square output in texels.
    beta : float
        Spectral slope; larger is smoother (1 ~ pink, 2 ~ brown noise).

    Returns
    -------
    ndarray
        (size, size) float64 in [0, 1].
    """
    fy = np.fft.fftfreq(size)[:, None]
    fx = np.fft.rfftfreq(size)[None, :]
    f = np.hypot(fx, fy)
    f[0, 0] = 1.0
    amplitude = f**-beta
    amplitude[0, 0] = 0.0
    phase = rng.uniform(0.0, 2.0 * np.pi, amplitude.shape)
    spectrum = amplitude * rng.rayleigh(1.0, amplitude.shape) * np.exp(1j * phase)
    noise = np.fft.irfft2(spectrum, s=(size, size))
    lo, hi = np.percentile(noise, (0.5, 99.5))
    return np.clip((noise - lo) / (hi - lo + 1e-12), 0.0, 1.0)


def _spots(rng: np.random.Generator, size: int, count: int, radius: tuple[int, int]) -> np.ndarray:
    """Random round spots in [-1, 1] (dark or light), wrapping at the borders.

    Spots a few texels to a few centimetres across give the corners that flow needs at
    the scales the camera sees the surface at.
    """
    out = np.zeros((size, size))
    r_max = radius[1]
    yy, xx = np.mgrid[-r_max : r_max + 1, -r_max : r_max + 1]
    for _ in range(count):
        r = rng.uniform(*radius)
        cy, cx = rng.integers(0, size, 2)
        mask = (yy**2 + xx**2) <= r * r
        value = rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 1.0)
        rows = (cy + yy[mask]) % size
        cols = (cx + xx[mask]) % size
        out[rows, cols] = value
    return out


def _sharpen(x: np.ndarray, gain: float) -> np.ndarray:
    """Steepen mid-tones of x in [0, 1] so smooth noise gets edges."""
    return 0.5 + 0.5 * np.tanh(gain * (x - 0.5)) / np.tanh(gain * 0.5)


def _palette(rng: np.random.Generator, hue: float, sat: float, light: float) -> np.ndarray:
    """Two related colours (dark and light) as a (2, 3) array in [0, 1]."""
    dark = colorsys.hls_to_rgb(hue, max(0.05, light - rng.uniform(0.25, 0.35)), sat)
    hue2 = (hue + rng.uniform(-0.12, 0.12)) % 1.0
    bright = colorsys.hls_to_rgb(hue2, min(0.92, light + rng.uniform(0.2, 0.3)), sat * 0.8)
    return np.array([dark, bright])


def _tile_lines(size: int, tiles: int, width: int) -> np.ndarray:
    """1 on a square grid of grout lines, 0 elsewhere."""
    idx = np.arange(size)
    line = (idx % (size // tiles)) < width
    return (line[:, None] | line[None, :]).astype(float)


def _planks(rng: np.random.Generator, size: int, rows: int) -> np.ndarray:
    """Board-to-board brightness offsets with staggered joints (wood floors, tables)."""
    out = np.zeros((size, size))
    h = size // rows
    for r in range(rows):
        shift = int(rng.integers(0, size))
        joints = np.sort(rng.choice(size, 2, replace=False))
        band = np.full(size, rng.uniform(-0.5, 0.5))
        band[joints[0] : joints[1]] = rng.uniform(-0.5, 0.5)
        out[r * h : (r + 1) * h] = np.roll(band, shift)[None, :]
        out[r * h : r * h + 2] = -1.0
    return out


def make_texture(rng: np.random.Generator, kind: str, size: int = 512) -> np.ndarray:
    """An RGB texture of the given kind with coarse, medium and fine structure.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness; the same state gives the same texture, bit for bit.
    kind : str
        One of :data:`TEXTURE_KINDS`.
    size : int
        Side in texels (power of two is best for mipmaps).

    Returns
    -------
    ndarray
        (size, size, 3) uint8, seamlessly tileable.
    """
    if kind not in TEXTURE_KINDS:
        raise InvalidParameterError(
            f"unknown texture kind '{kind}', expected one of {TEXTURE_KINDS}"
        )
    coarse = fractal_noise(rng, size, beta=2.0)
    fine = _sharpen(fractal_noise(rng, size, beta=0.9), 3.0)
    spots = _spots(rng, size, count=size * size // 400, radius=(1, 7))
    hue = rng.uniform(0.0, 1.0)
    if kind == "floor":
        mix = 0.55 * coarse + 0.45 * fine
        pattern = rng.choice(["tiles", "planks", "speckled"])
        if pattern == "tiles":
            mix = mix * (1.0 - 0.6 * _tile_lines(size, int(rng.choice([2, 4])), 3))
        elif pattern == "planks":
            mix = np.clip(mix + 0.25 * _planks(rng, size, 8), 0.0, 1.0)
        colors = _palette(rng, hue, rng.uniform(0.1, 0.5), rng.uniform(0.35, 0.6))
    elif kind == "wall":
        mix = 0.4 * coarse + 0.6 * fine
        colors = _palette(rng, hue, rng.uniform(0.05, 0.4), rng.uniform(0.55, 0.75))
    elif kind == "ceiling":
        mix = 0.3 * coarse + 0.7 * fine
        mix = mix * (1.0 - 0.5 * _tile_lines(size, 4, 4))
        colors = _palette(rng, hue, 0.05, 0.8)
    elif kind == "wood":
        grain = np.sin(np.linspace(0, 2 * np.pi * 24, size)[:, None] + 6.0 * coarse)
        mix = np.clip(0.5 + 0.25 * grain + 0.35 * (fine - 0.5), 0.0, 1.0)
        colors = _palette(rng, rng.uniform(0.05, 0.11), rng.uniform(0.4, 0.7), 0.4)
    elif kind == "fabric":
        weave = (
            0.5
            + 0.5
            * np.sin(np.arange(size) * np.pi / 2)[:, None]
            * np.sin(np.arange(size) * np.pi / 2)[None, :]
        )
        mix = 0.45 * coarse + 0.35 * fine + 0.2 * weave
        colors = _palette(rng, hue, rng.uniform(0.3, 0.8), rng.uniform(0.35, 0.55))
    elif kind == "metal":
        brushed = fractal_noise(rng, size, beta=1.2)
        mix = 0.3 * coarse + 0.4 * np.roll(brushed, 1, axis=1) * brushed + 0.3 * fine
        colors = _palette(rng, hue, rng.uniform(0.0, 0.15), rng.uniform(0.45, 0.65))
    elif kind == "plastic":
        mix = 0.6 * coarse + 0.4 * fine
        colors = _palette(rng, hue, rng.uniform(0.5, 0.9), rng.uniform(0.4, 0.6))
    else:  # person: clothing-like bands with blotches
        bands = (np.arange(size)[:, None] // (size // 8)) % 2
        mix = 0.4 * coarse + 0.3 * fine + 0.3 * bands
        colors = _palette(rng, hue, rng.uniform(0.4, 0.8), 0.45)
    mix = np.clip(mix, 0.0, 1.0)
    rgb = colors[0] + (colors[1] - colors[0]) * mix[..., None]
    rgb = rgb + 0.3 * spots[..., None]
    return (np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
