"""Scenario files (TOML): the world, the camera, the goal and start poses, run settings.

Example (``sim/scenarios/paper.toml``)::

    name = "paper"
    [world]            # a hall with features on its walls (episervo_sim.world.HallSpec fields)
    half_x = 20.0
    [camera]           # episervo_sim.scenario.CameraSpec fields, or calibration = "file.toml"
    height = 1.0
    [goal]
    pose = [0.0, 0.0, 0.0]      # x m, y m, theta rad (world frame)
    [start]
    pose = [10.0, 7.0, 0.7853981633974483]
    [run]
    rate_hz = 30.0
    max_time_s = 180.0
    [controller]       # episervo.control.ControllerConfig fields (optional)
    [tracker]          # episervo.tracking.TrackerConfig fields (optional, rendered features)
    [realism]          # the virtual camera's imperfections (optional; episervo_sim.render.realism)
    preset = "realistic"          # none | realistic | harsh, then any Realism field
    people = 3
    [route]            # the scenario's tour (optional): a path through the world, metres
    via = [[10.5, -3.0], [7.0, -2.2], [7.0, 0.0]]
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from episervo.camera import Camera, default_camera, load_calibration
from episervo.errors import ConfigError, InputError
from episervo.frames import parse_pose as frames_parse_pose

from .render.realism import Realism, realism_from
from .world import HallSpec


@dataclass(frozen=True, kw_only=True)
class CameraSpec:
    """The simulated camera: a calibration file, or a default camera built from these fields.

    height: mirror focus above the floor, metres. width, height_px: image size. a, b: mirror,
    metres. rim_elevation_deg: elevation of the rays at the mirror rim. aspect: fy / fx.
    principal_offset_px: (du, dv) of the principal point from the image centre. rim_px: the
    mirror rim radius, px (for a calibration file that carries none, e.g. OpenCV's).
    Imperfections of the virtual camera (episervo_sim.render.optics): body_radius_px, a camera
    body or mast hiding the image within this radius of the principal point (the nadir);
    blur_sigma_px, optical blur; read_noise, sensor noise, grey levels (standard deviation).
    """

    height: float = 1.0
    width: int = 640
    height_px: int = 640
    a: float = 0.04
    b: float = 0.02
    rim_elevation_deg: float = 15.0
    calibration: str | None = None  # a file of any kind load_calibration reads
    aspect: float = 1.0
    principal_offset_px: tuple[float, float] = (0.0, 0.0)
    body_radius_px: float = 0.0
    blur_sigma_px: float = 0.0
    read_noise: float = 0.0
    rim_px: float | None = None

    def __post_init__(self):
        object.__setattr__(
            self, "principal_offset_px", tuple(float(v) for v in self.principal_offset_px)
        )
        if len(self.principal_offset_px) != 2:
            raise ValueError(
                f"principal_offset_px must be [du, dv], got {list(self.principal_offset_px)}"
            )
        for k in ("aspect",):
            if not getattr(self, k) > 0:
                raise ValueError(f"{k} must be > 0, got {getattr(self, k)!r}")
        for k in ("body_radius_px", "blur_sigma_px", "read_noise"):
            if not getattr(self, k) >= 0:
                raise ValueError(f"{k} must be >= 0, got {getattr(self, k)!r}")

    def build(self, base_dir: Path | None = None) -> Camera:
        if self.calibration:
            p = Path(self.calibration)
            if not p.is_absolute() and base_dir is not None:
                p = base_dir / p
            # any supported file (episervo, OpenCV omnidir, Kalibr, camodocal); an OpenCV
            # file takes its size from width/height_px, a foreign one its rim from rim_px
            return load_calibration(p, size=(self.width, self.height_px), rim_px=self.rim_px)
        cam = default_camera(
            self.width, self.height_px, a=self.a, b=self.b, rim_elevation_deg=self.rim_elevation_deg
        )
        if self.aspect != 1.0 or self.principal_offset_px != (0.0, 0.0):
            du, dv = self.principal_offset_px
            # the rim stays inside the image: shrink it by the offset (and by fy < fx)
            rim = (cam.rim_px - max(abs(du), abs(dv))) * min(1.0, self.aspect)
            cam = cam.with_changes(
                fy=cam.fy * self.aspect, cx=cam.cx + du, cy=cam.cy + dv, rim_px=rim
            )
        return cam.with_changes(rim_px=self.rim_px) if self.rim_px else cam


@dataclass(frozen=True, kw_only=True)
class RunSpec:
    """rate_hz: camera/controller rate. max_time_s: give up after this much simulated time.
    noise_px: Gaussian pixel noise. calib_error_pct: calibration error handed to the controller.
    seed: noise and calibration-error seed. controller: "default" or "paper".
    features: "ideal" (projected scene points) or "rendered" (images + OpenCV tracker); with
    rendered features noise_px adds image noise of 4 * noise_px grey levels.
    Frame timing (episervo_sim.runner.run_scenario): dt_jitter, each frame interval jittered by
    up to +/- this fraction; drop, the probability that a frame is lost; delay_frames, frames of
    actuation delay; deadman_s, a base without commands for this long stops.
    tol_position_m, tol_heading_deg: the ground-truth tolerance of ``converged``.
    robot_radius_m: the base's footprint, a disc: a pose at which it overlaps a wall, box,
    pillar or the hall's outer wall ends the run as COLLIDED (episervo_sim.runner).
    mount_tilt_deg, mount_offset_mm: the camera head's mount errors, applied to the camera
    itself (episervo_sim.mount; directions drawn from the seed): its axis leaning by this
    much, its focus this far off the rotation axis. The calibration everyone is given is that
    of the untilted head on the axis."""

    rate_hz: float = 30.0
    max_time_s: float = 180.0
    noise_px: float = 0.0
    calib_error_pct: float = 0.0
    seed: int = 0
    controller: str = "default"
    features: str = "ideal"
    dt_jitter: float = 0.0
    drop: float = 0.0
    delay_frames: int = 0
    deadman_s: float = 0.5
    tol_position_m: float = 0.02
    tol_heading_deg: float = 0.2
    robot_radius_m: float = 0.25
    mount_tilt_deg: float = 0.0
    mount_offset_mm: float = 0.0


@dataclass(frozen=True, kw_only=True)
class Scenario:
    name: str
    world: HallSpec
    camera: CameraSpec
    goal: tuple[float, float, float]
    start: tuple[float, float, float]
    run: RunSpec
    controller: dict[str, Any] = field(default_factory=dict)
    realism: Realism = Realism()
    tracker: dict[str, Any] = field(default_factory=dict)
    route: tuple[tuple[float, float], ...] = ()  # the tour's via points, metres ([route] via)
    description: str = ""
    source: str | None = None
    base_dir: Path | None = None

    def with_run(self, **kw) -> "Scenario":
        return dataclasses.replace(self, run=dataclasses.replace(self.run, **kw))

    def with_realism(self, realism: Realism) -> "Scenario":
        return dataclasses.replace(self, realism=realism)

    def with_params(self, sets: list[str] | tuple[str, ...]) -> "Scenario":
        """``NODE.KEY=VALUE`` settings (``simulate --set``) over the ``[controller]`` and
        ``[tracker]`` tables: the keys, checks and values a launch file's
        ``[process.params]`` takes (docs/parameters.md)."""
        from episervo.params import checked_changes, flatten
        from episervo.node_params import config_class
        from episervo.runtime.params import split_setting

        tables = {"controller": flatten(self.controller), "tracker": flatten(self.tracker)}
        for text in sets:
            setting, value = split_setting(text, "--set")
            node, _, key = setting.partition(".")
            if node not in tables or not key:
                raise ConfigError(
                    f"--set {text}: expected controller.KEY=VALUE or tracker.KEY=VALUE (in "
                    "process the base and camera are the [run] table: rate_hz, deadman_s)"
                )
            tables[node].update(checked_changes(config_class(node), {key: value}, "--set"))
        out = dataclasses.replace(self, controller=tables["controller"], tracker=tables["tracker"])
        check_params(out)
        return out


def _table(d: dict, key: str, cls, source: str):
    t = d.get(key, {})
    if not isinstance(t, dict):
        raise ConfigError(f"[{key}] must be a table", source=source, key=key)
    names = {f.name for f in dataclasses.fields(cls)}
    bad = sorted(set(t) - names)
    if bad:
        raise ConfigError(
            f"unknown key(s) {bad} in [{key}]; known: {sorted(names)}", source=source, key=key
        )
    try:
        return cls(**t)
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc), source=source, key=key) from None


def parse_pose(v: Any, what: str, source: str | None = None) -> tuple[float, float, float]:
    """A scenario pose (the core's grammar, :func:`episervo.frames.parse_pose`)."""
    try:
        return frames_parse_pose(v, what)
    except InputError as exc:
        raise ConfigError(str(exc), source=source, key=what) from None


def _check_run(run: RunSpec, source: str) -> None:
    """ConfigError naming the first bad value of the ``[run]`` table."""
    if run.controller not in ("default", "paper"):
        raise ConfigError(
            f"controller must be 'default' or 'paper', got {run.controller!r}",
            source,
            "run.controller",
        )
    if run.features not in ("ideal", "rendered"):
        raise ConfigError(
            f"features must be 'ideal' or 'rendered', got {run.features!r}", source, "run.features"
        )
    for k in ("rate_hz", "max_time_s", "deadman_s", "tol_position_m", "tol_heading_deg"):
        if not getattr(run, k) > 0:
            raise ConfigError(f"must be > 0, got {getattr(run, k)!r}", source, f"run.{k}")
    if not run.robot_radius_m >= 0:
        raise ConfigError(f"must be >= 0, got {run.robot_radius_m!r}", source, "run.robot_radius_m")
    for key in ("mount_tilt_deg", "mount_offset_mm"):  # as --mount-tilt / --mount-offset
        if not getattr(run, key) >= 0:
            raise ConfigError(f"must be >= 0, got {getattr(run, key)!r}", source, f"run.{key}")
    if not 0 <= run.dt_jitter < 1:
        raise ConfigError(f"must be in [0, 1), got {run.dt_jitter!r}", source, "run.dt_jitter")
    if not 0 <= run.drop < 1:
        raise ConfigError(f"must be in [0, 1), got {run.drop!r}", source, "run.drop")
    if not (isinstance(run.delay_frames, int) and run.delay_frames >= 0):
        raise ConfigError(
            f"must be a whole number >= 0, got {run.delay_frames!r}", source, "run.delay_frames"
        )


def scenario_from_dict(
    d: dict, source: str = "<scenario>", base_dir: Path | None = None
) -> Scenario:
    known = {
        "name",
        "description",
        "world",
        "camera",
        "goal",
        "start",
        "run",
        "controller",
        "tracker",
        "realism",
        "route",
    }
    bad = sorted(set(d) - known)
    if bad:
        raise ConfigError(f"unknown top-level key(s) {bad}; known: {sorted(known)}", source)
    for k in ("goal", "start"):
        if not isinstance(d.get(k), dict) or "pose" not in d[k]:
            raise ConfigError(f"[{k}] with a pose = [x, y, theta] is required", source, k)
    run = _table(d, "run", RunSpec, source)
    _check_run(run, source)
    ctrl = d.get("controller", {})
    if not isinstance(ctrl, dict):
        raise ConfigError("[controller] must be a table", source, "controller")
    trk = d.get("tracker", {})
    if not isinstance(trk, dict):
        raise ConfigError("[tracker] must be a table", source, "tracker")
    real = dict(d.get("realism", {}))
    try:
        realism = realism_from(str(real.pop("preset", "none")), **real)
    except ConfigError as exc:
        raise ConfigError(str(exc), source, "realism") from None
    camera = _table(d, "camera", CameraSpec, source)
    if camera.calibration and base_dir is not None:
        # a calibration file named relative to the scenario file: resolved once, here, so
        # the camera builds the same from any working directory
        p = Path(camera.calibration)
        if not p.is_absolute():
            camera = dataclasses.replace(camera, calibration=str((base_dir / p).resolve()))
    sc = Scenario(
        name=str(d.get("name", Path(source).stem)),
        world=_table(d, "world", HallSpec, source),
        camera=camera,
        goal=parse_pose(d["goal"]["pose"], "goal.pose", source),
        start=parse_pose(d["start"]["pose"], "start.pose", source),
        run=run,
        controller=dict(ctrl),
        realism=realism,
        tracker=dict(trk),
        route=parse_route(d.get("route"), source),
        description=str(d.get("description", "")),
        source=source,
        base_dir=base_dir,
    )
    for i, (x, y) in enumerate(sc.route):
        if abs(x) >= sc.world.half_x or abs(y) >= sc.world.half_y:
            raise ConfigError(f"({x}, {y}) is outside the hall", source, f"route.via[{i}]")
    check_params(sc)
    return sc


def parse_route(t: Any, source: str | None = None) -> tuple[tuple[float, float], ...]:
    """The ``[route]`` table: ``via = [[x, y], ...]``, two or more points in metres (world
    frame), the tour a path follows. Raises ConfigError naming the bad entry."""
    if t is None:
        return ()
    if not isinstance(t, dict) or set(t) != {"via"}:
        got = sorted(t) if isinstance(t, dict) else type(t).__name__
        raise ConfigError(f"[route] holds via = [[x, y], ...] only, got {got}", source, "route")
    via = t["via"]
    if not isinstance(via, list) or len(via) < 2:
        raise ConfigError(f"needs two or more [x, y] points, got {via!r}", source, "route.via")
    out = []
    for i, p in enumerate(via):
        try:
            xy = tuple(float(v) for v in p)
        except (TypeError, ValueError):
            xy = ()
        if len(xy) != 2 or not all(math.isfinite(v) for v in xy):
            raise ConfigError(f"expected [x, y] in metres, got {p!r}", source, f"route.via[{i}]")
        out.append(xy)
    return tuple(out)


def controller_config_for(scenario: Scenario):
    """The controller's configuration: the run's preset and the ``[controller]`` table."""
    from episervo.control import ControllerConfig

    return ControllerConfig.from_dict(
        scenario.controller, preset=scenario.run.controller, source=scenario.source
    )


def tracker_config_for(scenario: Scenario):
    """The tracker's configuration: its defaults and the ``[tracker]`` table."""
    from episervo.params import flatten, with_changes
    from episervo.tracking import TrackerConfig

    return with_changes(
        TrackerConfig(), flatten(scenario.tracker), scenario.source or "", "tracker key"
    )


def check_params(scenario: Scenario) -> None:
    """The ``[controller]`` and ``[tracker]`` tables hold known keys and valid values."""
    controller_config_for(scenario)
    tracker_config_for(scenario)


def builtin_scenarios() -> list[str]:
    root = resources.files("episervo_sim") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str) -> Scenario:
    """Load a built-in scenario by name (``paper``) or a TOML file by path.

    Raises ConfigError naming the file and the problem (missing, not TOML, bad keys)."""
    p = Path(name_or_path)
    if not p.suffix and not p.exists():
        builtin = resources.files("episervo_sim") / "scenarios" / f"{name_or_path}.toml"
        if not builtin.is_file():
            raise ConfigError(
                f"no such scenario; built-in ones: {builtin_scenarios()}, or give "
                f"a path to a .toml file",
                source=name_or_path,
            )
        p = Path(str(builtin))
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read scenario file: {exc.strerror}", source=str(p)) from None
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", source=str(p)) from None
    return scenario_from_dict(d, source=str(p), base_dir=p.parent)
