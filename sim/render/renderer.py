"""Catadioptric renderer: the image of the hall from any robot pose, through the mirror model.

Once, from the calibration: every pixel inside the rim is back-projected to its ray (azimuth
and tangent of elevation in the mirror frame, which is the robot frame lifted by ``height``).
Per frame: the hall's surfaces are all vertical except floor and ceiling, so one horizontal
ray cast over ``azimuth_samples`` world azimuths gives the distance D and texture coordinate U
of the first vertical surface; each pixel interpolates D and U at its world azimuth, its hit
height is h + D tan(el), and a hit below 0 or above the ceiling lands on the floor or ceiling
instead. The texture coordinates become the maps of a single ``cv2.remap`` of the atlas.

Anti-aliasing: the atlas has a mip level at half resolution; pixels whose footprint covers more
than about 1.5 texels read a blend of the two levels (by footprint), so distant walls do not
shimmer as the robot moves.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from episervo.camera import Camera

from .hall import SceneAtlas, cast_vertical, check_pose_in_hall


class CatadioptricRenderer:
    """Renders mono8 (default) or bgr8 images of ``scene`` seen by ``camera``.

    camera: the true calibration. scene: a built :class:`SceneAtlas`. height: mirror focus
    above the floor, metres. azimuth_samples: resolution of the per-frame horizontal ray cast.
    """

    def __init__(
        self,
        camera: Camera,
        scene: SceneAtlas,
        height: float,
        azimuth_samples: int = 8192,
        colour: bool = False,
    ):
        self.camera, self.scene, self.height = camera, scene, float(height)
        self.colour = colour
        self.K = int(azimuth_samples)
        H, W = camera.height, camera.width
        vv, uu = np.mgrid[0:H, 0:W]
        px = np.column_stack([uu.ravel(), vv.ravel()]).astype(np.float64)
        x = camera._back_project(px)
        inside = np.isfinite(x[:, 0])
        self.index = np.flatnonzero(inside)
        x = x[inside]
        rho = np.hypot(x[:, 0], x[:, 1])
        az = np.arctan2(x[:, 1], x[:, 0])
        self.az = az.astype(np.float64)
        self.tan_el = (x[:, 2] / np.maximum(rho, 1e-12)).astype(np.float64)
        self.cos_az, self.sin_az = np.cos(az), np.sin(az)
        self.cos_el = rho / np.linalg.norm(x, axis=1)
        # angular size of a pixel (radians), from the neighbour one pixel to the right
        nb = px[inside] + np.array([1.0, 0.0])
        xn = camera._back_project(nb)
        dn = np.where(np.isfinite(xn), xn, x)
        u1 = x / np.linalg.norm(x, axis=1, keepdims=True)
        u2 = dn / np.linalg.norm(dn, axis=1, keepdims=True)
        self.pix_angle = np.arccos(np.clip(np.einsum("ij,ij->i", u1, u2), -1, 1))
        self.pix_angle = np.maximum(self.pix_angle, np.median(self.pix_angle) * 0.2)
        if self.K & (self.K - 1):
            raise ValueError(f"azimuth_samples must be a power of two, got {self.K}")
        self._alpha = np.arange(self.K) * (2 * math.pi / self.K)
        self._cs = (np.cos(self._alpha), np.sin(self._alpha))
        self._prepare_maps(camera)
        src = scene.atlas_bgr if colour else scene.atlas_gray
        self._lvl0 = src
        self._lvl1 = cv2.pyrDown(src)
        self._shape = (H, W)
        self._map_x = np.full(H * W, -10.0, np.float32)  # outside the rim: off the atlas
        self._map_y = np.full(H * W, -10.0, np.float32)
        self._wgt = np.zeros(H * W, np.float32)

    # ------------------------------------------------------------------ geometry
    def world_points_along(self, pose, az: np.ndarray, tan_el: np.ndarray) -> np.ndarray:
        """Exact ray cast (no azimuth table): (N,) mirror-frame azimuths and tangents of
        elevation -> (N, 3) world points hit, metres."""
        check_pose_in_hall(self.scene, pose)
        x0, y0, th = (float(v) for v in pose)
        sc = self.scene.scene
        alpha = np.mod(az + th, 2 * math.pi)
        D, _, _ = cast_vertical(self.scene, x0, y0, alpha)
        h = self.height
        z = h + D * tan_el
        vertical = (z >= 0.0) & (z <= sc.height)
        with np.errstate(divide="ignore"):
            r = np.where(tan_el < 0, -h / tan_el, (sc.height - h) / tan_el)
        r = np.where(vertical, D, r)
        Z = np.where(vertical, z, np.where(tan_el < 0, 0.0, sc.height))
        return np.column_stack([x0 + r * np.cos(alpha), y0 + r * np.sin(alpha), Z])

    def world_points(self, pose, pixels: np.ndarray) -> np.ndarray:
        """Ground truth: (N, 2) pixels (sub-pixel) -> (N, 3) world points seen there, metres;
        NaN rows outside the mirror."""
        x = self.camera.back_project(pixels)
        out = np.full((len(x), 3), np.nan)
        ok = np.isfinite(x[:, 0])
        if ok.any():
            xo = x[ok]
            rho = np.hypot(xo[:, 0], xo[:, 1])
            out[ok] = self.world_points_along(
                pose, np.arctan2(xo[:, 1], xo[:, 0]), xo[:, 2] / np.maximum(rho, 1e-12)
            )
        return out

    def _prepare_maps(self, camera: Camera) -> None:
        """Per-pixel constants of the fast path (float32): every per-frame quantity is then a
        table lookup plus a few multiply-adds (see :meth:`_maps`)."""
        sc, sa = self.scene.scene, self.scene
        h, ft = self.height, sc.floor_texels_per_m
        f32 = np.float32
        te = self.tan_el
        self._f_az = (np.mod(self.az, 2 * math.pi) * (self.K / (2 * math.pi))).astype(f32)
        self._f_tan = te.astype(f32)
        below = te < 0
        with np.errstate(divide="ignore"):
            self._f_cat = (self.cos_az / te).astype(f32)
            self._f_sat = (self.sin_az / te).astype(f32)
        self._f_kfc = np.where(below, -h * ft, (sc.height - h) * ft).astype(f32)
        base = np.where(below[:, None], np.array(sa.floor_offset), np.array(sa.ceiling_offset))
        self._f_bx = (base[:, 0] + sc.half_x * ft).astype(f32)
        self._f_by = (base[:, 1] + sc.half_y * ft).astype(f32)
        q = self.pix_angle / self.cos_el
        self._f_q = q.astype(f32)
        with np.errstate(divide="ignore"):
            r_fc = np.where(below, -h / te, (sc.height - h) / te)
        self._f_fp_fc = (r_fc * q * ft).astype(f32)
        n_pad = -(-len(te) // 1024) * 1024
        self._f_pad = np.zeros(n_pad, f32)
        self._f_zero = np.zeros((n_pad // 1024, 1024), f32)
        self._f_lo = f32(-h * sc.texels_per_m)
        self._f_hi = f32((sc.height - h) * sc.texels_per_m)

    def _maps(self, pose):
        """Atlas coordinates (mx, my) and texel footprint for every inside-rim pixel, float32.

        Vertical surfaces: mx = A(alpha), my = B(alpha) - C(alpha) tan(el) with
        A = x offset + U t, B = y offset + (H - h) t, C = D t, tabulated per world azimuth and
        interpolated (nearest across surface edges). Floor and ceiling: r = k / tan(el) is fixed
        per pixel, so their coordinates are base + pose offset + k (cos, sin)(az + theta) /
        tan(el), with cos/tan and sin/tan precomputed.
        """
        check_pose_in_hall(self.scene, pose)
        x0, y0, th = (float(v) for v in pose)
        sa, sc = self.scene, self.scene.scene
        t, ft, h = sc.texels_per_m, sc.floor_texels_per_m, self.height
        D, S, U = cast_vertical(sa, x0, y0, self._alpha, self._cs)
        off = sa.vertical_offsets[S]
        # the table as a 1-row, 4-channel float image: (A, B, C, edge), wrapped by one entry
        T = np.empty((1, self.K + 1, 4), np.float32)
        T[0, :-1, 0] = off[:, 0] + U * t
        T[0, :-1, 1] = off[:, 1] + (sc.height - h) * t
        T[0, :-1, 2] = D * t
        Sn, Un = np.roll(S, -1), np.roll(U, -1)
        T[0, :-1, 3] = (S != Sn) | (np.abs(Un - U) > 0.5)  # discontinuity after entry k
        T[0, -1] = T[0, 0]
        f = self._f_az + np.float32(np.mod(th, 2 * math.pi) * self.K / (2 * math.pi))
        n = len(f)
        fpad = self._f_pad
        fpad[:n] = np.where(f >= self.K, f - self.K, f)
        fm, zero = fpad.reshape(-1, 1024), self._f_zero  # remap wants < 32767 columns
        Ti = cv2.remap(T, fm, zero, cv2.INTER_LINEAR).reshape(-1, 4)[:n]
        # next to a surface edge (the interpolated edge flag is > 0): take the nearest entry
        e = np.flatnonzero(Ti[:, 3] > 0)
        Ti[e, :3] = T[0, np.rint(fpad[e]).astype(np.int64), :3]
        dz = Ti[:, 2] * self._f_tan  # D t tan(el): hit height offset
        vertical = (dz >= self._f_lo) & (dz <= self._f_hi)
        c, s = np.float32(math.cos(th)), np.float32(math.sin(th))
        fcx = self._f_bx + np.float32(x0 * ft) + self._f_kfc * (self._f_cat * c - self._f_sat * s)
        fcy = self._f_by + np.float32(y0 * ft) + self._f_kfc * (self._f_sat * c + self._f_cat * s)
        mx = np.where(vertical, Ti[:, 0], fcx)
        my = np.where(vertical, Ti[:, 1] - dz, fcy)
        fp = np.where(vertical, Ti[:, 2] * self._f_q, self._f_fp_fc)
        return mx, my, fp

    # ------------------------------------------------------------------ public
    def render(self, pose) -> np.ndarray:
        """The image at ``pose_world_robot`` (x m, y m, theta rad): (H, W) uint8, or (H, W, 3)
        BGR when ``colour``. Pixels outside the mirror rim are 0."""
        mx, my, fp = self._maps(pose)
        H, W = self._shape
        map_x, map_y, wgt = self._map_x, self._map_y, self._wgt
        map_x[self.index] = mx
        map_y[self.index] = my
        # blend toward the half-resolution level where a pixel covers > 1.5 texels
        wgt[self.index] = np.clip((fp - 1.5) * np.float32(1 / 1.5), 0.0, 1.0)
        mxf, myf = map_x.reshape(H, W), map_y.reshape(H, W)
        img0 = cv2.remap(self._lvl0, mxf, myf, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        img1 = cv2.remap(
            self._lvl1,
            mxf * 0.5,
            myf * 0.5,
            cv2.INTER_LINEAR,  # pyrDown: x / 2
            borderMode=cv2.BORDER_CONSTANT,
        )
        w1 = wgt.reshape(H, W)
        return cv2.blendLinear(img0, img1, 1.0 - w1, w1)

    def ground_truth(self, pose) -> np.ndarray:
        """(H, W, 3) world point seen at each pixel centre, metres; NaN outside the mirror rim."""
        H, W = self._shape
        out = np.full((H * W, 3), np.nan)
        out[self.index] = self.world_points_along(pose, self.az, self.tan_el)
        return out.reshape(H, W, 3)
