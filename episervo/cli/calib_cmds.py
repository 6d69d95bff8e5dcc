"""``episervo calib show FILE [OTHER]``, ``episervo calib convert IN -o OUT.toml`` and
``episervo calib refine RECORDING -o OUT.toml``: calibration files of any supported kind
(docs/camera.md)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..argtypes import pair_arg


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().replace(",", "x").split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"size must be positive, got {text!r}")
    return w, h


def _load(args, path=None):
    from ..camera import load_calibration

    return load_calibration(
        path or args.file,
        size=args.size,
        camera=args.camera,
        rim_px=args.rim_px,
        inner_px=args.inner_px,
        sectors_deg=tuple(args.sector) if args.sector else None,
    )


def cmd_show(args) -> int:
    from ..camera.view import field_of_view

    cam = _load(args)
    if args.other:
        return _compare(args, cam, _load(args, args.other))
    fov = field_of_view(cam)
    params = {k: v for k, v in vars(cam).items()}
    if args.json:
        print(json.dumps({"model": cam.model, **params, "field_of_view": fov}, default=str))
    else:
        print(f"{args.file}: {cam.model} camera, {cam.width} x {cam.height} px")
        print(
            "  "
            + ", ".join(
                f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}"
                for k, v in params.items()
                if k not in ("width", "height")
            )
        )
        if fov["elevation_min_deg"] is None:
            print("  field of view: no pixel sees the scene (check rim_px and inner_px)")
        else:
            print(
                f"  field of view: elevation {fov['elevation_min_deg']:+.1f} to "
                f"{fov['elevation_max_deg']:+.1f} deg, azimuth {fov['azimuth_deg']:.0f} of "
                f"360 deg, {fov['pixels']} pixels sampled (every 2nd)"
            )
    if args.out:
        import cv2

        from ..plots import plot_calibration

        img = cv2.imread(args.image, cv2.IMREAD_UNCHANGED) if args.image else None
        if args.image and img is None:
            print(f"episervo calib show: cannot read image {args.image}")
            return 2
        print(f"wrote {plot_calibration(cam, Path(args.out), img)}")
    return 0


def _compare(args, a, b) -> int:
    """``calib show A B``: the parameters of both, side by side, and B - A."""
    pa, pb = vars(a), vars(b)
    names = [k for k in pa if k in pb and k not in ("width", "height")]
    names += [k for k in pb if k not in pa]
    if args.json:
        diff = {
            k: pb[k] - pa[k]
            for k in names
            if isinstance(pa.get(k), (int, float)) and isinstance(pb.get(k), (int, float))
        }
        both = {"a": {"model": a.model, **pa}, "b": {"model": b.model, **pb}, "b_minus_a": diff}
        print(json.dumps(both, default=str))
        return 0
    print(f"A {args.file}: {a.model} camera, {a.width} x {a.height} px")
    print(f"B {args.other}: {b.model} camera, {b.width} x {b.height} px")
    print(f"  {'':<12} {'A':>14} {'B':>14} {'B - A':>12}")
    for k in names:
        va, vb = pa.get(k, "-"), pb.get(k, "-")
        if isinstance(va, (int, float)) and isinstance(vb, (int, float)):
            print(f"  {k:<12} {va:>14.7g} {vb:>14.7g} {vb - va:>+12.4g}")
        elif va != vb:
            print(f"  {k:<12} {va!s:>14} {vb!s:>14}")
    ratio = (b.fx / b.fy) / (a.fx / a.fy) - 1.0
    print(f"  {'fx / fy':<12} {a.fx / a.fy:>14.7g} {b.fx / b.fy:>14.7g} {ratio:>+12.4g} (relative)")
    if a.model == b.model == "hyperbolic":  # the mirror's shape, what calib refine fits
        sa, sb = a.b / a.a, b.b / b.a
        print(f"  {'b / a':<12} {sa:>14.7g} {sb:>14.7g} {sb / sa - 1.0:>+12.4g} (relative)")
    return 0


def cmd_refine(args) -> int:
    from ..calib_refine import refine_recording, report_lines
    from ..camera import load_calibration, save_calibration
    from ..recording.parts import recording_parts

    given = load_calibration(args.calibration) if args.calibration else None
    parts = recording_parts(args.recording)
    r = refine_recording(parts if len(parts) > 1 else parts[0], given)
    if not r.estimated:
        print(
            f"episervo calib refine: cannot estimate the image centre, aspect or "
            f"{r.summary.shape_name}: {r.why_not()}; wrote nothing",
            file=sys.stderr,
        )
        return 1
    for line in report_lines(r):
        print(line)
    save_calibration(r.camera, args.output)
    compare = f" (compare: episervo calib show {args.calibration} {args.output})"
    print(f"wrote {args.output}" + (compare if args.calibration else ""))
    return 0


def cmd_convert(args) -> int:
    from ..camera import save_calibration

    cam = _load(args)
    save_calibration(cam, args.output)
    print(f"wrote {args.output} ({cam.model} camera, {cam.width} x {cam.height} px)")
    return 0


def _common(p) -> None:
    p.add_argument(
        "file", metavar="FILE", help="episervo TOML/JSON, OpenCV YAML/XML, Kalibr, camodocal"
    )
    p.add_argument("--size", type=_size, metavar="WxH", help="image size, for OpenCV files")
    p.add_argument("--camera", help="which camera of a Kalibr camchain (default: the first omni)")
    p.add_argument("--rim-px", type=float, help="mirror rim radius, px (sets the mask)")
    p.add_argument("--inner-px", type=float, help="dead zone (camera body) radius, px")
    p.add_argument(
        "--sector",
        type=pair_arg(float, "FROM,TO degrees"),
        action="append",
        metavar="FROM,TO",
        help="an image azimuth range hidden by a mast, degrees (repeatable)",
    )


def register(sub) -> None:
    cp = sub.add_parser("calib", help="calibration files: show, convert, refine")
    csub = cp.add_subparsers(dest="calib_command", metavar="ACTION")
    csub.required = True
    sh = csub.add_parser(
        "show", help="parameters, field of view, and a figure of the mask; or two compared"
    )
    _common(sh)
    sh.add_argument("other", nargs="?", metavar="OTHER", help="a second calibration: compare")
    sh.add_argument("-o", "--out", metavar="FILE.png", help="draw the rim, horizon and rings")
    sh.add_argument("--image", metavar="IMAGE", help="draw over this camera image")
    sh.add_argument("--json", action="store_true")
    sh.set_defaults(func=cmd_show)
    cv = csub.add_parser("convert", help="write episervo's calibration file (TOML or JSON)")
    _common(cv)
    cv.add_argument("-o", "--output", required=True, metavar="OUT.toml")
    cv.set_defaults(func=cmd_convert)
    rf = csub.add_parser(
        "refine",
        help="refine a calibration from a recorded run (image centre, aspect, mirror shape)",
    )
    rf.add_argument(
        "recording",
        metavar="RECORDING.mcap",
        help="the run's recording (a file, a split set's first part or its folder)",
    )
    rf.add_argument(
        "--calibration",
        metavar="FILE",
        help="the calibration the run used (default: the recording's camera/calibration)",
    )
    rf.add_argument("-o", "--output", required=True, metavar="OUT.toml")
    rf.set_defaults(func=cmd_refine)
