"""Calibration files: the project's own (TOML or JSON) and those of the standard tools.

:func:`load_calibration` reads, by content:

- episervo's own file (``schema = "episervo.calibration"``). Version 1 is the hyperbolic
  mirror ``[mirror] a, b``; version 2 adds ``model = "unified"`` with ``[unified] xi``,
  ``[distortion] k1 k2 p1 p2`` and ``skew``. Both carry ``[image] width height rim_px
  inner_px sectors_deg``, the mask (:mod:`episervo.camera.mask`).
- OpenCV FileStorage YAML or XML, as the omnidir calibration writes it: ``camera_matrix``
  (3x3, skew at [0][1]), ``distortion_coefficients`` (k1, k2, p1, p2) and ``xi``. It has no
  image size: give ``size=(width, height)``, unless the file has ``image_width`` and
  ``image_height``.
- camodocal ``model_type: MEI``: ``mirror_parameters`` (xi), ``distortion_parameters``
  (k1, k2, p1, p2), ``projection_parameters`` (gamma1, gamma2, u0, v0), ``image_width``,
  ``image_height``.
- Kalibr camchain or camera YAML: ``camera_model: omni``, ``intrinsics: [xi, fu, fv, pu, pv]``,
  ``distortion_model: radtan`` (or ``none``), ``distortion_coeffs: [k1, k2, p1, p2]`` and
  ``resolution: [w, h]``. In a camchain, the first ``omni`` camera, or ``camera="cam1"``.

A foreign file carries no mask: give ``rim_px`` (and ``inner_px``, ``sectors_deg``) to
:func:`load_calibration`, or set them in the converted file (``episervo calib convert``).
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any

from ..errors import CalibrationError
from .hyperbolic import HyperbolicCamera
from .model import Camera
from .unified import UnifiedCamera

CALIBRATION_SCHEMA = "episervo.calibration"
CALIBRATION_VERSION = 2


# ---------------------------------------------------------------------- episervo's own files
def calibration_dict(cam: Camera) -> dict:
    """The calibration-file mapping of ``cam`` (version 1 for a hyperbolic camera without a
    dead zone or sectors, so older readers still take it; version 2 otherwise)."""
    image: dict[str, Any] = {"width": int(cam.width), "height": int(cam.height)}
    if not math.isinf(cam.rim_px):
        image["rim_px"] = cam.rim_px
    if cam.inner_px:
        image["inner_px"] = cam.inner_px
    if cam.sectors_deg:
        image["sectors_deg"] = [list(s) for s in cam.sectors_deg]
    k = {"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy}
    if isinstance(cam, HyperbolicCamera):
        v = 1 if not (cam.inner_px or cam.sectors_deg) else 2
        d: dict[str, Any] = {"schema": CALIBRATION_SCHEMA, "version": v}
        if v == 2:
            d["model"] = "hyperbolic"
        d.update(mirror={"a": cam.a, "b": cam.b}, intrinsics=k, image=image)
        return d
    return {
        "schema": CALIBRATION_SCHEMA,
        "version": 2,
        "model": "unified",
        "unified": {"xi": cam.xi},
        "intrinsics": {**k, "skew": cam.skew},
        "distortion": {"k1": cam.k1, "k2": cam.k2, "p1": cam.p1, "p2": cam.p2},
        "image": image,
    }


def camera_from_dict(d: dict, source: str | None = None) -> Camera:
    """Build from the calibration-file mapping; CalibrationError naming a bad key."""
    if not isinstance(d, dict):
        raise CalibrationError(
            f"expected a table of calibration keys (schema, intrinsics, ...), got a {_kind(d)}",
            source,
        )
    try:
        if d.get("schema", CALIBRATION_SCHEMA) != CALIBRATION_SCHEMA:
            raise CalibrationError(
                f"schema is {d.get('schema')!r}, expected {CALIBRATION_SCHEMA!r}", source
            )
        if int(d.get("version", 1)) > CALIBRATION_VERSION:
            raise CalibrationError(
                f"version {d['version']} is newer than supported {CALIBRATION_VERSION}", source
            )
        model = d.get("model", "hyperbolic")
        k, img = d["intrinsics"], d.get("image", {})
        rim = img.get("rim_px")
        common: dict[str, Any] = dict(
            fx=float(k["fx"]),
            fy=float(k["fy"]),
            cx=float(k["cx"]),
            cy=float(k["cy"]),
            width=int(img.get("width", 640)),
            height=int(img.get("height", 640)),
            rim_px=math.inf if rim is None else float(rim),
            inner_px=float(img.get("inner_px", 0.0)),
            sectors_deg=tuple(tuple(s) for s in img.get("sectors_deg", ())),
        )
        if model == "hyperbolic":
            mir = d["mirror"]
            return HyperbolicCamera(a=float(mir["a"]), b=float(mir["b"]), **common)
        if model == "unified":
            dist = d.get("distortion", {})
            return UnifiedCamera(
                xi=float(d["unified"]["xi"]),
                skew=float(k.get("skew", 0.0)),
                **{n: float(dist.get(n, 0.0)) for n in ("k1", "k2", "p1", "p2")},  # type: ignore[arg-type]
                **common,
            )
        raise CalibrationError(f"model is {model!r}, expected 'hyperbolic' or 'unified'", source)
    except KeyError as exc:
        raise CalibrationError(f"missing key {exc.args[0]!r}", source) from None
    except CalibrationError as exc:
        if source and exc.source is None:
            raise CalibrationError(str(exc), source) from None
        raise
    except (TypeError, ValueError, AttributeError) as exc:  # e.g. a list where a table goes
        raise CalibrationError(f"bad value: {exc}", source) from None


def _kind(v: Any) -> str:
    """What a parsed JSON/TOML value is, for an error: 'list', 'number', ..."""
    kinds = {list: "list", str: "string", bool: "boolean", int: "number", float: "number"}
    return kinds.get(type(v), type(v).__name__)


def save_calibration(cam: Camera, path: str | Path) -> None:
    """Write episervo's calibration file: ``.json`` as JSON, anything else as TOML."""
    path = Path(path)
    d = calibration_dict(cam)
    if path.suffix.lower() == ".json":
        text = json.dumps(d, indent=2) + "\n"
    else:
        import tomli_w

        text = tomli_w.dumps(d)
    if not path.parent.is_dir():
        raise CalibrationError(
            f"cannot write: the folder {path.parent} does not exist (create it first)", str(path)
        )
    try:
        path.write_text(text)
    except OSError as exc:
        raise CalibrationError(f"cannot write: {exc.strerror or exc}", str(path)) from None


# ---------------------------------------------------------------------- reading any file
def load_calibration(
    path: str | Path,
    size: tuple[int, int] | None = None,
    camera: str | None = None,
    rim_px: float | None = None,
    inner_px: float | None = None,
    sectors_deg: tuple[tuple[float, float], ...] | None = None,
) -> Camera:
    """The camera of a calibration file of any supported kind (module docstring).

    size: (width, height) px, for files that do not say it (OpenCV's). camera: which camera
    of a Kalibr camchain (default: the first omni one). rim_px, inner_px, sectors_deg: the
    mask, overriding the file's. CalibrationError naming the file and what was wrong."""
    p = Path(path)
    src = str(p)
    try:
        text = p.read_text(errors="replace")
    except OSError as exc:
        raise CalibrationError(f"cannot read calibration file: {exc.strerror}", src) from None
    head = text.lstrip()[:200]
    suffix = p.suffix.lower()
    if suffix in (".toml", ".json") or head.startswith(("schema", "{", "[")):
        cam = _load_own(text, suffix, src)
    elif head.startswith("%YAML") or head.startswith("<?xml") or "<opencv_storage>" in head:
        cam = _load_filestorage(p, size, src)
    elif suffix in (".yaml", ".yml"):
        cam = _load_kalibr(text, camera, src)
    else:
        raise CalibrationError(
            "unknown calibration format (expected episervo TOML/JSON, OpenCV FileStorage "
            "YAML/XML, camodocal MEI YAML or Kalibr YAML)",
            src,
        )
    changes: dict[str, Any] = {}
    if rim_px is not None:
        changes["rim_px"] = float(rim_px)
    if inner_px is not None:
        changes["inner_px"] = float(inner_px)
    if sectors_deg is not None:
        changes["sectors_deg"] = tuple(sectors_deg)
    try:
        return cam.with_changes(**changes) if changes else cam
    except CalibrationError as exc:
        raise CalibrationError(str(exc), src) from None


def _load_own(text: str, suffix: str, src: str) -> Camera:
    try:
        d = (
            json.loads(text)
            if suffix == ".json" or text.lstrip().startswith("{")
            else tomllib.loads(text)
        )
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise CalibrationError(f"not a valid calibration file: {exc}", src) from None
    return camera_from_dict(d, source=src)


def _unified(src: str, **kw) -> UnifiedCamera:
    try:
        return UnifiedCamera(**kw)
    except CalibrationError as exc:
        raise CalibrationError(str(exc), src) from None


def _load_filestorage(p: Path, size: tuple[int, int] | None, src: str) -> UnifiedCamera:
    """OpenCV omnidir (camera_matrix, distortion_coefficients, xi) or camodocal MEI."""
    import cv2  # OpenCV reads its own YAML and XML dialects

    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        # OpenCV's Python binding raises a parse error as a SystemError caused by it
        err = exc if isinstance(exc, cv2.error) else exc.__cause__
        if not isinstance(err, cv2.error):
            raise
        raise CalibrationError(f"OpenCV cannot parse it: {err.msg.strip()}", src) from None
    try:
        root = fs.root()
        if not root.getNode("model_type").empty():
            return _camodocal_mei(root, size, src)
        return _opencv_omnidir(root, size, src)
    finally:
        fs.release()


def _fs_real(node, name: str, src: str) -> float:
    """The number ``name`` of a FileStorage node: a scalar, or a 1x1 matrix."""
    n = node.getNode(name)
    if n.empty():
        raise CalibrationError(f"missing key {name!r}", src)
    if n.isReal() or n.isInt():
        return float(n.real())
    m = n.mat()
    if m is None or m.size != 1:
        raise CalibrationError(f"{name}: expected one number", src)
    return float(m.ravel()[0])


def _fs_size(root, size: tuple[int, int] | None, src: str) -> tuple[int, int]:
    """(width, height) px: the file's image_width and image_height, else ``size``."""
    if not root.getNode("image_width").empty():
        return int(_fs_real(root, "image_width", src)), int(_fs_real(root, "image_height", src))
    if size is None:
        raise CalibrationError(
            "an OpenCV calibration carries no image size: give size=(width, height) "
            "(--size WIDTHxHEIGHT on the command line)",
            src,
        )
    return int(size[0]), int(size[1])


def _camodocal_mei(root, size: tuple[int, int] | None, src: str) -> UnifiedCamera:
    """camodocal's ``model_type: MEI`` (mirror, distortion and projection parameters)."""
    model = root.getNode("model_type")
    if model.string().upper() != "MEI":
        raise CalibrationError(
            f"camodocal model_type {model.string()!r}: only MEI is the unified model", src
        )
    mir = root.getNode("mirror_parameters")
    dist = root.getNode("distortion_parameters")
    proj = root.getNode("projection_parameters")
    w, h = _fs_size(root, size, src)
    return _unified(
        src,
        xi=_fs_real(mir, "xi", src),
        fx=_fs_real(proj, "gamma1", src),
        fy=_fs_real(proj, "gamma2", src),
        cx=_fs_real(proj, "u0", src),
        cy=_fs_real(proj, "v0", src),
        **{k: _fs_real(dist, k, src) for k in ("k1", "k2", "p1", "p2")},
        width=w,
        height=h,
    )


def _opencv_omnidir(root, size: tuple[int, int] | None, src: str) -> UnifiedCamera:
    """OpenCV omnidir's camera_matrix (skew at [0][1]), distortion_coefficients and xi."""
    K = root.getNode("camera_matrix").mat()
    if K is None or K.shape != (3, 3):
        raise CalibrationError("camera_matrix: expected a 3x3 matrix", src)
    D = root.getNode("distortion_coefficients").mat()
    if D is None or D.size != 4:
        raise CalibrationError("distortion_coefficients: expected 4 values (k1, k2, p1, p2)", src)
    d = [float(v) for v in D.ravel()]
    w, h = _fs_size(root, size, src)
    return _unified(
        src,
        xi=_fs_real(root, "xi", src),
        fx=float(K[0, 0]),
        fy=float(K[1, 1]),
        cx=float(K[0, 2]),
        cy=float(K[1, 2]),
        skew=float(K[0, 1]),
        k1=d[0],
        k2=d[1],
        p1=d[2],
        p2=d[3],
        width=w,
        height=h,
    )


def _load_kalibr(text: str, camera: str | None, src: str) -> UnifiedCamera:
    import yaml

    try:
        d = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CalibrationError(f"not valid YAML: {exc}", src) from None
    if not isinstance(d, dict):
        raise CalibrationError("expected a YAML mapping", src)
    if "camera_model" in d:
        cams = {"camera": d}
    else:
        cams = {k: v for k, v in d.items() if isinstance(v, dict) and "camera_model" in v}
    if not cams:
        raise CalibrationError("no camera_model in this YAML file (not a Kalibr file?)", src)
    if camera is not None:
        if camera not in cams:
            raise CalibrationError(f"no camera {camera!r}; cameras here: {sorted(cams)}", src)
        name = camera
    else:
        omni = [k for k, v in cams.items() if v.get("camera_model") == "omni"]
        if not omni:
            models = {k: v.get("camera_model") for k, v in cams.items()}
            raise CalibrationError(f"no omni camera (the unified model) here: {models}", src)
        name = omni[0]
    c = cams[name]
    if c.get("camera_model") != "omni":
        raise CalibrationError(
            f"{name}: camera_model {c.get('camera_model')!r}; only omni is the unified model",
            src,
        )
    dm = c.get("distortion_model", "none")
    if dm not in ("radtan", "none"):
        raise CalibrationError(f"{name}: distortion_model {dm!r}; expected radtan or none", src)
    try:
        xi, fu, fv, pu, pv = (float(v) for v in c["intrinsics"])
        dist = (
            [float(v) for v in c.get("distortion_coeffs", [0, 0, 0, 0])]
            if dm == "radtan"
            else [0.0] * 4
        )
        if len(dist) != 4:
            raise ValueError(f"distortion_coeffs: expected 4 values, got {len(dist)}")
        w, h = (int(v) for v in c["resolution"])
    except KeyError as exc:
        raise CalibrationError(f"{name}: missing key {exc.args[0]!r}", src) from None
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{name}: bad value: {exc}", src) from None
    return _unified(
        src,
        xi=xi,
        fx=fu,
        fy=fv,
        cx=pu,
        cy=pv,
        k1=dist[0],
        k2=dist[1],
        p1=dist[2],
        p2=dist[3],
        width=w,
        height=h,
    )
