"""A route on disk: a folder with ``route.toml`` (the keys in order, what taught them) and one
image per key, plus the calibration it was taught with.

``route.toml``::

    [route]
    version = 1
    name = "building-tour"
    scenario = "building"          # the simulated world it was taught in ("" on a robot)
    features = "rendered"          # what the teach run tracked: rendered | ideal
    calibration = "calibration.toml"
    image_size = [640, 640]        # width, height px of every key image
    length_m = 101.3               # odometry path length of the teach run
    teach_time_s = 253.2
    [[key]]
    image = "key_000.png"
    t_s = 0.0                      # teach time it was taken, s
    pose_odom = [x, y, theta]      # odometry pose, m and rad, for reference (never servoed on)
    pose_truth = [x, y, theta]     # simulation only: the ground truth, for the figures
    chosen = "start"               # what chose it (episervo.route.keys)

Loading checks everything once, at the boundary: an unknown key, a missing or unreadable
image, an image of another size, a calibration other than the camera's each give one
ConfigError naming the file and what was wrong.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..camera import Camera, load_calibration
from ..camera.files import calibration_dict, save_calibration
from ..errors import CalibrationError, ConfigError

VERSION = 1
ROUTE_FILE = "route.toml"
#: the teach run's ground-truth path (simulation only): a repeat's lateral deviation is
#: measured from it
TRUTH_FILE = "truth_path.csv"
ROUTE_FIELDS = {
    "version",
    "name",
    "scenario",
    "features",
    "calibration",
    "image_size",
    "length_m",
    "teach_time_s",
}
KEY_FIELDS = {"image", "t_s", "pose_odom", "pose_truth", "chosen"}
FEATURES = ("rendered", "ideal")


@dataclass(frozen=True, kw_only=True)
class RouteKey:
    """One key: its image file name (in the folder), teach time t_s (s), odometry pose
    (x m, y m, theta rad), the ground-truth pose in simulation (else None) and what chose it."""

    image: str
    t_s: float
    pose_odom: tuple[float, float, float]
    chosen: str
    pose_truth: tuple[float, float, float] | None = None


@dataclass(kw_only=True)
class Route:
    """A taught route: its keys in order, the camera it was taught with, and the key images
    ((H, W) uint8 each, loaded with the folder; empty before)."""

    name: str
    keys: list[RouteKey]
    camera: Camera
    features: str = "rendered"
    scenario: str = ""
    length_m: float = 0.0
    teach_time_s: float = 0.0
    images: list[np.ndarray] = field(default_factory=list)
    folder: Path | None = None

    @property
    def image_size(self) -> tuple[int, int]:
        return (self.camera.width, self.camera.height)


def save_route(route: Route, folder: str | Path) -> Path:
    """Write ``route`` (with its images) into ``folder`` (created); returns route.toml's path."""
    import cv2
    import tomli_w

    out = Path(folder)
    if len(route.images) != len(route.keys):
        raise ValueError(f"{len(route.keys)} keys but {len(route.images)} images")
    out.mkdir(parents=True, exist_ok=True)
    save_calibration(route.camera, out / "calibration.toml")
    for k, img in zip(route.keys, route.images):
        if not cv2.imwrite(str(out / k.image), img):
            raise ConfigError(f"cannot write the key image {out / k.image}", source=str(out))
    keys = []
    for k in route.keys:
        d = {"image": k.image, "t_s": k.t_s, "pose_odom": list(k.pose_odom), "chosen": k.chosen}
        if k.pose_truth is not None:
            d["pose_truth"] = list(k.pose_truth)
        keys.append(d)
    doc = {
        "route": {
            "version": VERSION,
            "name": route.name,
            "scenario": route.scenario,
            "features": route.features,
            "calibration": "calibration.toml",
            "image_size": list(route.image_size),
            "length_m": route.length_m,
            "teach_time_s": route.teach_time_s,
        },
        "key": keys,
    }
    path = out / ROUTE_FILE
    path.write_text(
        "# an episervo route: its key images in order (docs/routes.md)\n" + tomli_w.dumps(doc)
    )
    route.folder = out
    return path


def save_truth_path(folder: str | Path, t_s: np.ndarray, poses: np.ndarray) -> Path:
    """Write the teach run's ground truth (simulation only) beside its route: (T,) times,
    s, and (T, 3) poses x m, y m, theta rad, as ``truth_path.csv``; returns its path."""
    path = Path(folder) / TRUTH_FILE
    np.savetxt(
        path,
        np.column_stack([np.asarray(t_s, float), np.asarray(poses, float)]),
        delimiter=",",
        header="t_s,x_m,y_m,theta_rad (the teach run's ground truth)",
        comments="# ",
    )
    return path


def load_truth_path(folder: str | Path) -> np.ndarray | None:
    """(T, 4) t, x, y, theta of the teach run's ground truth, or None (a route of a robot)."""
    p = Path(folder) / TRUTH_FILE
    return np.loadtxt(p, delimiter=",", ndmin=2) if p.is_file() else None


def load_route(folder: str | Path, camera: Camera | None = None) -> Route:
    """Read and check a route folder. camera: the calibration of the camera that will repeat
    it; a route taught with another is refused (ConfigError naming what differs)."""
    root = Path(folder)
    path = root / ROUTE_FILE if root.is_dir() else root
    root = path.parent
    src = str(path)
    if not path.is_file():
        raise ConfigError(
            f"no route here: {path} does not exist (a route folder holds route.toml; make one "
            "with: episervo route teach)",
            source=src,
        )
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"cannot read: {exc}", source=src) from None
    _known(doc, {"route", "key"}, "", src)
    head = _head(doc.get("route"), src)
    taught = _taught_camera(head, root, camera, src)
    keys, images = _keys(doc.get("key"), root, taught, src)
    return Route(
        name=str(head.get("name", root.name)),
        keys=keys,
        camera=taught,
        features=head.get("features", "rendered"),
        scenario=str(head.get("scenario", "")),
        length_m=float(head.get("length_m", 0.0)),
        teach_time_s=float(head.get("teach_time_s", 0.0)),
        images=images,
        folder=root,
    )


def key_poses(folder: str | Path) -> tuple[tuple[float, float, float], ...]:
    """The odometry pose of each key of the route in ``folder`` (checked as
    :func:`load_route` checks it): what a view draws."""
    return tuple(k.pose_odom for k in load_route(folder).keys)


def _head(head, src: str) -> dict:
    """The checked [route] table."""
    if not isinstance(head, dict):
        raise ConfigError("no [route] table", source=src, key="route")
    _known(head, ROUTE_FIELDS, "route.", src)
    if head.get("version") != VERSION:
        raise ConfigError(
            f"route version {head.get('version')!r}, this episervo reads {VERSION}",
            source=src,
            key="route.version",
        )
    features = head.get("features", "rendered")
    if features not in FEATURES:
        raise ConfigError(
            f"features must be one of {FEATURES}, got {features!r}",
            source=src,
            key="route.features",
        )
    return head


def _taught_camera(head: dict, root: Path, camera: Camera | None, src: str) -> Camera:
    """The calibration the route was taught with, checked against ``camera`` if given."""
    cal = root / str(head.get("calibration", "calibration.toml"))
    try:
        taught = load_calibration(cal)
    except CalibrationError as exc:
        raise ConfigError(f"the route's calibration: {exc}", source=src) from None
    size = head.get("image_size")
    if size != [taught.width, taught.height]:
        raise ConfigError(
            f"image_size {size} is not the calibration's {[taught.width, taught.height]}",
            source=src,
            key="route.image_size",
        )
    if camera is not None:
        diff = calibration_differences(taught, camera)
        if diff:
            raise ConfigError(
                f"taught with another calibration than this camera's ({'; '.join(diff)}): "
                "repeat it with the camera it was taught with, or teach it again",
                source=src,
                key="route.calibration",
            )
    return taught


def _keys(raw, root: Path, taught: Camera, src: str) -> tuple[list[RouteKey], list[np.ndarray]]:
    """The checked [[key]] entries and their images ((H, W) uint8 each)."""
    import cv2

    if not isinstance(raw, list) or len(raw) < 1:
        raise ConfigError("no [[key]] entries: a route has at least one key", source=src)
    keys, images = [], []
    for i, k in enumerate(raw):
        where = f"key[{i}]."
        _known(k, KEY_FIELDS, where, src)
        keys.append(_key(k, where, src))
        img_path = root / keys[-1].image
        img = cv2.imread(str(img_path), cv2.IMREAD_GRAYSCALE) if img_path.is_file() else None
        if img is None:
            raise ConfigError(
                f"key {i}: image {img_path} is missing or not an image",
                source=src,
                key=where + "image",
            )
        if img.shape != (taught.height, taught.width):
            raise ConfigError(
                f"key {i}: image {img_path.name} is {img.shape[1]}x{img.shape[0]}, the route's "
                f"camera {taught.width}x{taught.height}",
                source=src,
                key=where + "image",
            )
        images.append(img)
    return keys, images


def calibration_differences(a: Camera, b: Camera, rtol: float = 1e-6) -> list[str]:
    """What differs between two calibrations (``name a -> b``), empty when they agree."""
    da, db = calibration_dict(a), calibration_dict(b)
    out = []
    for k in sorted(set(da) | set(db)):
        va, vb = da.get(k), db.get(k)
        if isinstance(va, (int, float)) and isinstance(vb, (int, float)):
            if not math.isclose(float(va), float(vb), rel_tol=rtol, abs_tol=1e-9):
                out.append(f"{k} {va:g} -> {vb:g}")
        elif va != vb:
            out.append(f"{k} {va!r} -> {vb!r}")
    return out


def _known(d: dict, allowed: set[str], where: str, src: str) -> None:
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise ConfigError(
            f"unknown key {where}{unknown[0]} (known: {', '.join(sorted(allowed))})",
            source=src,
            key=where + unknown[0],
        )


def _pose(v, what: str, src: str) -> tuple[float, float, float]:
    if (
        not isinstance(v, list)
        or len(v) != 3
        or not all(isinstance(c, (int, float)) and math.isfinite(c) for c in v)
    ):
        raise ConfigError(
            f"{what} must be [x, y, theta] (3 finite numbers), got {v!r}", source=src, key=what
        )
    return (float(v[0]), float(v[1]), float(v[2]))


def _key(k: dict, where: str, src: str) -> RouteKey:
    if not isinstance(k.get("image"), str) or not k["image"]:
        raise ConfigError(f"{where}image must be a file name", source=src, key=where + "image")
    truth = k.get("pose_truth")
    return RouteKey(
        image=k["image"],
        t_s=float(k.get("t_s", 0.0)),
        pose_odom=_pose(k.get("pose_odom"), where + "pose_odom", src),
        chosen=str(k.get("chosen", "")),
        pose_truth=None if truth is None else _pose(truth, where + "pose_truth", src),
    )
