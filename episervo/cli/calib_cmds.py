"""``episervo calib show FILE`` and ``episervo calib convert IN -o OUT.toml``: calibration
files of any supported kind (docs/camera.md)."""

from __future__ import annotations

import argparse
import json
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


def _load(args):
    from ..camera import load_calibration

    return load_calibration(
        args.file,
        size=args.size,
        camera=args.camera,
        rim_px=args.rim_px,
        inner_px=args.inner_px,
        sectors_deg=tuple(args.sector) if args.sector else None,
    )


def cmd_show(args) -> int:
    from ..camera.view import field_of_view

    cam = _load(args)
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
    cp = sub.add_parser("calib", help="calibration files: show, convert")
    csub = cp.add_subparsers(dest="calib_command", metavar="ACTION")
    csub.required = True
    sh = csub.add_parser("show", help="parameters, field of view, and a figure of the mask")
    _common(sh)
    sh.add_argument("-o", "--out", metavar="FILE.png", help="draw the rim, horizon and rings")
    sh.add_argument("--image", metavar="IMAGE", help="draw over this camera image")
    sh.add_argument("--json", action="store_true")
    sh.set_defaults(func=cmd_show)
    cv = csub.add_parser("convert", help="write episervo's calibration file (TOML or JSON)")
    _common(cv)
    cv.add_argument("-o", "--output", required=True, metavar="OUT.toml")
    cv.set_defaults(func=cmd_convert)
