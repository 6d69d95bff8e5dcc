"""The transition table of the controller's phase machine: every edge and its condition.

The table is the union of each phase's declared transitions and the machine's own, which any
running phase can take. docs/controller.md draws it (``episervo.control.transitions.mermaid``)
and a test checks that the drawing and this table agree.
"""

from __future__ import annotations

from .phases import Transition, handler_classes
from .types import Phase

#: transitions the machine itself takes, from whichever phase is running
MACHINE_TRANSITIONS = (
    Transition(
        "starved",
        None,
        Phase.FAILED,
        "fewer than min_pairs usable pairs on starvation_frames consecutive frames "
        "(from any running phase)",
    ),
    Transition(
        "non-finite command",
        None,
        Phase.FAILED,
        "a law produced a NaN or infinite command (from any running phase)",
    ),
)


def table() -> tuple[Transition, ...]:
    """Every transition, phases in run order, then the machine's own."""
    classes = handler_classes()
    order = [p for p in Phase if p in classes]
    return tuple(t for p in order for t in classes[p].transitions) + MACHINE_TRANSITIONS


def lookup(source: Phase, name: str) -> Transition:
    """The transition ``name`` out of ``source`` (KeyError naming both if there is none)."""
    for t in table():
        if t.name == name and (t.source is source or t.source is None):
            return t
    raise KeyError(f"no transition {name!r} out of {source.value}")


def mermaid() -> str:
    """The table as a mermaid state diagram (what docs/controller.md shows)."""
    lines = [
        "stateDiagram-v2",
        "    [*] --> ALIGN: default controller",
        "    [*] --> ROTATE: paper controller",
    ]
    for t in table():
        if t.source is None:
            lines.append(f"    running --> {t.target.value}: {t.name}")
        else:
            lines.append(f"    {t.source.value} --> {t.target.value}: {t.name}")
    for p in Phase:
        if p.terminal:
            lines.append(f"    {p.value} --> [*]")
    return "\n".join(lines)


def markdown_table() -> str:
    """The table as markdown rows: transition, from, to, condition (docs/controller.md)."""
    rows = ["| transition | from | to | when |", "|---|---|---|---|"]
    for t in table():
        src = "any running phase" if t.source is None else t.source.value
        rows.append(
            f"| {t.name} | {src} | {t.target.value} | {t.when}"
            f"{' (the target steps on the same frame)' if t.immediate else ''} |"
        )
    return "\n".join(rows)


def generated_doc_block() -> str:
    """What docs/controller.md holds between its transition-table markers."""
    return "```mermaid\n" + mermaid() + "\n```\n\n" + markdown_table()
