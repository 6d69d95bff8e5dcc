"""The plot channels of the view: plain JSON objects with their JSON Schemas
(:data:`PLOT_SCHEMAS`, declared by the export and the live view), one row per tracker frame,
controller state, velocity command, odometry message and route state."""

from __future__ import annotations

import math
import typing

import numpy as np

from ..messages import ControllerStateMsg, MatchesMsg, OdometryMsg, RouteStateMsg, TwistMsg

PHASES: tuple[str, ...] = typing.get_args(typing.get_type_hints(ControllerStateMsg)["phase"])
TRACKER_STATES: tuple[str, ...] = typing.get_args(typing.get_type_hints(MatchesMsg)["status"])
ROUTE_PHASES: tuple[str, ...] = typing.get_args(typing.get_type_hints(RouteStateMsg)["phase"])


def _n(x) -> float | None:
    """A JSON number (None for NaN and infinities, which JSON cannot hold)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _num(desc: str, unit: str = "") -> dict:
    return {"type": ["number", "null"], "description": desc + (f" [{unit}]" if unit else "")}


#: JSON Schemas of the plot channels (the export and the live view declare these)
PLOT_SCHEMAS: dict[str, dict] = {
    "controller": {
        "title": "episervo.view.Controller",
        "type": "object",
        "properties": {
            "phase": {"type": "string", "enum": list(PHASES)},
            "phase_index": {"type": "integer", "description": "index in " + ", ".join(PHASES)},
            "reason": {"type": "string"},
            "xi": _num("auto-epipolar measure sigma_3^2/sigma_2"),
            "log10_xi": _num("log10 of xi (plots better)"),
            "s": _num("summed bi-conic arc lengths", "px"),
            "n_pairs": {"type": "integer"},
            "vx": _num("commanded forward speed", "m/s"),
            "vy": _num("commanded left speed", "m/s"),
            "omega": _num("commanded turn rate", "rad/s"),
            "heading_estimate_deg": _num("estimated heading error", "deg"),
            "distance_estimate": _num("estimated distance to the goal", "m"),
            "compute_ms": _num("controller step time", "ms"),
            "selfcal_cx": _num("online calibration: image centre in use, x", "px"),
            "selfcal_cy": _num("online calibration: image centre in use, y", "px"),
            "selfcal_aspect": _num("online calibration: fx / fy in use"),
            "selfcal_centre_sigma_px": _num("1-sigma of the last centre fit", "px"),
            "selfcal_shape": _num("online calibration: mirror shape in use (b/a or xi)"),
            "selfcal_applied": _num("refinements applied so far"),
        },
        "required": ["phase", "phase_index", "reason", "n_pairs"],
    },
    "tracker": {
        "title": "episervo.view.Tracker",
        "type": "object",
        "properties": {
            "status": {"type": "string", "enum": list(TRACKER_STATES)},
            "status_index": {"type": "integer", "description": "0 OK, 1 DEGRADED, 2 LOST"},
            "reason": {"type": "string"},
            "n_pairs": {"type": "integer"},
            "median_displacement_px": _num("median distance desired -> current", "px"),
            "compute_ms": _num("tracker step time", "ms"),
        },
        "required": ["status", "status_index", "reason", "n_pairs"],
    },
    "command": {
        "title": "episervo.view.Command",
        "type": "object",
        "properties": {
            "vx": _num("forward", "m/s"),
            "vy": _num("left", "m/s"),
            "omega": _num("counter-clockwise", "rad/s"),
            "speed": _num("linear speed", "m/s"),
        },
        "required": ["vx", "vy", "omega", "speed"],
    },
    "odometry": {
        "title": "episervo.view.Odometry",
        "type": "object",
        "properties": {
            "x": _num("", "m"),
            "y": _num("", "m"),
            "theta_deg": _num("heading", "deg"),
            "vx": _num("", "m/s"),
            "vy": _num("", "m/s"),
            "omega": _num("", "rad/s"),
            "estop": {"type": "boolean"},
            "timed_out": {"type": "boolean"},
        },
        "required": ["x", "y", "theta_deg", "estop", "timed_out"],
    },
    "route": {
        "title": "episervo.view.Route",
        "type": "object",
        "properties": {
            "route": {"type": "string"},
            "key": {"type": "integer", "description": "the key being servoed to, from 0"},
            "keys_total": {"type": "integer"},
            "progress": _num("the key being servoed to over the last key (0-1)"),
            "phase": {"type": "string", "enum": list(ROUTE_PHASES)},
            "phase_index": {
                "type": "integer",
                "description": "index in " + ", ".join(ROUTE_PHASES),
            },
            "switches": {"type": "integer"},
            "reason": {"type": "string", "description": "why the last switch was made"},
            "lost": {"type": ["string", "null"], "description": "LOST at key k: why"},
        },
        "required": ["route", "key", "keys_total", "phase", "switches"],
    },
}


def plot_schema(topic: str) -> dict:
    """The JSON Schema of a plot topic (``/<robot>/controller``, ...)."""
    return PLOT_SCHEMAS[topic.rsplit("/", 1)[-1]]


def tracker_row(msg: MatchesMsg) -> dict:
    """The ``tracker`` channel's row of one tracker frame."""
    d = np.linalg.norm(msg.current_px - msg.desired_px, axis=1) if len(msg.ids) else []
    return {
        "status": msg.status,
        "status_index": TRACKER_STATES.index(msg.status),
        "reason": msg.reason,
        "n_pairs": len(msg.ids),
        "median_displacement_px": _n(np.median(d)) if len(d) else None,
        "compute_ms": _n(msg.compute_ms),
    }


def controller_row(msg: ControllerStateMsg) -> dict:
    """The ``controller`` channel's row of one controller state (the heading in degrees)."""
    he = msg.heading_estimate
    return {
        "phase": msg.phase,
        "phase_index": PHASES.index(msg.phase),
        "reason": msg.reason,
        "xi": _n(msg.xi),
        "log10_xi": _n(math.log10(msg.xi)) if msg.xi > 0 else None,
        "s": _n(msg.s),
        "n_pairs": msg.n_pairs,
        "vx": _n(msg.vx),
        "vy": _n(msg.vy),
        "omega": _n(msg.omega),
        "heading_estimate_deg": _n(math.degrees(he)) if he is not None else None,
        "distance_estimate": _n(msg.distance_estimate),
        "compute_ms": _n(msg.compute_ms),
        "selfcal_cx": _n(msg.selfcal_cx),
        "selfcal_cy": _n(msg.selfcal_cy),
        "selfcal_aspect": _n(msg.selfcal_aspect),
        "selfcal_centre_sigma_px": _n(msg.selfcal_centre_sigma_px),
        "selfcal_shape": _n(msg.selfcal_shape),
        "selfcal_applied": _n(msg.selfcal_applied),
    }


def command_row(msg: TwistMsg) -> dict:
    """The ``command`` channel's row of one velocity command, with its linear speed."""
    return {
        "vx": _n(msg.vx),
        "vy": _n(msg.vy),
        "omega": _n(msg.omega),
        "speed": _n(math.hypot(msg.vx, msg.vy)),
    }


def odometry_row(msg: OdometryMsg) -> dict:
    """The ``odometry`` channel's row of one odometry message (the heading in degrees)."""
    return {
        "x": _n(msg.x),
        "y": _n(msg.y),
        "theta_deg": _n(math.degrees(msg.theta)),
        "vx": _n(msg.vx),
        "vy": _n(msg.vy),
        "omega": _n(msg.omega),
        "estop": msg.estop,
        "timed_out": msg.timed_out,
    }


def route_row(msg: RouteStateMsg) -> dict:
    """The ``route`` channel's row of one route state."""
    return {
        "route": msg.route,
        "key": msg.key,
        "keys_total": msg.keys_total,
        "progress": _n(msg.key / max(1, msg.keys_total - 1)),
        "phase": msg.phase,
        "phase_index": ROUTE_PHASES.index(msg.phase),
        "switches": msg.switches,
        "reason": msg.reason,
        "lost": msg.lost,
    }
