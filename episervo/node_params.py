"""Which configuration each node runs with, and docs/parameters.md made from them.

The table names the configuration class of every node that has parameters (the controller's
and the tracker's from the core and the vision layer, the base's safety rules and the camera
node's from the driver SDK), so it sits above them all; the runtime's
:class:`~episervo.runtime.params.ParamServer` serves whichever configuration a node declares
and never needs the table. The launcher (``[process.params]``, ``--set``), the simulation
(``simulate --set``) and ``episervo param`` read it here."""

from __future__ import annotations

from .control.config import ControllerConfig
from .drivers.camera import CameraConfig
from .drivers.safety import SafetyConfig
from .params import flat_values, markdown_table, text_of
from .tracking.tracker import TrackerConfig

#: the configuration class of each node that has parameters, by node (and role) name
NODE_PARAMS: dict[str, type] = {
    "controller": ControllerConfig,
    "tracker": TrackerConfig,
    "base": SafetyConfig,
    "camera": CameraConfig,
}


def config_class(name: str) -> type | None:
    """The configuration class of node (or role) ``name``; None for one without."""
    return NODE_PARAMS.get(name)


#: what each node's table of docs/parameters.md is about
NODE_TITLES = {
    "controller": "the epipolar controller (`episervo_services.controller`; in process: a "
    "scenario's `[controller]` table); over its `--controller default|paper` preset",
    "tracker": "the feature tracker (`episervo_services.tracker`; in process: a scenario's "
    "`[tracker]` table)",
    "base": "the base's safety rules (every base node of the driver SDK: "
    "`episervo_services.base` and a user's driver; in process the `[run]` table's `deadman_s`)",
    "camera": "the camera node (`episervo_services.camera` and a user's driver; in process the "
    "`[run]` table's `rate_hz`)",
}

DOC_HEAD = """# Parameters

<!-- generated from the configuration classes by `episervo param doc -o docs/parameters.md`;
do not edit (a test checks that this file is what the command writes) -->

Every parameter of the controller, the tracker, the base's safety rules and the camera is
declared once, beside its configuration class, with its meaning, unit, range, default and
whether it may change while the node runs (*live*). The same keys and checks apply
everywhere a parameter can be given:

- **a launch file**: a `[process.params]` table (docs/launch.md), e.g.

      [[process]]
      name = "controller"
      role = "controller"
      module = "episervo_services.controller"
      args = ["--controller", "paper"]
      [process.params]
      alpha = 300.0
      limits.v_max = 0.5

  checked against the process's role before anything starts, and given to the node as
  `--param KEY=VALUE` flags;
- **the launch command**: `episervo launch FILE --set controller.alpha=300 --set
  tracker.max_pairs=120` (the process's name, a dot, the key), over the file's table;
- **in process**: a scenario's `[controller]` and `[tracker]` tables, or `episervo simulate
  --set controller.alpha=300` (the same keys: a launch and an in-process run with the same
  values are the same run, bit for bit in lockstep);
- **a running node**, over Zenoh: `episervo param list NODE` (every parameter, its value and
  whether it is live), `episervo param get NODE KEY`, `episervo param set NODE KEY VALUE`. A
  live parameter (marked *yes* below) takes effect at the node's next frame; any other is
  refused with the reason (it is read at start: set it in the launch file). In a secure
  deployment only the operator may set (the router refuses anyone else's `param set`).

A value is checked for its type and range; an error names the key, what was expected and
what came. Nested keys are dotted (`limits.v_max`; in TOML `limits.v_max = 0.5` or a
`[process.params.limits]` table). Every node publishes its parameters on
`episervo/<robot>/<node>/params` at start and after each change, so a recording holds what
each node ran with (`episervo info` shows them), and writes them to its
`{run}/<node>.counters.json` at exit (`summary.json`: `final_status`).
"""


def markdown_reference() -> str:
    """docs/parameters.md: the text above, then one table per node."""
    parts = [DOC_HEAD]
    for name, title in NODE_TITLES.items():
        cls = config_class(name)
        parts.append(f"## `{name}`\n\n{title}: `{cls.__module__}.{cls.__name__}`.\n")
        if name == "controller":  # the defaults below are the default preset's
            base, paper = flat_values(cls.default()), flat_values(cls.paper())
            diff = ", ".join(f"`{k} = {text_of(v)}`" for k, v in paper.items() if v != base[k])
            parts.append(f"The defaults are the `default` preset's; `paper` starts from {diff}.\n")
        parts.append(markdown_table(cls))
    return "\n".join(parts)
