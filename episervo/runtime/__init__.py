"""The node runtime: every process of episervo is a :class:`Node` (see ``node.py``).

Application layer: the pure core (camera, geometry, control) never imports this package."""

from .counters import Counters, read_counters, write_counters
from .entry import EXIT_USAGE, install_signal_handlers, node_parser, run_node, setup_logging
from .keys import Keys
from .latched import Latched
from .lockstep import AnswerCache, Answers
from .node import Node
from .options import (
    DEFAULT_ROUTER,
    RUN_DIR_ENV,
    ZenohOptions,
    as_tool,
    add_zenoh_args,
    zenoh_config,
    zenoh_options,
)
from .publishers import Publisher
from .receivers import Latest
from .stage import Stage
from .timing import FrameTimes

__all__ = [
    "AnswerCache",
    "Answers",
    "as_tool",
    "Counters",
    "DEFAULT_ROUTER",
    "EXIT_USAGE",
    "FrameTimes",
    "Keys",
    "Latched",
    "Latest",
    "Node",
    "Publisher",
    "RUN_DIR_ENV",
    "Stage",
    "ZenohOptions",
    "add_zenoh_args",
    "install_signal_handlers",
    "node_parser",
    "read_counters",
    "run_node",
    "setup_logging",
    "write_counters",
    "zenoh_config",
    "zenoh_options",
]
