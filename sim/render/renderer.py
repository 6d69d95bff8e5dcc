"""Catadioptric renderer: the image of the hall from any robot pose, through the mirror model.

Once, from the calibration: every pixel inside the rim is back-projected to its ray (azimuth
and tangent of elevation in the mirror frame, which is the robot frame lifted by ``height``).
Per frame: the hall's surfaces are all vertical except floor and ceiling, so one horizontal
ray cast over ``azimuth_samples`` world azimuths gives the distance D and texture coordinate U
of the first vertical surface; each pixel interpolates D and U at its world azimuth, its hit
height is h + D tan(el), and a hit below 0 or above the ceiling lands on the floor or ceiling
instead. The texture coordinates become the maps of a single ``cv2.remap`` of the atlas.

Anti-aliasing: the atlas has a mip level at half resolution beside it; pixels whose footprint
covers more than 1.5 texels read that level, so distant walls do not shimmer as the robot
moves. Per frame that is one ray cast over the azimuth table, a few passes of OpenCV over
precomputed per-pixel images, and one ``cv2.remap`` (benchmarks/bench_render_track.py gives
the time as a ratio to a bare remap).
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
        # the atlas and, beside it, its half-resolution level (mip 1)
        lvl1 = cv2.pyrDown(src)
        self._atlas = np.zeros(
            (src.shape[0], src.shape[1] + lvl1.shape[1]) + src.shape[2:], np.uint8
        )
        self._atlas[:, : src.shape[1]] = src
        self._atlas[: lvl1.shape[0], src.shape[1] :] = lvl1
        self._lvl1_x = np.float32(src.shape[1])
        self._shape = (H, W)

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
        """Per-pixel constants of the fast path, as full (H, W) float32 images so that every
        per-frame step is one OpenCV or numpy pass over contiguous memory (no scatter).
        Pixels outside the rim get constants that send them off the atlas (black)."""
        sc, sa = self.scene.scene, self.scene
        h, ft, t = self.height, sc.floor_texels_per_m, sc.texels_per_m
        H, W = camera.height, camera.width
        n = H * W

        def full(vals, fill) -> np.ndarray:
            a = np.full(n, fill, np.float32)
            a[self.index] = vals
            return a.reshape(H, W)

        te = self.tan_el
        K = self.K
        self._f_az = full(np.mod(self.az, 2 * math.pi) * (K / (2 * math.pi)), 0.0)
        self._f_tan = full(te, 1e6)  # outside the rim: never a wall's hit height
        below = te < 0
        with np.errstate(divide="ignore"):
            kfc = np.where(below, -h * ft, (sc.height - h) * ft)
            r_fc = np.where(below, -h / te, (sc.height - h) / te)
        # floor and ceiling: atlas = base + pose offset + kfc (cos, sin)(az + theta) / tan(el)
        #                          = base + pose offset + (P c - Q s, P s + Q c)
        self._f_P = full(kfc * self.cos_az / te, 0.0)
        self._f_Q = full(kfc * self.sin_az / te, 0.0)
        base = np.where(below[:, None], np.array(sa.floor_offset), np.array(sa.ceiling_offset))
        self._f_bx = full(base[:, 0] + sc.half_x * ft, -1e7)
        self._f_by = full(base[:, 1] + sc.half_y * ft, -1e7)
        # mip level: a pixel covering more than 1.5 texels reads the half-resolution level;
        # for walls that is C q > 1.5 (C = D t), for floor and ceiling a fixed set of pixels
        q = self.pix_angle / self.cos_el
        self._f_thr = full(1.5 / np.maximum(q, 1e-12), 1e30)
        self._far_fc = ((full(r_fc * q * ft, 0.0) > 1.5) * 255).astype(np.uint8)
        self._f_lo, self._f_hi = -h * t, (sc.height - h) * t
        self._zero = np.zeros((H, W), np.float32)
        # per-azimuth tables over two turns (k + K = k), so the pose's rotation is a shift of
        # the lookup with no wrap-around test per pixel
        # (2K + 1 entries: the lookup reaches up to 2K, which interpolates with entry 0)
        self._TA = np.empty((1, 2 * K + 1), np.float32)
        self._TB = np.empty((1, 2 * K + 1), np.float32)
        self._TC = np.empty((1, 2 * K + 1), np.float32)

    def _maps(self, pose) -> tuple[np.ndarray, np.ndarray]:
        """Atlas coordinates (mx, my) of every pixel, (H, W) float32, for ``pose``.

        Vertical surfaces: mx = A(alpha), my = B(alpha) - C(alpha) tan(el), with A = x offset
        + U t, B = y offset + (H - h) t and C = D t tabulated per world azimuth: A and C
        interpolated linearly, B (constant per surface) taken nearest. Next to a surface edge
        (B is NaN there) the pixel takes the nearest entry of all three, so no pixel blends
        two surfaces. Floor and ceiling: r = k / tan(el) is fixed per pixel, so their
        coordinates are base + pose offset + (P c - Q s, P s + Q c). Pixels covering more
        than 1.5 texels are sent to the half-resolution level beside the atlas.
        """
        check_pose_in_hall(self.scene, pose)
        x0, y0, th = (float(v) for v in pose)
        sa, sc = self.scene, self.scene.scene
        t, ft, h, K = sc.texels_per_m, sc.floor_texels_per_m, self.height, self.K
        D, S, U = cast_vertical(sa, x0, y0, self._alpha, self._cs)
        off = sa.vertical_offsets[S]
        a_k = off[:, 0] + U * t
        b_k = off[:, 1] + (sc.height - h) * t
        Sn, Un = np.roll(S, -1), np.roll(U, -1)
        edge = (S != Sn) | (np.abs(Un - U) > 0.5)  # a discontinuity after entry k
        b_flag = np.where(edge | np.roll(edge, 1), np.nan, b_k)
        for T, v in ((self._TA, a_k), (self._TB, b_flag), (self._TC, D * t)):
            T[0, :K] = v
            T[0, K : 2 * K] = v
            T[0, 2 * K] = v[0]
        f = self._f_az + np.float32(np.mod(th, 2 * math.pi) * K / (2 * math.pi))
        A = cv2.remap(self._TA, f, self._zero, cv2.INTER_LINEAR)
        B = cv2.remap(self._TB, f, self._zero, cv2.INTER_NEAREST)
        C = cv2.remap(self._TC, f, self._zero, cv2.INTER_LINEAR)
        e = np.flatnonzero(np.isnan(B))
        if len(e):  # next to an edge: the nearest entry of every table
            k = np.rint(f.ravel()[e]).astype(np.int64) % K
            A.ravel()[e] = a_k[k]
            B.ravel()[e] = b_k[k]
            C.ravel()[e] = D[k] * t
        dz = C * self._f_tan  # D t tan(el): the hit height's offset in texels
        vertical = cv2.inRange(dz, self._f_lo, self._f_hi)
        c, s = math.cos(th), math.sin(th)
        mx = cv2.addWeighted(self._f_P, c, self._f_Q, -s, x0 * ft)
        mx += self._f_bx
        my = cv2.addWeighted(self._f_P, s, self._f_Q, c, y0 * ft)
        my += self._f_by
        cv2.copyTo(A, vertical, mx)
        B -= dz
        cv2.copyTo(B, vertical, my)
        far = cv2.compare(C, self._f_thr, cv2.CMP_GT)
        cv2.bitwise_and(far, vertical, dst=far)
        cv2.bitwise_or(far, cv2.bitwise_and(self._far_fc, cv2.bitwise_not(vertical)), dst=far)
        # level 1 (pyrDown): texel i of it is centred on level 0's 2i + 0.5
        hx = mx * np.float32(0.5)
        hx += self._lvl1_x - np.float32(0.25)
        cv2.copyTo(hx, far, mx)
        hy = my * np.float32(0.5)
        hy -= np.float32(0.25)
        cv2.copyTo(hy, far, my)
        return mx, my

    # ------------------------------------------------------------------ public
    def render(self, pose) -> np.ndarray:
        """The image at ``pose_world_robot`` (x m, y m, theta rad): (H, W) uint8, or (H, W, 3)
        BGR when ``colour``. Pixels outside the mirror rim are 0. One ``cv2.remap`` of the
        atlas (both mip levels side by side) per frame."""
        mx, my = self._maps(pose)
        return cv2.remap(self._atlas, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def ground_truth(self, pose) -> np.ndarray:
        """(H, W, 3) world point seen at each pixel centre, metres; NaN outside the mirror rim."""
        H, W = self._shape
        out = np.full((H * W, 3), np.nan)
        out[self.index] = self.world_points_along(pose, self.az, self.tan_el)
        return out.reshape(H, W, 3)
