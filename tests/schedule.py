"""The order the test files run in: the longest first.

`make test` runs each file on one of its workers (pytest-xdist ``--dist loadfile``), and a
worker takes the next file when it is nearly done with its own. Were a long file last, one
worker would run it alone at the end while the others stood idle (xdist's own order, by the
number of tests in a file, puts the few long multi-process tests last). So the files that
take the most time run first, in the order below (worker-seconds of a run of the whole
suite, measured); every other file follows in its collection order. A file renamed or gone
only loses its place."""

from __future__ import annotations

#: the longest files, longest first (worker-seconds on the 2-core machine, idle: session 20's
#: last fresh-clone run; test_route_node with session 21's join and recovery tests)
LONGEST_FIRST = (
    "test_services.py",  # 189
    "test_route_node.py",  # 110
    "test_two_hosts.py",  # 86
    "test_render_track.py",  # 81
    "test_ros2_robot.py",  # 71
    "test_daily_loop.py",  # 63
    "test_fleet.py",  # 46
    "test_errors.py",  # 39
    "test_deploy.py",  # 35
    "test_params.py",  # 31
    "test_route_teach.py",  # 25
    "test_controller_machine.py",  # 24
    "test_drivers.py",  # 24
    "test_recording.py",  # 18
    "test_realism.py",  # 15
    "test_viewer.py",  # 15
    "test_cluster.py",  # 15
    "test_launch.py",  # 15
    "test_capture.py",  # 15
    "test_full_disk.py",  # 14
    "test_cli.py",  # 13
    "test_teleop.py",  # 8
)


def pytest_collection_modifyitems(session, config, items) -> None:
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    last = len(LONGEST_FIRST)
    # stable: the tests of one file keep their order, the unnamed files theirs
    items.sort(key=lambda item: rank.get(item.path.name, last))
