"""ROS 2 bag commands: ``export ros2`` (a branch of ``export``, :mod:`.recording_cmds`) and
``import ros2`` (:mod:`episervo.ros2.bag` and :mod:`episervo.ros2.bag_import` do the work)."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import ConfigError


def cmd_export_ros2(args) -> int:
    import shutil

    from ..recording.parts import recording_parts
    from ..ros2.bag import export_ros2

    out = Path(args.output)
    parts = recording_parts(args.file)
    if out.exists() and args.force:
        if not (out / "metadata.yaml").is_file():
            raise ConfigError("exists and is not a rosbag2 folder: not replaced", str(out))
        shutil.rmtree(out)
    r = export_ros2(parts, out)
    if args.msg_package:
        from ..ros2.msgdefs import write_package

        written = write_package(args.msg_package)
        print(f"wrote the episervo_msgs package ({len(written)} files) to {args.msg_package}/")
    skipped = sum(r["skipped"].values())
    print(
        f"wrote {out}/: {r['messages']} messages on {len(r['topics'])} topics"
        + (f", {skipped} left out (no known schema, or undecodable)" if skipped else "")
        + ("" if r["complete"] else f" (recording incomplete: {r['truncated']})")
    )
    return 0


def cmd_import(args) -> int:
    from ..ros2.bag_import import ImportOptions, import_ros2

    out = Path(args.output)
    if out.exists() and not args.force:
        raise ConfigError("exists; give another name, or --force to overwrite it", str(out))
    opts = ImportOptions(
        image_topic=args.image_topic,
        calibration=args.calibration,
        desired=args.desired,
        desired_topic=args.desired_topic,
        cmd_topic=args.cmd_topic,
        odom_topic=args.odom_topic,
        ground_truth_topic=args.ground_truth_topic,
        robot=args.robot,
    )
    tmp = out.with_name(out.name + ".old")
    if out.exists():  # --force: the old file stays until the new one is whole
        out.replace(tmp)
    try:
        r = import_ros2(args.bag, out, opts)
    except BaseException:
        if tmp.exists():
            tmp.replace(out)
        raise
    tmp.unlink(missing_ok=True)
    c = r["counts"]
    print(
        f"wrote {out}: {c['image']} images, {c['desired']} desired, {c['cmd']} commands, "
        f"{c['odom']} odometry, {c['truth']} true poses, {c['episervo']} more episervo "
        f"messages (robot {r['robot']})"
        + (f", {c['undecodable']} undecodable left out" if c["undecodable"] else "")
    )
    for note in r["notes"]:
        print(f"note: {note}", file=sys.stderr)
    return 0


def register(sub) -> None:
    im = sub.add_parser(
        "import",
        help="a ROS 2 bag of a panoramic camera as a recording that rerun and report read",
    )
    im.add_argument("format", choices=("ros2",))
    im.add_argument("bag", metavar="BAG_DIR", help="the rosbag2 folder (metadata.yaml)")
    im.add_argument("output", metavar="OUT.mcap")
    im.add_argument(
        "--image-topic",
        required=True,
        metavar="T",
        help="the camera's sensor_msgs/Image or CompressedImage topic",
    )
    im.add_argument(
        "--calibration",
        metavar="FILE",
        help="the camera's calibration file (default: the bag's episervo_msgs/Calibration)",
    )
    im.add_argument("--desired", metavar="IMAGE", help="the desired image, an image file")
    for flag, what, suffix in (
        ("--desired-topic", "the desired image's Image topic", "tracker/desired"),
        ("--cmd-topic", "the commands' Twist or TwistStamped topic", "cmd_vel"),
        ("--odom-topic", "the odometry's nav_msgs/Odometry topic", "odom"),
        ("--ground-truth-topic", "the true pose's nav_msgs/Odometry topic", "ground_truth"),
    ):
        im.add_argument(
            flag,
            metavar="T",
            help=f"{what} (default: the one topic ending in {suffix}; '' for none)",
        )
    im.add_argument(
        "--robot", metavar="NAME", help="the recording's robot name (default: the bag's, or robot)"
    )
    im.add_argument("--force", action="store_true", help="overwrite OUT.mcap")
    im.set_defaults(func=cmd_import)
