"""What a real panoramic camera adds to the rendered image, and what changes in a real hall.

Each imperfection is a named field of :class:`Realism`, off at its zero value; ``PRESETS``
names three sets (``none``, ``realistic``, ``harsh``), and a scenario's ``[camera] realism``
or the command line's ``--realism`` picks one, with one flag per field on top.

In the order light meets them, per frame:

1. the hall: **people** walking through it (dark figures, up to 20 % of the image), and the
   run's **lighting** (the lights dimmed 40 % and one lamp off, against the taught image);
2. the optics: **motion blur** (the robot's motion over the exposure time: sub-frames
   rendered along it, averaged), **defocus** (Gaussian blur), **vignetting** (brightness
   falling towards the rim);
3. the sensor: **exposure/gain** (a slow drift, and an auto-exposure that pulls the mean
   towards mid-grey with a lag), **shot noise** (variance proportional to the signal) and
   **read noise**; quantised to 8 bits;
4. the link: **JPEG** compression at a given quality.

The camera body and the mast are the calibration's own mask (``body_radius_px``,
``mast_deg``; see episervo.camera.mask): the renderer paints them dark.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from .jpeg import jpeg_roundtrip
from .noise import PixelNoise

from episervo.errors import ConfigError


@dataclass(frozen=True, kw_only=True)
class Realism:
    """shot_noise: signal-dependent noise, variance = shot_noise x grey level. read_noise:
    grey levels (std). gain_drift: amplitude of a slow gain drift (fraction). auto_exposure:
    the gain tracks mid-grey (time constant 0.5 s). vignetting: brightness lost at the rim
    (fraction). defocus_px: blur sigma, px. exposure_s: exposure time for motion blur, s.
    jpeg_quality: 1-100 (0: no compression). lighting_change: the run's lights dimmed 40 %
    with one lamp off (the desired image keeps the taught lighting). people: how many walk
    through the hall. body_radius_px, mast_deg: the camera body and a mast hiding the image."""

    shot_noise: float = 0.0
    read_noise: float = 0.0
    gain_drift: float = 0.0
    auto_exposure: bool = False
    vignetting: float = 0.0
    defocus_px: float = 0.0
    exposure_s: float = 0.0
    jpeg_quality: int = 0
    lighting_change: bool = False
    people: int = 0
    body_radius_px: float = 0.0
    mast_deg: float = 0.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool):
                continue
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"realism {f.name} must be a number >= 0, got {v!r}")
        if self.jpeg_quality > 100 or self.vignetting >= 1 or self.gain_drift >= 1:
            raise ConfigError(
                "realism: jpeg_quality <= 100, vignetting < 1 and gain_drift < 1 expected, got "
                f"{self.jpeg_quality}, {self.vignetting}, {self.gain_drift}"
            )
        if self.people > 12:
            raise ConfigError(f"realism people: at most 12, got {self.people}")

    @property
    def active(self) -> bool:
        return self != Realism()


PRESETS: dict[str, Realism] = {
    "none": Realism(),
    "realistic": Realism(
        shot_noise=0.3,
        read_noise=1.5,
        gain_drift=0.08,
        auto_exposure=True,
        vignetting=0.25,
        defocus_px=0.6,
        exposure_s=0.004,
        jpeg_quality=90,
        lighting_change=True,
        people=2,
        body_radius_px=40.0,
        mast_deg=6.0,
    ),
    "harsh": Realism(
        shot_noise=1.0,
        read_noise=4.0,
        gain_drift=0.2,
        auto_exposure=True,
        vignetting=0.45,
        defocus_px=1.2,
        exposure_s=0.015,
        jpeg_quality=60,
        lighting_change=True,
        people=5,
        body_radius_px=60.0,
        mast_deg=10.0,
    ),
}


def realism_from(name: str = "none", **overrides) -> Realism:
    """A preset with fields replaced (None values are ignored); ConfigError for unknowns."""
    if name not in PRESETS:
        raise ConfigError(f"realism must be one of {sorted(PRESETS)}, got {name!r}")
    known = {f.name for f in dataclasses.fields(Realism)}
    bad = sorted(set(overrides) - known)
    if bad:
        raise ConfigError(f"unknown realism field(s) {bad}; known {sorted(known)}")
    kw = {k: v for k, v in overrides.items() if v is not None}
    return dataclasses.replace(PRESETS[name], **kw)


# ---------------------------------------------------------------------- the hall
def run_lighting(atlas: np.ndarray, scene_atlas, lamp_xy: tuple[float, float]) -> np.ndarray:
    """The atlas under the run's lighting: everything at 60 %, and the floor and ceiling
    around the lamp at ``lamp_xy`` (world, m) darker still, down to 25 % at the lamp."""
    sc = scene_atlas.scene
    out = atlas.astype(np.float32) * 0.6
    ft = sc.floor_texels_per_m
    radius_m = 0.3 * min(sc.half_x, sc.half_y)
    for ox, oy in (scene_atlas.floor_offset, scene_atlas.ceiling_offset):
        w, h = int(2 * sc.half_x * ft), int(2 * sc.half_y * ft)
        yy, xx = np.mgrid[0:h, 0:w]
        d = np.hypot(xx / ft - sc.half_x - lamp_xy[0], yy / ft - sc.half_y - lamp_xy[1])
        g = 1.0 - 0.6 * np.clip(1.0 - d / radius_m, 0.0, 1.0)
        y0, x0 = int(round(oy)), int(round(ox))
        region = out[y0 : y0 + h, x0 : x0 + w]
        g = g[: region.shape[0], : region.shape[1]]
        region *= g if region.ndim == 2 else g[..., None]
    return np.clip(out, 0, 255).astype(np.uint8)


class People:
    """``n`` people walking straight lines back and forth across the hall at 1.2 m/s, each a
    0.5 m wide, 1.8 m tall dark figure in the image; drawn nearest last, and only while the
    figures cover at most ``max_fraction`` of the image."""

    def __init__(self, n: int, hall, seed: int, max_fraction: float = 0.2):
        rng = np.random.default_rng(seed)
        m = 1.0
        self.a = np.column_stack(
            [
                rng.uniform(-hall.half_x + m, hall.half_x - m, n),
                rng.uniform(-hall.half_y + m, hall.half_y - m, n),
            ]
        )
        self.b = np.column_stack(
            [
                rng.uniform(-hall.half_x + m, hall.half_x - m, n),
                rng.uniform(-hall.half_y + m, hall.half_y - m, n),
            ]
        )
        self.phase = rng.uniform(0, 1, n)
        self.grey = rng.integers(25, 90, n)
        self.max_fraction = max_fraction

    def positions(self, t: float) -> np.ndarray:
        """(n, 2) world positions at time t, s."""
        length = np.linalg.norm(self.b - self.a, axis=1)
        s = (self.phase + 1.2 * t / np.maximum(length, 1e-6)) % 2.0
        s = np.where(s > 1.0, 2.0 - s, s)  # back and forth
        return self.a + s[:, None] * (self.b - self.a)

    def draw(self, img: np.ndarray, camera, pose, height: float, t: float) -> float:
        """Paint the people seen from ``pose`` into ``img``; returns the fraction covered."""
        x0, y0, th = pose
        p = self.positions(t) - np.array([x0, y0])
        c, s = math.cos(-th), math.sin(-th)
        rel = np.column_stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1]])
        dist = np.linalg.norm(rel, axis=1)
        total = img.shape[0] * img.shape[1]
        covered = 0.0
        for i in np.argsort(-dist):  # farthest first: the nearest is drawn over
            if dist[i] < 0.6:
                continue  # walking through the robot: not drawn
            az = math.atan2(rel[i, 1], rel[i, 0])
            half = math.atan2(0.25, dist[i])
            azs = np.linspace(az - half, az + half, 9)
            lo, hi = -height, 1.8 - height
            rim = [(math.cos(a) * dist[i], math.sin(a) * dist[i]) for a in azs]
            pts = [(x, y, lo) for x, y in rim] + [(x, y, hi) for x, y in rim[::-1]]
            px = camera.pixel_from_direction(np.array(pts))
            if not np.isfinite(px).all():
                px = px[np.isfinite(px).all(axis=1)]
                if len(px) < 3:
                    continue
            poly = np.round(px).astype(np.int32)
            area = abs(cv2.contourArea(poly.astype(np.float32)))
            if (covered + area) / total > self.max_fraction:
                continue
            cv2.fillPoly(
                img, [poly], int(self.grey[i]) if img.ndim == 2 else (int(self.grey[i]),) * 3
            )
            covered += area
        return covered / total


# ---------------------------------------------------------------------- optics and sensor
class Sensor:
    """Vignetting, exposure (drift, auto-exposure), noise and JPEG over a rendered frame.

    Each pass works on the frame's own type where it can: the blur on uint8, one multiply
    into float32 for exposure and vignetting, one add back to uint8 with the noise."""

    def __init__(self, realism: Realism, camera, rng: np.random.Generator):
        self.r, self.rng = realism, rng
        H, W = int(camera.height), int(camera.width)
        rim = camera.rim_px if math.isfinite(camera.rim_px) else 0.5 * min(W, H)
        vv, uu = np.mgrid[0:H, 0:W]
        rr = np.hypot(uu - camera.cx, vv - camera.cy) / rim
        self.vig = (1.0 - realism.vignetting * np.clip(rr, 0, 1) ** 2).astype(np.float32)
        self.gain = 1.0
        self.t_last: float | None = None
        self._vig3 = np.ascontiguousarray(np.repeat(self.vig[..., None], 3, axis=2))
        self._pixel_noise = PixelNoise(rng)

    def apply(self, img: np.ndarray, t: float, motion_px: float = 0.0) -> np.ndarray:
        """The frame as the camera delivers it. img: (H, W) or (H, W, 3) uint8. t: s.
        motion_px: a motion blur too short to render as sub-frames (under 1 px): its length
        joins the defocus as a Gaussian of the same variance (length^2 / 12)."""
        r = self.r
        sigma = math.sqrt(r.defocus_px**2 + motion_px**2 / 12.0)
        if sigma >= 0.1:
            img = cv2.GaussianBlur(img, (0, 0), sigma)
        drift = 1.0 + r.gain_drift * math.sin(2 * math.pi * t / 23.0) if r.gain_drift else 1.0
        if r.auto_exposure:
            dt = 0.0 if self.t_last is None else max(0.0, t - self.t_last)
            mean = float(cv2.mean(img)[0]) * self.gain * drift
            want = self.gain * (110.0 / max(mean, 1.0))
            k = 1.0 - math.exp(-dt / 0.5) if self.t_last is not None else 1.0
            self.gain = float(np.clip(self.gain + k * (want - self.gain), 0.25, 4.0))
        self.t_last = t
        vig = self.vig if img.ndim == 2 else self._vig3
        f = cv2.multiply(img, vig, scale=self.gain * drift, dtype=cv2.CV_32F)
        if r.shot_noise > 0 or r.read_noise > 0:
            # variance: shot_noise x signal + read_noise^2 (grey levels^2)
            std = cv2.sqrt(cv2.addWeighted(f, float(r.shot_noise), f, 0.0, float(r.read_noise**2)))
            out = self._pixel_noise.add_u8(f, std)
        else:
            out = cv2.convertScaleAbs(f)  # f >= 0: rounded, saturated
        if r.jpeg_quality:
            out = jpeg_roundtrip(out, r.jpeg_quality)
        return out
