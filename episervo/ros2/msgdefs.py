"""episervo's own messages as ROS 2 message definitions: the ``episervo_msgs`` package,
generated from the wire declarations (:mod:`episervo.messages.schema`), so a bag exported by
``episervo export ros2`` names its types and ROS 2 tools can read every field.

One ``.msg`` per wire message (:func:`msg_text`), in the declaration's field order:

- ``stamp`` (float seconds) becomes ``std_msgs/Header header`` (its stamp to the ns; the
  frame id the exporter gives, "" by default);
- float -> ``float64``, int -> ``int64``, bool -> ``bool``, str -> ``string`` (the allowed
  values, if any, in a comment), bytes -> ``uint8[]``;
- an array -> an unbounded array of its dtype (``float64[]``, ``int64[]``, ``float32[]``),
  rows of ``cols`` columns flattened row-major (said in a comment);
- an optional scalar -> a sequence of at most one (``float64[<=1]``: empty when absent, the
  ROS 2 idiom for an optional field); an optional array -> its array (empty when absent).

The unit and meaning of each field are its comment. :func:`register` adds the package to
the CDR codec's type store (:func:`episervo.ros2.cdr.typestore`), so ``cdr.encode`` and
``cdr.decode`` take its types; :func:`to_ros` and :func:`from_ros` convert a wire message to
its ``episervo_msgs`` object and back, losslessly but for the stamp's rounding to the ns.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from ..messages import ALL_MESSAGES, Field, Message
from . import cdr

PACKAGE = "episervo_msgs"

_SCALARS = {"float": "float64", "int": "int64", "bool": "bool", "str": "string"}
_DTYPES = {"float64": "float64", "float32": "float32", "int64": "int64", "int32": "int32"}


def ros_typename(cls: type[Message]) -> str:
    """``episervo.Calibration`` -> ``episervo_msgs/msg/Calibration``."""
    return f"{PACKAGE}/msg/{cls.NAME}"


def _ros_type(f: Field) -> str:
    if f.kind == "array":
        return f"{_DTYPES[f.dtype]}[]"
    if f.kind == "bytes":
        return "uint8[]"
    t = _SCALARS[f.kind]
    return f"{t}[<=1]" if f.optional else t


def _comment(f: Field) -> str:
    parts = [f.doc + (f" [{f.unit}]" if f.unit else "")] if f.doc or f.unit else []
    if f.choices:
        parts.append("one of: " + ", ".join(f.choices))
    if f.kind == "array" and f.cols:
        parts.append(f"rows of {f.cols} columns, flattened row-major")
    if f.optional:
        parts.append("empty when absent")
    if f.kind in ("float", "array") and not f.finite:
        parts.append("may be NaN")
    return "; ".join(p.strip() for p in parts)


def msg_text(cls: type[Message]) -> str:
    """The ``.msg`` definition of a wire message (module docstring: the mapping)."""
    lines = [f"# {cls.SCHEMA} v{cls.VERSION}: {cls.DOC}".rstrip(), ""]
    for f in cls.FIELDS:
        if f.name == "stamp" and f.kind == "float":
            decl, note = "std_msgs/Header header", f"stamp: {f.doc} [s]"
        else:
            decl, note = f"{_ros_type(f)} {f.name}", _comment(f)
        lines.append(f"{decl}  # {note}" if note else decl)
    return "\n".join(lines) + "\n"


def definitions() -> dict[str, str]:
    """Every wire message's ``.msg`` text, by its ROS 2 type name."""
    return {ros_typename(c): msg_text(c) for c in ALL_MESSAGES}


@functools.cache
def register():
    """The codec's type store with ``episervo_msgs`` registered in it (once); returned."""
    from rosbags.typesys import get_types_from_msg

    store = cdr.typestore()
    types: dict = {}
    for name, text in definitions().items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def by_typename() -> dict[str, type[Message]]:
    """The wire message class of each ``episervo_msgs`` type name."""
    return {ros_typename(c): c for c in ALL_MESSAGES}


def _to_field(f: Field, v: Any) -> Any:
    if f.kind == "array":
        dt = np.dtype(f.dtype)
        return np.zeros(0, dt) if v is None else np.ascontiguousarray(v, dt).reshape(-1)
    if f.kind == "bytes":
        return np.frombuffer(bytes(v), np.uint8).copy()
    cast = {"float": float, "int": int, "bool": bool, "str": str}[f.kind]
    if f.optional:
        if v is None:
            return [] if f.kind == "str" else np.zeros(0, _SCALARS[f.kind])
        return [cast(v)] if f.kind == "str" else np.array([cast(v)], _SCALARS[f.kind])
    return cast(v)


def to_ros(msg: Message, frame_id: str = "") -> Any:
    """The ``episervo_msgs`` object of a wire message (``frame_id`` in its header)."""
    store = register()
    cls = type(msg)
    kw: dict[str, Any] = {}
    for f in cls.FIELDS:
        v = getattr(msg, f.name)
        if f.name == "stamp" and f.kind == "float":
            kw["header"] = cdr.header(v, frame_id)
        else:
            kw[f.name] = _to_field(f, v)
    return store.types[ros_typename(cls)](**kw)


def _from_field(f: Field, v: Any) -> Any:
    if f.kind == "array":
        a = np.asarray(v, dtype=f.dtype)
        if f.optional and a.size == 0:
            return None
        return a.reshape(-1, f.cols) if f.cols else a
    if f.kind == "bytes":
        return np.asarray(v, dtype=np.uint8).tobytes()
    cast = {"float": float, "int": int, "bool": bool, "str": str}[f.kind]
    if f.optional:
        return cast(v[0]) if len(v) else None
    return cast(v)


def from_ros(obj: Any, cls: type[Message]) -> Message:
    """The wire message ``cls`` of an ``episervo_msgs`` object (ValueError or MessageError
    when its values break the message's rules)."""
    kw: dict[str, Any] = {}
    for f in cls.FIELDS:
        if f.name == "stamp" and f.kind == "float":
            kw["stamp"] = cdr.time_s(obj.header.stamp)
        else:
            kw[f.name] = _from_field(f, getattr(obj, f.name))
    return cls(**kw)


_PACKAGE_XML = """<?xml version="1.0"?>
<package format="3">
  <name>episervo_msgs</name>
  <version>{version}</version>
  <description>episervo's wire messages as ROS 2 messages (generated by episervo from its
  message declarations; see docs/protocol.md for each field).</description>
  <maintainer email="episervo@localhost">episervo</maintainer>
  <license>MIT</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>std_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export><build_type>ament_cmake</build_type></export>
</package>
"""

_CMAKE = """cmake_minimum_required(VERSION 3.8)
project(episervo_msgs)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
rosidl_generate_interfaces(${{PROJECT_NAME}}
{files}
  DEPENDENCIES std_msgs
)
ament_export_dependencies(rosidl_default_runtime)
ament_package()
"""


def write_package(folder) -> list:
    """Write the ``episervo_msgs`` ROS 2 package to ``folder`` (created; its files
    overwritten): package.xml, CMakeLists.txt and msg/<Name>.msg, for ``colcon build``, so
    ROS 2 tools (``ros2 bag play``, rclpy) have the types of an exported bag. Returns the
    paths written."""
    from pathlib import Path

    from .. import __version__

    root = Path(folder)
    (root / "msg").mkdir(parents=True, exist_ok=True)
    names = [c.NAME for c in ALL_MESSAGES]
    files = {
        root / "package.xml": _PACKAGE_XML.format(version=_ros_version(__version__)),
        root / "CMakeLists.txt": _CMAKE.format(files="\n".join(f'  "msg/{n}.msg"' for n in names)),
        **{root / "msg" / f"{c.NAME}.msg": msg_text(c) for c in ALL_MESSAGES},
    }
    for path, text in files.items():
        path.write_text(text)
    return list(files)


def _ros_version(v: str) -> str:
    """A package.xml version (three integers) of a Python version string."""
    import re

    nums = [int(n) for n in re.findall(r"\d+", v)[:3]]
    return ".".join(str(n) for n in nums + [0] * (3 - len(nums)))
