"""The arguments every simulation command shares (simulate, sweep, matrix, render,
track-eval): the scenario and its run overrides, the realism flags, and the scenario they
make (:func:`scenario_from_args`)."""

from __future__ import annotations

import argparse

from ..argtypes import (
    fraction_arg,
    frames_arg,
    nonneg_arg,
    positive_arg,
    tolerance_arg,
)

#: one flag per imperfection: (flag, type, metavar, help); the field is the flag's name
REALISM_FLAGS = (
    ("--shot-noise", nonneg_arg, "K", "signal-dependent noise: variance = K x grey level"),
    ("--read-noise", nonneg_arg, "GREY", "sensor read noise, grey levels (std)"),
    ("--gain-drift", fraction_arg, "FRAC", "slow exposure/gain drift amplitude"),
    ("--auto-exposure", bool, None, "the camera's gain tracks mid-grey"),
    ("--vignetting", fraction_arg, "FRAC", "brightness lost at the rim"),
    ("--defocus-px", nonneg_arg, "PX", "defocus blur sigma"),
    ("--exposure-s", nonneg_arg, "S", "exposure time: motion blur from the robot's motion"),
    ("--jpeg-quality", int, "Q", "JPEG compression at this quality (1-100)"),
    ("--lighting-change", bool, None, "run lights dimmed 40 %%, one lamp off"),
    ("--people", int, "N", "people walking through the hall"),
    ("--body-radius-px", nonneg_arg, "PX", "camera body hiding the image centre"),
    ("--mast-deg", nonneg_arg, "DEG", "a mast hiding this wide a sector"),
)

#: the run overrides: (argument name, field of the scenario's run it replaces)
RUN_FIELDS = (
    ("seed", "seed"),
    ("noise_px", "noise_px"),
    ("calib_error", "calib_error_pct"),
    ("controller", "controller"),
    ("max_time", "max_time_s"),
    ("features", "features"),
    ("frame_rate", "rate_hz"),
    ("dt_jitter", "dt_jitter"),
    ("drop", "drop"),
    ("delay", "delay_frames"),
    ("mount_tilt", "mount_tilt_deg"),
    ("mount_offset", "mount_offset_mm"),
)


def add_sim_args(p: argparse.ArgumentParser) -> None:
    """The scenario, its run overrides and the realism group, on command parser ``p``."""
    _add_scenario_args(p)
    _add_timing_args(p)
    _add_realism_args(p)


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario",
        default="paper",
        help="built-in scenario name (see sim/scenarios/) or a .toml path (default: paper)",
    )
    p.add_argument("--seed", type=int, default=None, help="noise / calibration-error seed")
    p.add_argument(
        "--noise-px",
        type=nonneg_arg,
        default=None,
        help="Gaussian pixel noise, standard deviation in pixels",
    )
    p.add_argument(
        "--calib-error",
        type=nonneg_arg,
        default=None,
        metavar="PCT",
        help="calibration error handed to the controller, percent",
    )
    p.add_argument(
        "--controller",
        choices=("default", "paper"),
        default=None,
        help="default: with initial alignment and the robust laws; paper: the paper's laws exactly",
    )
    p.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="NODE.KEY=VALUE",
        help="a controller or tracker parameter over the scenario's [controller] / [tracker] "
        "table (repeatable; e.g. controller.alpha=2, tracker.max_pairs=300; the keys of a "
        "launch file's [process.params], docs/parameters.md)",
    )
    p.add_argument(
        "--mount-tilt",
        type=nonneg_arg,
        default=None,
        metavar="DEG",
        help="the camera head's axis leans this much (towards an azimuth drawn from the seed): "
        "the images are those of the tilted head, the calibration that of an upright one",
    )
    p.add_argument(
        "--mount-offset",
        type=nonneg_arg,
        default=None,
        metavar="MM",
        help="the mirror's focus this far off the robot's rotation axis (direction from the seed)",
    )
    p.add_argument("--max-time", type=float, default=None, help="simulated seconds allowed")
    p.add_argument(
        "--features",
        choices=("ideal", "rendered"),
        default=None,
        help="ideal: projected scene points; rendered: rendered images through the OpenCV tracker",
    )


def _add_timing_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--frame-rate",
        type=positive_arg,
        default=None,
        metavar="HZ",
        help="camera frame rate (default: the scenario's, 30)",
    )
    p.add_argument(
        "--dt-jitter",
        type=fraction_arg,
        default=None,
        metavar="FRAC",
        help="jitter every frame interval by up to +/- this fraction (e.g. 0.5)",
    )
    p.add_argument(
        "--drop",
        type=fraction_arg,
        default=None,
        metavar="FRAC",
        help="lose this fraction of frames at random (e.g. 0.2)",
    )
    p.add_argument(
        "--delay",
        type=frames_arg,
        default=None,
        metavar="FRAMES",
        help="apply every command this many frames late (actuation delay)",
    )
    p.add_argument(
        "--tolerance",
        type=tolerance_arg,
        default=None,
        metavar="M,DEG",
        help="ground-truth tolerance of 'converged' (default 0.02,0.2)",
    )


def _add_realism_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group(
        "realism (rendered features): the virtual camera's imperfections, a preset and any "
        "field on top (sim/render/realism.py)"
    )
    g.add_argument("--realism", choices=("none", "realistic", "harsh"), default=None)
    for flag, typ, metavar, what in REALISM_FLAGS:
        if typ is bool:
            g.add_argument(flag, action="store_true", default=None, help=what)
        else:
            g.add_argument(flag, type=typ, default=None, metavar=metavar, help=what)


def scenario_from_args(args):
    """The scenario of ``--scenario`` with the command's run overrides, ``--set`` parameters
    and realism flags applied (a flag left out keeps the scenario's own value)."""
    from episervo_sim.scenario import load_scenario

    sc = load_scenario(args.scenario)
    kw = {}
    for a, k in RUN_FIELDS:
        v = getattr(args, a, None)
        if v is not None:
            kw[k] = v
    tol = getattr(args, "tolerance", None)
    if tol is not None:
        kw["tol_position_m"], kw["tol_heading_deg"] = tol
    sc = sc.with_run(**kw) if kw else sc
    if getattr(args, "set", None):
        sc = sc.with_params(args.set)
    fields = {
        f[0][2:].replace("-", "_"): getattr(args, f[0][2:].replace("-", "_"), None)
        for f in REALISM_FLAGS
    }
    if getattr(args, "realism", None) is not None or any(v is not None for v in fields.values()):
        import dataclasses

        from episervo_sim.render.realism import realism_from

        base = args.realism
        if base is None:  # flags on top of the scenario's own realism
            sc = sc.with_realism(
                dataclasses.replace(
                    sc.realism, **{k: v for k, v in fields.items() if v is not None}
                )
            )
        else:
            sc = sc.with_realism(realism_from(base, **fields))
    return sc
