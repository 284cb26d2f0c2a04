"""World-fixed, band-limited, multi-scale random texture for the synthetic camera.

The intensity of the terrain at texture coordinates ``(u, v)`` (metres) is a sum of octaves::

    I(u, v) = mean + sum_j  o_j(u / s_j, v / s_j),      s_j = base_texel_m * 2**j

where ``o_j`` is a periodic band-pass random field ("random blobs", wavelength about 5 texels, one
octave wide) on a ``tile_px`` square tile; every octave has the same contrast, so the texture looks
alike at every height (a 1/f spectrum) and pyramidal Lucas-Kanade finds structure at every scale.
Each octave is a trigonometric polynomial fixed by ``(seed, j)``, so a point of the terrain keeps
its intensity whatever the view.

Anti-aliasing (mip-mapping): level ``k`` is the composite of octaves ``k .. k+K-1`` sampled with
texel ``s_k`` on one periodic image of ``tile_px * 2**(K-1)`` pixels. The renderer picks the level
whose texel matches the ground footprint of a pixel and blends two adjacent levels by the
fractional level, so the finest octave fades out smoothly before it would alias and none pops in or
out. Levels are built exactly by embedding each octave's Fourier coefficients in the composite grid
(one inverse FFT per level, cached).
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.fft
from numpy.typing import NDArray

U8 = NDArray[np.uint8]


@dataclass(frozen=True, slots=True)
class TextureSpec:
    seed: int = 0
    base_texel_m: float = 1e-3
    """texel of octave 0, metres"""
    octaves: int = 5
    """octaves K per level (their wavelengths span 2**(K-1))"""
    tile_px: int = 128
    """tile of one octave (power of two)"""
    contrast_std: float = 40.0
    """standard deviation of the intensity, grey levels"""
    mean: float = 128.0
    wavelength_texels: float = 5.0
    """peak wavelength of an octave's band, texels"""
    cache_levels: int = 10
    """levels kept (each about 12 MB at the defaults, bare and padded): enough for a flight from the
    ground to a few metres, all built before a real-time run (World.warm_textures)"""

    def __post_init__(self) -> None:
        if self.tile_px < 16 or self.tile_px & (self.tile_px - 1):
            raise ValueError(f"tile_px must be a power of two >= 16, got {self.tile_px}")
        if not 1 <= self.octaves <= 7:
            raise ValueError(f"octaves must be in [1, 7], got {self.octaves}")
        if not self.base_texel_m > 0.0:
            raise ValueError("base_texel_m must be positive")
        if not 2.5 <= self.wavelength_texels <= 16.0:
            raise ValueError("wavelength_texels must be in [2.5, 16]")


class Texture:
    """Octave coefficients and the cached mip levels of one texture."""

    def __init__(self, spec: TextureSpec | None = None) -> None:
        self.spec = spec or TextureSpec()
        n = self.spec.tile_px
        self.size_px = n * 2 ** (self.spec.octaves - 1)
        """side of a level image (its period, in texels of that level)"""
        fy = np.fft.fftfreq(n)[:, None]
        fx = np.fft.rfftfreq(n)[None, :]
        rho = np.hypot(fx, fy)
        rho0 = 1.0 / self.spec.wavelength_texels
        with np.errstate(divide="ignore"):
            lg = np.log2(np.where(rho > 0, rho, 1.0) / rho0)
        band = np.exp(-0.5 * (lg / 0.5) ** 2)
        band[(rho <= 0.0) | (rho > 0.45)] = 0.0
        self._band = band
        self._coef: dict[int, NDArray[np.complex128]] = {}
        self._levels: OrderedDict[tuple[int, int], U8] = OrderedDict()
        """bare levels, keyed (k, -1)"""
        self._padded: OrderedDict[tuple[int, int], U8] = OrderedDict()
        """wrap-padded levels, keyed (k, pad_px)"""
        self._lock = threading.Lock()
        self._busy: dict[tuple[int, int], threading.Event] = {}

    def texel_m(self, k: int) -> float:
        """Texel (metres) of level / octave k."""
        return self.spec.base_texel_m * 2.0**k

    def level_of(self, footprint_m: float) -> float:
        """Fractional level whose texel equals the pixel footprint."""
        return math.log2(max(footprint_m, 1e-12) / self.spec.base_texel_m)

    def octave_coefficients(self, j: int) -> NDArray[np.complex128]:
        """rfft2 coefficients (tile, tile/2+1) of octave j, normalised to std contrast/sqrt(K)."""
        c = self._coef.get(j)
        if c is None:
            n = self.spec.tile_px
            rng = np.random.default_rng([self.spec.seed, j + 1_000_000])
            c = (rng.standard_normal(self._band.shape) + 1j * rng.standard_normal(self._band.shape))
            c *= self._band
            # Hermitian symmetry of the u = 0 column, so the field is exactly real
            col = c[:, 0]
            col[n // 2 + 1:] = np.conj(col[1:n // 2][::-1])
            col[0] = 0.0
            tile = np.fft.irfft2(c, s=(n, n))
            std = float(tile.std())
            c *= (self.spec.contrast_std / math.sqrt(self.spec.octaves)) / std
            self._coef[j] = c
        return c

    def _build_level(self, k: int) -> U8:
        n = self.spec.tile_px
        m = self.size_px
        big = np.zeros((m, m // 2 + 1), dtype=np.complex64)
        rows = np.fft.fftfreq(n, 1.0 / n).astype(int)  # signed row frequencies 0..n/2-1, -n/2..-1
        cols = np.arange(n // 2 + 1)
        for j in range(k, k + self.spec.octaves):
            stride = 2 ** (self.spec.octaves - 1 - (j - k))
            c = self.octave_coefficients(j) * (m / n) ** 2
            big[np.ix_((rows * stride) % m, cols * stride)] += c.astype(np.complex64)
        field = scipy.fft.irfft2(big, s=(m, m), workers=1)
        field += np.float32(self.spec.mean)
        np.clip(field, 0.0, 255.0, out=field)
        return np.rint(field).astype(np.uint8)

    def _cached(self, key: tuple[int, int], build: Callable[[], U8]) -> U8:
        """Get or build one cache entry (key = (level, pad); pad -1 = the bare level); a build in
        progress in another thread is waited for, not repeated."""
        cache = self._levels if key[1] < 0 else self._padded
        while True:
            with self._lock:
                img = cache.get(key)
                if img is not None:
                    cache.move_to_end(key)
                    return img
                ev = self._busy.get(key)
                if ev is None:
                    ev = threading.Event()
                    self._busy[key] = ev
                    mine = True
                else:
                    mine = False
            if not mine:
                ev.wait()
                continue
            try:
                img = build()
                with self._lock:
                    cache[key] = img
                    while len(cache) > self.spec.cache_levels:
                        cache.popitem(last=False)
                return img
            finally:
                with self._lock:
                    del self._busy[key]
                ev.set()

    def level(self, k: int) -> U8:
        """Level k: octaves k .. k+K-1 on a (size, size) uint8 image of texel s_k (rows = v)."""
        return self._cached((k, -1), lambda: self._build_level(k))

    def level_padded(self, k: int, pad_px: int) -> U8:
        """Level k with ``pad_px`` texels of wrap-around on every side: texel (row, col) of the
        level is at (row + pad, col + pad). Lets a warp stay inside the image (OpenCV's border
        path is several times slower)."""
        return self._cached((k, pad_px), lambda: np.pad(self.level(k), pad_px, mode="wrap"))

    def prefetch(self, levels: list[int], pad_px: int) -> None:
        """Build padded levels in a background thread (the values do not depend on when they are
        built, so this never changes a run; it only avoids a pause when the height changes)."""
        with self._lock:
            todo = [k for k in levels if (k, pad_px) not in self._padded
                    and (k, pad_px) not in self._busy]
        if todo:
            # not a daemon: interpreter exit waits for it (~0.1 s) instead of killing it inside
            # the FFT, which aborts the process
            threading.Thread(target=lambda: [self.level_padded(k, pad_px) for k in todo],
                             name="texture-prefetch", daemon=False).start()

    def sample(self, u_m: NDArray[np.float64], v_m: NDArray[np.float64],
               level: float | NDArray[np.float64]) -> NDArray[np.float64]:
        """Texture intensity at (u, v) metres at a fractional level (scalar or per point):
        the tent blend of the two integer levels around it, bilinear with wrap-around. The float64
        reference the renderer reproduces."""
        u = np.asarray(u_m, dtype=float)
        v = np.asarray(v_m, dtype=float)
        lv = np.broadcast_to(np.asarray(level, dtype=float), u.shape)
        out = np.zeros(u.shape)
        for k in range(math.floor(float(lv.min())), math.floor(float(lv.max())) + 2):
            w = np.maximum(0.0, 1.0 - np.abs(lv - k))
            sel = w > 0.0
            if not sel.any():
                continue
            img = self.level(k).astype(float)
            s = self.texel_m(k)
            out[sel] += w[sel] * _bilinear_wrap(img, u[sel] / s, v[sel] / s)
        return out


_SHARED: OrderedDict[TextureSpec, Texture] = OrderedDict()


def shared_texture(spec: TextureSpec) -> Texture:
    """One :class:`Texture` per spec for the whole process (a texture is a pure function of its
    spec, so worlds with the same seed share the cached levels)."""
    tex = _SHARED.get(spec)
    if tex is None:
        tex = Texture(spec)
        _SHARED[spec] = tex
        while len(_SHARED) > 4:
            _SHARED.popitem(last=False)
    else:
        _SHARED.move_to_end(spec)
    return tex


def _bilinear_wrap(img: NDArray[np.float64], col: NDArray[np.float64],
                   row: NDArray[np.float64]) -> NDArray[np.float64]:
    m_r, m_c = img.shape
    c0 = np.floor(col)
    r0 = np.floor(row)
    fc = col - c0
    fr = row - r0
    c0i = c0.astype(np.int64) % m_c
    r0i = r0.astype(np.int64) % m_r
    c1i = (c0i + 1) % m_c
    r1i = (r0i + 1) % m_r
    top = img[r0i, c0i] * (1 - fc) + img[r0i, c1i] * fc
    bot = img[r1i, c0i] * (1 - fc) + img[r1i, c1i] * fc
    return top * (1 - fr) + bot * fr
