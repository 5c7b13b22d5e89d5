"""Procedural terrain albedo: band-pass noise octaves from centimetres to tens of metres.

Octave k has wavelength λ_k = texture_min_wavelength_m · 2^k [m] and unit RMS. Up to four
consecutive octaves form a group on one periodic lattice (512 x 512 cells, 6 cells per
wavelength of the group's finest octave, coarsest group first, so the finest holds the
remainder), with its own random rotation and offset, so that no period shows. A group keeps
each octave and each suffix sum (octaves c.. of the group) as a uint8 array: where the
octaves c.. all have weight 1, one bilinear cv2.remap reads them at once. Memory is fixed
(256 KB per array) whatever the world size.

Band limit: a pixel of footprint p [m] (ground size of one pixel, depth / f) sees octave k
with weight clip(log2(λ_k / p) - 1.5, 0, 1): none of the octaves finer than 2√2 footprints
(their band reaches the Nyquist limit), all of those coarser than 4√2.

albedo = albedo_mean · max(0, 1 + c · Σ_k w_k n_k / √K), c = albedo_contrast (times
poor_texture_factor inside the poor_texture rectangles): RMS relative contrast c where no
octave is attenuated.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from navcore.config import RenderConfig
from navcore.errors import InvalidInput

_SIZE = 512                  # lattice cells per side; a power of two (wrap by bit mask)
_PER_GROUP = 4               # octaves per lattice
_CELLS_PER_WAVELENGTH = 6.0  # of a group's finest octave
_BAND_OCTAVES = 0.4          # std of an octave's band in log2 frequency
_ALIAS_LOG2 = 1.5            # weight 0 at λ = 2^1.5 footprints, 1 at 2^2.5
_RANGE_RMS = 4.5             # uint8 arrays hold ±4.5 RMS around 128
_INT16_MAX = 32000           # remap's fixed-point maps hold int16 cell indices


@dataclass(frozen=True)
class _Group:
    """Octaves on one lattice. affine (2, 3): world (x, y) [m] -> (col, row) [cells];
    offsets (n,): log2 λ_c - _ALIAS_LOG2, finest first; single[c] = octave c, suffix[c] =
    octaves c.. summed, as (uint8 array, value of one level)."""

    affine: np.ndarray
    offsets: np.ndarray
    single: tuple[tuple[np.ndarray, float], ...]
    suffix: tuple[tuple[np.ndarray, float], ...]


class Albedo:
    """Seeded albedo field over the world plane (x, y) [m]; see the module docstring."""

    def __init__(self, cfg: RenderConfig):
        rng = np.random.default_rng(cfg.texture_seed)
        k = cfg.texture_octaves
        log2_wl = np.log2(cfg.texture_min_wavelength_m) + np.arange(k, dtype=np.float64)
        self.cfg = cfg
        self.gain = cfg.albedo_mean * cfg.albedo_contrast / np.sqrt(k)
        self.groups = [_group(rng, log2_wl[first:last]) for first, last in _partition(k)]
        self.max_offset_m = _INT16_MAX * 2.0 ** log2_wl[0] / _CELLS_PER_WAVELENGTH
        self.poor = np.asarray(cfg.poor_texture, dtype=np.float64).reshape(-1, 4)

    def sample(self, x_m, y_m, footprint_m) -> np.ndarray:
        """Albedo float32 (broadcast shape of the inputs) at world points (x_m, y_m) [m] seen
        with pixel footprint footprint_m [m] (> 0). The points of one call must lie within
        `max_offset_m` of their mean."""
        x, y, fp = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64)
                                         for a in (x_m, y_m, footprint_m)))
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            raise InvalidInput("x_m, y_m", "non-finite", "world coordinates must be finite")
        if not (np.isfinite(fp).all() and (fp > 0).all()):
            raise InvalidInput("footprint_m", float(fp.min(initial=0.0)), "must be finite and > 0")
        if x.size == 0:
            return np.zeros(x.shape, np.float32)
        origin = np.array([x.mean(), y.mean()])
        rel = np.stack([x.ravel() - origin[0], y.ravel() - origin[1]], axis=1)
        if np.abs(rel).max() > self.max_offset_m:
            raise InvalidInput("x_m, y_m", float(np.abs(rel).max()),
                               f"points must lie within {self.max_offset_m:.0f} m of their mean")
        out = self.sample_image(_as_image(rel.astype(np.float32)), origin,
                                _as_image(fp.ravel().astype(np.float32)))
        return out.reshape(-1)[: x.size].reshape(x.shape)

    def sample_image(self, xy_m: np.ndarray, origin_m: np.ndarray, footprint_m: np.ndarray,
                     mask: np.ndarray | None = None) -> np.ndarray:
        """Albedo (H, W) float32 at world points origin_m + xy_m (the renderer's hot path).

        xy_m : (H, W, 2) float32 [m], offsets from origin_m (2,) [m]; where their pixel's
        octaves are not all attenuated they must stay within `max_offset_m`.
        footprint_m : (H, W) float32 [m], finite and > 0.
        mask : (H, W) uint8, nonzero for the pixels that count; the others get some finite
        value (their footprint does not widen the range of octaves evaluated).
        """
        log2_fp = cv2.log(footprint_m)
        log2_fp *= np.float32(1.0 / np.log(2.0))
        lo, hi = cv2.minMaxLoc(log2_fp, mask)[:2]
        acc = np.zeros(footprint_m.shape, np.float32)      # Σ_k w_k n_k
        for g in self.groups:
            w_far, w_near = np.clip(g.offsets - hi, 0, 1), np.clip(g.offsets - lo, 0, 1)
            live = np.flatnonzero(w_near > 0)
            if not live.size:
                continue
            ints, frac = _cells(g.affine, xy_m, origin_m)
            full = np.flatnonzero(w_far == 1)        # weights grow with c: a suffix
            first_full = int(full[0]) if full.size else len(g.offsets)
            if full.size:
                _add(acc, _remap(g.suffix[first_full][0], ints, frac), g.suffix[first_full][1])
            for c in range(int(live[0]), first_full):  # fractions, per pixel if they differ
                w = (w_far[c] if w_far[c] == w_near[c]
                     else np.clip(np.float32(g.offsets[c]) - log2_fp, 0, 1))
                _add(acc, _remap(g.single[c][0], ints, frac), g.single[c][1] * w)
        acc *= self._gain(xy_m, origin_m)
        acc += np.float32(self.cfg.albedo_mean)
        return np.maximum(acc, 0, out=acc)

    def _gain(self, xy_m: np.ndarray, origin_m: np.ndarray) -> np.ndarray | np.float32:
        """Per-point albedo_mean · contrast / √K, times the poor-texture factor inside the
        poor-texture rectangles."""
        gain = np.float32(self.gain)
        if not len(self.poor):
            return gain
        out = np.full(xy_m.shape[:2], gain, np.float32)
        x, y = xy_m[..., 0], xy_m[..., 1]
        for x0, y0, x1, y1 in self.poor - np.tile(origin_m, 2):
            inside = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
            out[inside] = gain * np.float32(self.cfg.poor_texture_factor)
        return out


def _partition(k: int) -> list[tuple[int, int]]:
    """Octave index ranges [first, last) of the groups, coarsest first, finest the rest."""
    return [(max(last - _PER_GROUP, 0), last) for last in range(k, 0, -_PER_GROUP)]


def _group(rng: np.random.Generator, log2_wl: np.ndarray) -> _Group:
    """A group of octaves of wavelengths 2^log2_wl [m] (consecutive, finest first)."""
    octaves = _band_pass(rng, _CELLS_PER_WAVELENGTH * 2.0 ** np.arange(log2_wl.size))
    suffix = np.cumsum(octaves[::-1], axis=0)[::-1]
    theta = rng.uniform(0, 2 * np.pi)
    c, s = np.cos(theta), np.sin(theta)
    scale = _CELLS_PER_WAVELENGTH / 2.0 ** log2_wl[0]           # cells per metre
    affine = np.array([[c * scale, s * scale, 0.0], [-s * scale, c * scale, 0.0]])
    affine[:, 2] = rng.uniform(0, _SIZE, size=2)
    return _Group(affine, log2_wl - _ALIAS_LOG2, tuple(map(_quantise, octaves)),
                  tuple(map(_quantise, suffix)))


def _band_pass(rng: np.random.Generator, wavelengths_cells: np.ndarray) -> np.ndarray:
    """(n, _SIZE, _SIZE) float64 periodic noise, octave c band-passed around wavelength
    wavelengths_cells[c] [cells] (log-Gaussian band), of unit RMS once interpolated."""
    f = np.fft.fftfreq(_SIZE)
    radius = np.hypot(f[:, None], f[None, :])
    radius[0, 0] = 1e-12                               # no mean: the filter is 0 there
    out = np.empty((len(wavelengths_cells), _SIZE, _SIZE))
    for c, wl in enumerate(wavelengths_cells):
        band = np.exp(-np.log2(radius * wl) ** 2 / (2 * _BAND_OCTAVES**2))
        band[0, 0] = 0.0
        n = np.fft.ifft2(np.fft.fft2(rng.standard_normal((_SIZE, _SIZE))) * band).real
        out[c] = n / np.sqrt(_bilinear_variance(n))
    return out


def _bilinear_variance(n: np.ndarray) -> float:
    """Mean square of periodic `n` (rows, cols) interpolated bilinearly at uniformly random
    points: with 1-D weights (1 - f, f), E[w_i w_k] = 1/3 (i = k) or 1/6, so it is
    4/9 C(0, 0) + 2/9 (C(0, 1) + C(1, 0)) + (C(1, 1) + C(1, -1)) / 18, C the
    autocovariance at a lag of (rows, cols) cells."""
    def cov(dr: int, dc: int) -> float:
        return float(np.mean(n * np.roll(n, (dr, dc), axis=(0, 1))))
    return (4 * cov(0, 0) + 2 * (cov(0, 1) + cov(1, 0))) / 9 + (cov(1, 1) + cov(1, -1)) / 18


def _quantise(a: np.ndarray) -> tuple[np.ndarray, float]:
    """a as uint8 128 + a / unit (±_RANGE_RMS RMS) and the value `unit` of one level."""
    unit = _RANGE_RMS * float(np.sqrt(np.mean(a * a))) / 127.0
    return np.clip(np.rint(128 + a / unit), 0, 255).astype(np.uint8), unit


def _cells(affine: np.ndarray, xy_m: np.ndarray, origin_m: np.ndarray):
    """Fixed-point remap maps (int16 cells wrapped to the lattice, fractions) of the points
    origin_m + xy_m. The origin's lattice position is reduced modulo the period in float64."""
    shift = affine[:, :2] @ origin_m + affine[:, 2]
    m = np.hstack([affine[:, :2], (shift - _SIZE * np.floor(shift / _SIZE))[:, None]])
    ints, frac = cv2.convertMaps(cv2.transform(xy_m, m), None, cv2.CV_16SC2)
    np.bitwise_and(ints, np.int16(_SIZE - 1), out=ints)
    return ints, frac


def _remap(array: np.ndarray, ints: np.ndarray, frac: np.ndarray) -> np.ndarray:
    return cv2.remap(array, ints, frac, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


def _add(acc: np.ndarray, levels: np.ndarray, unit) -> None:
    """acc += (levels - 128) · unit, unit a scalar or an (H, W) float32 array."""
    if np.ndim(unit) == 0:
        cv2.addWeighted(acc, 1.0, levels, float(unit), -128.0 * float(unit), dst=acc,
                        dtype=cv2.CV_32F)
    else:
        v = levels.astype(np.float32)
        v -= np.float32(128)
        v *= unit
        acc += v


def _as_image(flat: np.ndarray, width: int = 1024) -> np.ndarray:
    """(N, ...) -> (ceil(N / width), width, ...), padded with the last element (remap maps
    must be 2-D with sides below 32767)."""
    n = flat.shape[0]
    rows = -(-n // width)
    out = np.empty((rows * width, *flat.shape[1:]), flat.dtype)
    out[:n] = flat
    out[n:] = flat[-1]
    return out.reshape(rows, width, *flat.shape[1:])
