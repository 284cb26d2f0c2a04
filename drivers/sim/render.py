"""Synthetic downward camera: exact ray-plane rendering of the textured terrain.

For a camera at ``p_ned`` with attitude ``R_ned_frd`` and mounting ``R_frd_cam`` a camera ray ``r``
(any scale) hits the plane ``<n, X> = offset`` at ``X = C + d R r / <n, R r>`` (``R = R_ned_frd
R_frd_cam``, ``d`` the camera's distance to the plane), whose texture coordinates are projective in
r: ``[u, v, 1] ~ G r`` with ``G = [a_uᵀ((C - o) gᵀ + d R); a_vᵀ((C - o) gᵀ + d R); gᵀ]`` and ``g =
Rᵀ n``. So:

- undistorted pinhole, one facet filling the view: one homography, ``cv2.warpPerspective`` of a
  texture level (the fast path, ~0.2 ms at 320x240);
- distortion or fisheye: ``G`` applied to precomputed per-pixel rays (``cv2.transform``), then
  ``cv2.remap``;
- several facets in view (ramp edge, step): per pixel the nearest valid hit (largest inverse depth
  ``<g, r>/d`` among facets whose hit lies within their bounds) selects the facet.

The texture (drivers/sim/texture.py) is world-fixed and mip-mapped: the level follows the ground
footprint of a pixel at the image centre, two levels blended. Optional sensor noise (a bank of
pre-drawn noise frames picked by the injected generator) and motion blur (average over poses).

Pixel convention as the core camera model: pixel centres at integer coordinates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers.sim.terrain import Plane, Terrain
from drivers.sim.texture import Texture, TextureSpec, shared_texture
from groundstation.core.camera import CameraKind, CameraModel, pixel_to_cam_ray, sphere_to_pixel

Arr = NDArray[np.float64]
U8 = NDArray[np.uint8]
F32 = NDArray[np.float32]


def _u8(img: cv2.typing.MatLike) -> U8:
    """An OpenCV result that is 8-bit by construction (the stubs type every result as a MatLike
    of any dtype); no copy."""
    return np.asarray(img, dtype=np.uint8)


def _f32(img: cv2.typing.MatLike) -> F32:
    """An OpenCV result that is float32 by construction; no copy."""
    return np.asarray(img, dtype=np.float32)

_FLAGS = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP


@dataclass(frozen=True, slots=True)
class RenderOptions:
    noise_std: float = 0.0
    """additive Gaussian sensor noise, grey levels"""
    sky_value: int = 200
    """intensity of rays that hit no terrain"""
    lod_bias: float = 0.0
    """added to the texture level (positive = blurrier)"""
    blend_levels: bool = True
    """blend two texture levels (no popping when the height changes); False = one warp"""
    noise_bank: int = 16


class Renderer:
    """Renders (H, W) uint8 images of a terrain for one camera model."""

    def __init__(self, camera: CameraModel, planes: Sequence[Plane] | Terrain,
                 texture: Texture | TextureSpec | None = None,
                 options: RenderOptions | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.camera = camera
        self.planes: tuple[Plane, ...] = tuple(
            planes.planes if isinstance(planes, Terrain) else planes)
        if not self.planes:
            raise ValueError("the renderer needs at least one plane")
        # a texture is a pure function of its spec: renderers of the same spec share one cache
        self.texture = (texture if isinstance(texture, Texture)
                        else shared_texture(texture or TextureSpec()))
        self.options = options or RenderOptions()
        self._rng = rng if rng is not None else np.random.default_rng(0)
        w, h = camera.width_px, camera.height_px
        self._size = (w, h)
        self.ideal_pinhole = camera.kind is CameraKind.PINHOLE and not any(camera.dist)
        uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        uv = np.column_stack([uu.ravel(), vv.ravel()])
        if self.ideal_pinhole:
            rays = np.column_stack([(uv[:, 0] - camera.cx) / camera.fx,
                                    (uv[:, 1] - camera.cy) / camera.fy, np.ones(len(uv))])
        else:
            rays = pixel_to_cam_ray(uv, camera)
        self._rays = np.ascontiguousarray(rays.reshape(h, w, 3).astype(np.float32))
        # log2 of each pixel's angular size (sqrt of its solid angle), for per-pixel levels
        grid = rays.reshape(h, w, 3) / np.linalg.norm(rays.reshape(h, w, 3), axis=2, keepdims=True)
        du = np.gradient(grid, axis=1)
        dv = np.gradient(grid, axis=0)
        solid = np.linalg.norm(np.cross(du, dv), axis=2)
        self._log2_alpha = (0.5 * np.log2(np.maximum(solid, 1e-12))).astype(np.float32)
        self._K_inv = np.linalg.inv(camera.K)
        # texels of wrap-around padding: half the image at up to 2.5 texels per pixel
        self._pad = int(min(math.ceil(1.25 * max(w, h)), 2 * self.texture.size_px))
        corners = np.array([[0.0, 0.0], [w - 1.0, 0.0], [w - 1.0, h - 1.0], [0.0, h - 1.0]])
        self._corner_rays = np.column_stack([(corners[:, 0] - camera.cx) / camera.fx,
                                             (corners[:, 1] - camera.cy) / camera.fy, np.ones(4)])
        c_uv = np.array([[(w - 1) / 2.0, (h - 1) / 2.0], [0, 0], [w - 1, 0], [0, h - 1],
                         [w - 1, h - 1], [(w - 1) / 2, 0], [(w - 1) / 2, h - 1], [0, (h - 1) / 2],
                         [w - 1, (h - 1) / 2]], dtype=float)
        self._probe_rays = pixel_to_cam_ray(c_uv, camera)
        self._noise: U8 | None = None
        self._noise_k = 0
        if self.options.noise_std > 0.0:
            bank = self._rng.normal(128.0, self.options.noise_std,
                                    (self.options.noise_bank, h, w))
            self._noise = np.clip(np.rint(bank), 0, 255).astype(np.uint8)
        self.last_level: float = float("nan")
        self.last_planes: tuple[int, ...] = ()

    # --- geometry -------------------------------------------------------------------------------

    def _plane_matrix(self, pl: Plane, C: Arr, R: Arr) -> tuple[Arr, float]:
        """(G, d): camera ray -> homogeneous texture metres (u_tex, v, 1), and the distance d."""
        n = pl.normal_ned
        d = pl.offset_m - float(n @ C)
        g = R.T @ n
        base = np.outer(C - pl.origin_ned, g) + d * R
        G = np.vstack([pl.axis_u_ned @ base + pl.tex_u0_m * g, pl.axis_v_ned @ base, g])
        return G, d

    def _validity_matrix(self, pl: Plane, G: Arr) -> Arr:
        """Rows a_i such that the hit of ray r is valid (in front, within bounds) iff a_i·r > 0."""
        g = G[2]
        u_row = G[0] - pl.tex_u0_m * g  # u (plane coordinate) numerator
        rows = [g]
        if math.isfinite(pl.u_min_m):
            rows.append(u_row - pl.u_min_m * g)
        if math.isfinite(pl.u_max_m):
            rows.append(pl.u_max_m * g - u_row)
        return np.vstack(rows)

    def cast(self, rays_cam: ArrayLike, p_ned: ArrayLike, R_ned_frd: ArrayLike
             ) -> tuple[Arr, NDArray[np.int64], Arr]:
        """First terrain hit of camera-frame rays (N, 3): world points (N, 3), facet index (-1 =
        none) and range along the unit ray (N,). float64 reference for tests and truth."""
        r = np.atleast_2d(np.asarray(rays_cam, dtype=float))
        r = r / np.linalg.norm(r, axis=1, keepdims=True)
        C = np.asarray(p_ned, dtype=float)
        R = np.asarray(R_ned_frd, dtype=float) @ self.camera.R_frd_cam
        best_q = np.full(len(r), 0.0)
        best_i = np.full(len(r), -1, dtype=np.int64)
        for i, pl in enumerate(self.planes):
            G, d = self._plane_matrix(pl, C, R)
            if d <= 0.0:
                continue
            valid = np.all(r @ self._validity_matrix(pl, G).T > 0.0, axis=1)
            q = (r @ G[2]) / d
            take = valid & (q > best_q)
            best_q[take] = q[take]
            best_i[take] = i
        with np.errstate(divide="ignore"):
            rng_m = np.where(best_i >= 0, 1.0 / best_q, np.inf)
        X = np.full((len(r), 3), np.nan)
        hit = best_i >= 0
        X[hit] = C[None, :] + rng_m[hit, None] * (r[hit] @ R.T)
        return X, best_i, rng_m

    def project(self, X_ned: ArrayLike, p_ned: ArrayLike, R_ned_frd: ArrayLike
                ) -> tuple[Arr, NDArray[np.bool_]]:
        """Pixels of world points through the core camera model (no occlusion test)."""
        X = np.atleast_2d(np.asarray(X_ned, dtype=float))
        p_frd = (X - np.asarray(p_ned, dtype=float)) @ np.asarray(R_ned_frd, dtype=float)
        return sphere_to_pixel(p_frd / np.linalg.norm(p_frd, axis=1, keepdims=True), self.camera)

    def texture_coords(self, X_ned: ArrayLike, plane_index: ArrayLike) -> tuple[Arr, Arr]:
        """Texture coordinates (u_tex, v) metres of world points on the given facets."""
        X = np.atleast_2d(np.asarray(X_ned, dtype=float))
        idx = np.asarray(plane_index)
        u = np.full(len(X), np.nan)
        v = np.full(len(X), np.nan)
        for i, pl in enumerate(self.planes):
            m = idx == i
            if m.any():
                rel = X[m] - pl.origin_ned
                u[m] = rel @ pl.axis_u_ned + pl.tex_u0_m
                v[m] = rel @ pl.axis_v_ned
        return u, v

    def level_for(self, p_ned: ArrayLike, R_ned_frd: ArrayLike) -> float:
        """Texture level: pixel footprint at the centre ray's hit (else the nearest probe hit)."""
        X, idx, rng_m = self.cast(self._probe_rays[:1], p_ned, R_ned_frd)
        if idx[0] < 0:  # the optical axis misses the terrain: the nearest of the other probes
            X, idx, rng_m = self.cast(self._probe_rays, p_ned, R_ned_frd)
        R = np.asarray(R_ned_frd, dtype=float) @ self.camera.R_frd_cam
        foot = []
        for j in range(len(idx)):
            if idx[j] < 0:
                continue
            n = self.planes[idx[j]].normal_ned
            cos_g = abs(float(n @ (R @ self._probe_rays[j])))
            foot.append(rng_m[j] / self.camera.fx / math.sqrt(max(cos_g, 0.05)))
            if j == 0:
                break
        if not foot:
            return math.nan
        f = foot[0] if idx[0] >= 0 else min(foot)
        return self.texture.level_of(f) + self.options.lod_bias

    # --- rendering ------------------------------------------------------------------------------

    def render(self, p_ned: ArrayLike, R_ned_frd: ArrayLike,
               rng: np.random.Generator | None = None) -> U8:
        """The camera image (H, W) uint8 at pose (p_ned, R_ned_frd); noise from ``rng`` (or the
        renderer's generator) when enabled."""
        img = self._render_clean(np.asarray(p_ned, dtype=float), np.asarray(R_ned_frd, dtype=float))
        return self._add_noise(img, rng)

    def render_exposure(self, poses: Sequence[tuple[ArrayLike, ArrayLike]],
                        rng: np.random.Generator | None = None) -> U8:
        """Motion blur: the average of clean renders over the poses of the exposure, then noise."""
        if len(poses) == 1:
            return self.render(*poses[0], rng=rng)
        acc = np.zeros(self._size[::-1], dtype=np.float32)
        for p, R in poses:
            acc += self._render_clean(np.asarray(p, dtype=float), np.asarray(R, dtype=float))
        img = np.clip(np.rint(acc / len(poses)), 0, 255).astype(np.uint8)
        return self._add_noise(img, rng)

    def _add_noise(self, img: U8, rng: np.random.Generator | None) -> U8:
        if self._noise is None:
            return img
        g = rng if rng is not None else self._rng
        # never the same noise twice in a row: a real sensor's never repeats, and two identical
        # frames are what the front-end takes for frozen video
        k = (self._noise_k + 1 + int(g.integers(len(self._noise) - 1))) % len(self._noise)
        self._noise_k = k
        return _u8(cv2.addWeighted(img, 1.0, self._noise[k], 1.0, -128.0))

    def _levels(self, level: float) -> list[tuple[int, float]]:
        k0 = math.floor(level)
        frac = level - k0
        if not self.options.blend_levels:
            return [(round(level), 1.0)]
        if frac < 1e-3:
            return [(k0, 1.0)]
        if frac > 1.0 - 1e-3:
            return [(k0 + 1, 1.0)]
        return [(k0, 1.0 - frac), (k0 + 1, frac)]

    def _texel_matrix(self, G: Arr, k: int, ref_ray: Arr) -> Arr:
        """G scaled to texels of the padded level k, shifted by whole periods so that the
        reference ray maps into the central period (OpenCV keeps warp coordinates in 16-bit
        integers, and sampling inside the padded image avoids its slow border path)."""
        s = self.texture.texel_m(k)
        T = np.diag([1.0 / s, 1.0 / s, 1.0]) @ G
        h = T @ ref_ray
        m = self.texture.size_px
        du = dv = 0.0
        if h[2] > 0:
            du = math.floor(h[0] / h[2] / m) * m
            dv = math.floor(h[1] / h[2] / m) * m
        return np.array([[1.0, 0.0, self._pad - du], [0.0, 1.0, self._pad - dv],
                         [0.0, 0.0, 1.0]]) @ T

    def _level_image(self, k: int) -> U8:
        return self.texture.level_padded(k, self._pad)

    def _render_clean(self, C: Arr, R_ned_frd: Arr) -> U8:
        R = R_ned_frd @ self.camera.R_frd_cam
        level = self.level_for(C, R_ned_frd)
        self.last_level = level
        w, h = self._size
        if not math.isfinite(level):
            self.last_planes = ()
            return np.full((h, w), self.options.sky_value, dtype=np.uint8)
        levels = self._levels(level)
        k0 = math.floor(level)
        self.texture.prefetch([k0 - 1, k0 + 2], self._pad)  # neighbours, before they are needed
        mats = []
        for i, pl in enumerate(self.planes):
            G, d = self._plane_matrix(pl, C, R)
            if d > 0.0:
                mats.append((i, pl, G, d))
        full = self._single_plane(mats) if self.ideal_pinhole else None
        if full is not None:
            i, G = full
            self.last_planes = (i,)
            return self._warp(G, levels)
        return self._render_general(mats, levels)

    def _single_plane(self, mats: list[tuple[int, Plane, Arr, float]]) -> tuple[int, Arr] | None:
        """(index, G) when one facet is valid over the whole image and no other anywhere (exact for
        the ideal pinhole: validity is linear in pixel coordinates)."""
        w, h = self._size
        full_i = None
        for i, pl, G, _ in mats:
            A = self._validity_matrix(pl, G)
            vals = self._corner_rays @ A.T  # (4 corners, rows)
            if np.all(vals > 0.0):
                if full_i is not None:
                    return None
                full_i = (i, G)
            elif _polygon_nonempty(A @ self._K_inv, w, h):
                return None
        return full_i

    def _warp(self, G: Arr, levels: list[tuple[int, float]], ref: Arr | None = None,
              rect: tuple[int, int, int, int] | None = None) -> U8:
        """Homography render of one facet (ideal pinhole), optionally of an image rectangle
        (x0, y0, w, h) only."""
        if ref is None:
            ref = np.array([0.0, 0.0, 1.0])
        shift = np.eye(3)
        size = self._size
        if rect is not None:
            shift[0, 2], shift[1, 2] = rect[0], rect[1]
            size = (rect[2], rect[3])
        outs = []
        for k, wgt in levels:
            H = self._texel_matrix(G, k, ref) @ self._K_inv @ shift
            outs.append((cv2.warpPerspective(self._level_image(k), H, size, flags=_FLAGS,
                                             borderMode=cv2.BORDER_WRAP), wgt))
        if len(outs) == 1:
            return _u8(outs[0][0])
        return _u8(cv2.addWeighted(outs[0][0], outs[0][1], outs[1][0], outs[1][1], 0.0))

    def _render_general(self, mats: list[tuple[int, Plane, Arr, float]],
                        levels: list[tuple[int, float]]) -> U8:
        """Per-pixel nearest valid facet; each facet rendered whole, composited by masks."""
        w, h = self._size
        rays = self._rays
        qs = []
        best_q = np.zeros((h, w), dtype=np.float32)
        for _i, pl, G, d in mats:
            A = self._validity_matrix(pl, G).astype(np.float32)
            vmin = cv2.transform(rays, A[:1])
            for row in A[1:]:
                vmin = cv2.min(vmin, cv2.transform(rays, row[None, :]))
            _, valid = cv2.threshold(vmin, 0.0, 1.0, cv2.THRESH_BINARY)
            # inverse depth <g, r>/d where the hit is valid, else 0
            q = _f32(cv2.multiply(cv2.transform(rays, (G[2] / d)[None, :].astype(np.float32)),
                                  valid))
            qs.append(q)
            best_q = _f32(cv2.max(best_q, q))
        out = np.full((h, w), self.options.sky_value, dtype=np.uint8)
        used = []
        for (i, _pl, G, _d), q in zip(mats, qs, strict=True):
            # OpenCV takes a scalar src2 ("array or a scalar"); its stubs list arrays only
            positive = cv2.compare(q, 0.0, cv2.CMP_GT)  # type: ignore[call-overload]
            mask = _u8(cv2.bitwise_and(cv2.compare(q, best_q, cv2.CMP_GE), positive))
            x0, y0, bw, bh = cv2.boundingRect(mask)
            if bw == 0 or bh == 0:
                continue
            used.append(i)
            roi = (slice(y0, y0 + bh), slice(x0, x0 + bw))
            m_roi = mask[roi]
            q_roi = q[roi]
            # the wrap-around reference: the nearest point of the facet in view
            _, _, _, loc = cv2.minMaxLoc(q_roi, m_roi)
            ref = rays[y0 + loc[1], x0 + loc[0]].astype(float)
            if self.ideal_pinhole:
                img = self._warp(G, levels, ref, (x0, y0, bw, bh))
            else:
                img = self._remap_lod(G, _d, ref, roi, q_roi, m_roi)
            out_roi = out[roi]
            cv2.copyTo(img, m_roi, out_roi)
        self.last_planes = tuple(used)
        return out

    def _remap_lod(self, G: Arr, d: float, ref: Arr, roi: tuple[slice, slice],
                   q: NDArray[np.float32], mask: U8) -> U8:
        """Remap render of one facet with a per-pixel texture level (distortion, fisheye: the
        footprint varies across the image). Footprint = alpha / (q sqrt(cos)), with alpha the
        pixel's angular size, q = 1/range and cos = <g, r> = q d for unit rays."""
        rays = np.ascontiguousarray(self._rays[roi])
        qc = np.maximum(q, 1e-9)
        lv = (self._log2_alpha[roi] - 1.5 * np.log2(qc) - 0.5 * math.log2(max(d, 1e-9))
              - math.log2(self.texture.spec.base_texel_m) + self.options.lod_bias)
        lo, hi, _, _ = cv2.minMaxLoc(lv, mask)
        if not self.options.blend_levels:
            lv = np.rint(lv)
        k_lo = math.floor(lo)
        k_hi = min(math.floor(hi) + 1, k_lo + 5)
        lv = np.clip(lv, k_lo, k_hi).astype(np.float32)
        acc = np.zeros(lv.shape, dtype=np.float32)
        for k in range(k_lo, k_hi + 1):
            wk = np.maximum(0.0, 1.0 - np.abs(lv - k)).astype(np.float32)
            if not wk.any():
                continue
            T32 = self._texel_matrix(G, k, ref).astype(np.float32)
            hu, hv, hw = (cv2.transform(rays, T32[j:j + 1]) for j in range(3))
            part = cv2.remap(self._level_image(k), cv2.divide(hu, hw), cv2.divide(hv, hw),
                             cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            acc += wk * part
        return np.clip(np.rint(acc), 0, 255).astype(np.uint8)


def _polygon_nonempty(A_px: Arr, w: int, h: int) -> bool:
    """Whether {pixel x in [0, w-1] x [0, h-1] : A_px @ [x, y, 1] > 0 for every row} is non-empty
    (Sutherland-Hodgman clipping of the image rectangle)."""
    poly = [np.array([0.0, 0.0]), np.array([w - 1.0, 0.0]), np.array([w - 1.0, h - 1.0]),
            np.array([0.0, h - 1.0])]
    for a in A_px:
        nxt = []
        n = len(poly)
        for j in range(n):
            P, Q = poly[j], poly[(j + 1) % n]
            fp = a[0] * P[0] + a[1] * P[1] + a[2]
            fq = a[0] * Q[0] + a[1] * Q[1] + a[2]
            if fp > 0:
                nxt.append(P)
            if (fp > 0) != (fq > 0) and fp != fq:
                t = fp / (fp - fq)
                nxt.append(P + t * (Q - P))
        poly = nxt
        if len(poly) < 3:
            return False
    # a degenerate sliver (zero area) counts as empty
    area = 0.0
    for j in range(len(poly)):
        P, Q = poly[j], poly[(j + 1) % len(poly)]
        area += P[0] * Q[1] - P[1] * Q[0]
    return abs(area) > 1e-9
