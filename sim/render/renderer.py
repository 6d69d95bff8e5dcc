"""Catadioptric renderer: the image of the hall from any robot pose, through the mirror model.

Once, from the calibration: every pixel inside the rim is back-projected to its ray (azimuth
and tangent of elevation in the mirror frame, which is the robot frame lifted by ``height``).
Per frame: the hall's surfaces are all vertical except floor and ceiling, so one horizontal
ray cast over ``azimuth_samples`` world azimuths gives the distance D and texture coordinate U
of the first vertical surface; each pixel interpolates D and U at its world azimuth, its hit
height is h + D tan(el), and a hit below 0 or above the ceiling lands on the floor or ceiling
instead. The texture coordinates become the maps of a single ``cv2.remap`` of the atlas.

The ray cast turns with the robot (entry k is the mirror azimuth 2 pi k / K), so each pixel's
place in the tables is fixed by the calibration.

Anti-aliasing: beside the atlas lies a low-passed copy of it at full resolution (its half-
resolution level, brought back up); pixels whose footprint covers more than 1.5 texels read
that copy, a constant offset away, so distant walls do not shimmer as the robot moves. Per
frame that is one ray cast over the azimuth table, one compiled pass over the pixels inside
the rim (:mod:`.kernel`) and one ``cv2.remap`` (benchmarks/bench_render_track.py gives the
time as a ratio to a bare remap).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from episervo.camera import Camera

from .hall import SceneAtlas, cast_vertical, check_pose_in_hall
from ..mount import Mount
from .kernel import BX, BY, N_CONSTS, P, Q, TAN, THR, atlas_coords


TABLE_OVERSAMPLING = 8  # table entries per ray of the cast
TABLE_COLS = 512  # row length of the oversampled tables (OpenCV's remap wants < 32767)


class CatadioptricRenderer:
    """Renders mono8 (default) or bgr8 images of ``scene`` seen by ``camera``.

    camera: the true calibration. scene: a built :class:`SceneAtlas`. height: mirror focus
    above the floor, metres. azimuth_samples: resolution of the per-frame horizontal ray cast.
    mount: the head's tilt and offset on the robot (episervo_sim.mount), None for a perfect
    one: a tilt changes each pixel's ray in the robot's axes (fixed per pixel, so the tables
    hold it), an offset moves the eye with the robot's heading.
    A renderer reuses its per-frame buffers: one thread renders with it at a time (each
    returned image is new).
    """

    def __init__(
        self,
        camera: Camera,
        scene: SceneAtlas,
        height: float,
        azimuth_samples: int = 8192,
        colour: bool = False,
        mount: Mount | None = None,
    ):
        self.camera, self.scene, self.height = camera, scene, float(height)
        self.mount = mount
        self.colour = colour
        self.K = int(azimuth_samples)
        H, W = camera.height, camera.width
        vv, uu = np.mgrid[0:H, 0:W]
        px = np.column_stack([uu.ravel(), vv.ravel()]).astype(np.float64)
        x = self._robot_axes(camera._back_project(px))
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
        xn = self._robot_axes(camera._back_project(nb))
        dn = np.where(np.isfinite(xn), xn, x)
        u1 = x / np.linalg.norm(x, axis=1, keepdims=True)
        u2 = dn / np.linalg.norm(dn, axis=1, keepdims=True)
        self.pix_angle = np.arccos(np.clip(np.einsum("ij,ij->i", u1, u2), -1, 1))
        self.pix_angle = np.maximum(self.pix_angle, np.median(self.pix_angle) * 0.2)
        if self.K & (self.K - 1):
            raise ValueError(f"azimuth_samples must be a power of two, got {self.K}")
        self._alpha = np.arange(self.K) * (2 * math.pi / self.K)
        self._cs = (np.cos(self._alpha), np.sin(self._alpha))
        self._low_x = float(scene.atlas_gray.shape[1])  # the low-passed copy's x offset
        self._prepare_maps(camera)
        src = scene.atlas_bgr if colour else scene.atlas_gray
        # the atlas and, beside it, its low-passed copy (mip level 1 at full resolution)
        low = cv2.pyrUp(cv2.pyrDown(src), dstsize=(src.shape[1], src.shape[0]))
        self._atlas = np.ascontiguousarray(np.concatenate([src, low], axis=1))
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

    def _robot_axes(self, x: np.ndarray) -> np.ndarray:
        """(N, 3) rays of the mirror frame in the robot's axes (the mount's tilt)."""
        return x if self.mount is None else self.mount.to_robot(x)

    def _eye(self, pose) -> tuple[float, float, float]:
        """The mirror focus's pose for the robot at ``pose`` (the mount's offset)."""
        return tuple(pose) if self.mount is None else self.mount.sensor_pose(pose)

    def world_points(self, pose, pixels: np.ndarray) -> np.ndarray:
        """Ground truth: (N, 2) pixels (sub-pixel) -> (N, 3) world points seen there, metres;
        NaN rows outside the mirror."""
        pose = self._eye(pose)
        x = self._robot_axes(self.camera.back_project(pixels))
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
        """Per-pixel constants of the frame's arithmetic: as full (H, W) float32 images for
        the OpenCV passes of :meth:`render_passes` (pixels outside the rim get constants
        that send them off the atlas: black), and packed, the rim's inside only, for the
        compiled pass of :meth:`render`."""
        sc, sa = self.scene.scene, self.scene
        h, ft, t = self.height, sc.floor_texels_per_m, sc.texels_per_m
        H, W = camera.height, camera.width
        n = H * W

        def full(vals, fill) -> np.ndarray:
            a = np.full(n, fill, np.float32)
            a[self.index] = vals
            return a.reshape(H, W)

        te = self.tan_el
        idx = self._prepare_tables(H, W)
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
        # anti-aliasing: a pixel covering more than 1.5 texels reads the low-passed copy; for
        # walls that is C q > 1.5 (C = D t), for floor and ceiling a fixed set of pixels, whose
        # offset to the copy is part of their base
        q = self.pix_angle / self.cos_el
        far_fc = r_fc * q * ft > 1.5
        self._f_bx = full(base[:, 0] + sc.half_x * ft + np.where(far_fc, self._low_x, 0.0), -1e7)
        self._f_by = full(base[:, 1] + sc.half_y * ft, -1e7)
        self._f_thr = full(1.5 / np.maximum(q, 1e-12), 1e30)
        self._f_lo, self._f_hi = -h * t, (sc.height - h) * t
        self._pack_kernel(idx, H, W)

    def _prepare_tables(self, H: int, W: int) -> np.ndarray:
        """The per-frame tables' buffers and each pixel's place in them: (H, W) int64 entry
        of every pixel (0 outside the rim), also as ``_lookup``, OpenCV's fixed-point map.

        The tables are oversampled M times (linear between the ray cast's entries, nearest
        across a surface's edge), so a pixel reads its entry nearest: one fixed-point lookup
        per table, laid out as (K M / TABLE_COLS, TABLE_COLS) for OpenCV's size limit."""
        K, M = self.K, TABLE_OVERSAMPLING
        f = np.mod(self.az, 2 * math.pi) * (K / (2 * math.pi))
        idx = np.zeros(H * W, np.int64)
        idx[self.index] = np.rint(f * M).astype(np.int64) % (K * M)
        idx = idx.reshape(H, W)
        self._lookup, _ = cv2.convertMaps(
            (idx % TABLE_COLS).astype(np.float32),
            (idx // TABLE_COLS).astype(np.float32),
            cv2.CV_16SC2,
            nninterpolation=True,
        )
        self._w = np.vstack([np.ones(M), np.arange(M) / M]).astype(np.float32)
        self._vd = np.empty((K, 2), np.float32)
        self._tables = [np.empty((K * M // TABLE_COLS, TABLE_COLS), np.float32) for _ in "ABC"]
        return idx

    def _pack_kernel(self, idx: np.ndarray, H: int, W: int) -> None:
        """The compiled pass's inputs from the full-image constants and the (H, W) table
        entries ``idx``; loads (or compiles) the kernel."""
        # the compiled pass: the same constants, of the pixels inside the rim only, packed
        # row by row (:mod:`.kernel`)
        self._k_consts = np.empty((len(self.index), N_CONSTS), np.float32)
        for k, v in (
            (TAN, self._f_tan),
            (P, self._f_P),
            (Q, self._f_Q),
            (BX, self._f_bx),
            (BY, self._f_by),
            (THR, self._f_thr),
        ):
            self._k_consts[:, k] = v.reshape(-1)[self.index]
        self._k_lookup = idx.reshape(-1)[self.index].astype(np.int32)
        self._band = (self._f_lo, self._f_hi, self._low_x)
        # its output maps: off the atlas (black) outside the rim, written inside every frame
        self._k_maps = (np.full((H, W), -1e7, np.float32), np.full((H, W), -1e7, np.float32))
        # load (or compile) the kernel now, with no pixel: a process's start-up, not its
        # first frame, pays for it
        e = np.zeros(0, np.float32)
        atlas_coords(
            self.index[:0],
            self._k_lookup[:0],
            self._k_consts[:0],
            e,
            e,
            e,
            np.zeros(7, np.float32),
            self._k_maps[0].reshape(-1)[:0],
            e,
        )

    def _maps(self, pose) -> tuple[np.ndarray, np.ndarray]:
        """Atlas coordinates (mx, my) of every pixel, (H, W) float32, for ``pose``.

        The ray cast runs at world azimuths theta + 2 pi k / K, so table entry k is mirror
        azimuth 2 pi k / K for every pose. Vertical surfaces: mx = A(k), my = B(k) - C(k)
        tan(el), with A = x offset + U t, B = y offset + (H - h) t and C = D t, read from
        tables oversampled between the cast's rays (linear within a surface, nearest across
        a surface's edge, so no pixel blends two surfaces). Floor and ceiling: r = k / tan(el)
        is fixed per pixel, so their coordinates are base + pose offset + (P c - Q s, P s + Q c).
        Pixels covering more than 1.5 texels read the low-passed copy beside the atlas.
        """
        x0, y0, th = (float(v) for v in pose)
        ft = self.scene.scene.floor_texels_per_m
        c, s = math.cos(th), math.sin(th)
        A, B, C = (
            cv2.remap(T, self._lookup, None, cv2.INTER_NEAREST) for T in self._fill_tables(pose)
        )
        dz = cv2.multiply(C, self._f_tan)  # D t tan(el): the hit height's offset in texels
        vertical = cv2.inRange(dz, self._f_lo, self._f_hi)
        mx = cv2.addWeighted(self._f_P, c, self._f_Q, -s, x0 * ft)
        cv2.add(mx, self._f_bx, dst=mx)
        my = cv2.addWeighted(self._f_P, s, self._f_Q, c, y0 * ft)
        cv2.add(my, self._f_by, dst=my)
        cv2.copyTo(A, vertical, mx)
        cv2.subtract(B, dz, dst=B)
        cv2.copyTo(B, vertical, my)
        far = cv2.compare(C, self._f_thr, cv2.CMP_GT)
        cv2.bitwise_and(far, vertical, dst=far)
        cv2.add(mx, self._low_x, dst=mx, mask=far)
        return mx, my

    def _fill_tables(self, pose) -> list[np.ndarray]:
        """The ray cast at ``pose`` and the three oversampled tables filled from it (the x and
        y atlas offsets of the vertical surfaces and C = D t), each (K M / TABLE_COLS,
        TABLE_COLS) float32. Row k of a table seen as (K, M) is v_k + (v_k+1 - v_k) i / M,
        one small matrix product; rows across an edge take the nearest entry instead."""
        check_pose_in_hall(self.scene, pose)
        x0, y0, th = (float(v) for v in pose)
        sa, sc = self.scene, self.scene.scene
        t, h = sc.texels_per_m, self.height
        c, s = math.cos(th), math.sin(th)
        c0, s0 = self._cs
        cs = (c0 * c - s0 * s, s0 * c + c0 * s)
        D, S, U = cast_vertical(sa, x0, y0, self._alpha, cs, circle_from=th)
        off = sa.vertical_offsets[S]
        # a discontinuity between entries k and k + 1: nearest, not linear, in between
        ks = np.flatnonzero((S != np.roll(S, -1)) | (np.abs(np.roll(U, -1) - U) > 0.5))
        half = TABLE_OVERSAMPLING // 2
        X = self._vd
        for T, v in zip(self._tables, (off[:, 0] + U * t, off[:, 1] + (sc.height - h) * t, D * t)):
            X[:, 0] = v
            X[:, 1] = np.roll(v, -1)
            X[:, 1] -= X[:, 0]
            t2 = T.reshape(self.K, -1)
            np.matmul(X, self._w, out=t2)
            t2[ks, :half] = v[ks, None]
            t2[ks, half:] = v[(ks + 1) % self.K, None]
        return self._tables

    # ------------------------------------------------------------------ public
    def render(self, pose) -> np.ndarray:
        """The image at ``pose_world_robot`` (x m, y m, theta rad): (H, W) uint8, or (H, W, 3)
        BGR when ``colour``. Pixels outside the mirror rim are 0. One compiled pass computes
        the atlas coordinates of the pixels inside the rim (:mod:`.kernel`), one
        ``cv2.remap`` samples the atlas (both mip levels side by side)."""
        pose = self._eye(pose)
        ta, tb, tc = (T.reshape(-1) for T in self._fill_tables(pose))
        th = float(pose[2])
        ft = self.scene.scene.floor_texels_per_m
        terms = np.array(
            [math.cos(th), math.sin(th), float(pose[0]) * ft, float(pose[1]) * ft, *self._band],
            np.float32,
        )
        mx, my = self._k_maps
        atlas_coords(
            self.index,
            self._k_lookup,
            self._k_consts,
            ta,
            tb,
            tc,
            terms,
            mx.reshape(-1),
            my.reshape(-1),
        )
        return self._sample(mx, my)

    def render_passes(self, pose) -> np.ndarray:
        """The same image through OpenCV passes over full-image maps and one ``cv2.remap``:
        the reference the compiled pass is tested against, pixel for pixel."""
        return self._sample(*self._maps(self._eye(pose)))

    def _sample(self, mx: np.ndarray, my: np.ndarray) -> np.ndarray:
        """The atlas at (H, W) float32 coordinates: bilinear, black off the atlas."""
        return cv2.remap(self._atlas, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def ground_truth(self, pose) -> np.ndarray:
        """(H, W, 3) world point seen at each pixel centre, metres; NaN outside the mirror rim."""
        H, W = self._shape
        out = np.full((H * W, 3), np.nan)
        out[self.index] = self.world_points_along(self._eye(pose), self.az, self.tan_el)
        return out.reshape(H, W, 3)
