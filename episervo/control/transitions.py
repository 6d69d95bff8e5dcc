"""The transition table of the controller's phase machine: every edge and its condition.

Each edge is a :class:`Transition` constant declared here, and a phase returns the constant
itself (``Outcome(Twist(), ARRIVED, reason)``), never its name: ``grep -rn ARRIVED`` finds
every phase that takes it. :data:`TABLE` lists them all, phases in run order and then the
machine's own (which any running phase can take); it is built once, at import.
docs/controller.md draws it (:func:`generated_doc_block`) and a test checks that the drawing,
the table and the phases agree.
"""

from __future__ import annotations

from dataclasses import dataclass

from .types import Phase


@dataclass(frozen=True)
class Transition:
    """One edge of the phase machine.

    name: what people and the docs call it. source, target: phases (source None: any running
    phase, a transition of the machine itself). when: its condition, for people
    (docs/controller.md draws the table from these). immediate: the target phase also steps
    on the frame of the transition (else that frame's command is zero).
    """

    name: str
    source: Phase | None
    target: Phase
    when: str
    immediate: bool = False


# ---------------------------------------------------------------- ALIGN
ALIGNED = Transition(
    "aligned",
    Phase.ALIGN,
    Phase.ROTATE,
    "abs(heading estimate of the full-circle scan) < align_tolerance_rad",
    immediate=True,
)

# ---------------------------------------------------------------- ROTATE
AUTO_EPIPOLAR = Transition(
    "auto-epipolar",
    Phase.ROTATE,
    Phase.DISAMBIGUATE,
    "no epipole chosen yet, and xi < xi_enter (radian laws: abs(heading) < "
    "heading_enter_rad) on enter_frames frames, or Psi at its noise floor "
    "(window mean not 10 % below the last) with xi <= xi_floor_max",
    immediate=True,
)
OUT_OF_BASIN = Transition(
    "out of the basin",
    Phase.ROTATE,
    Phase.ALIGN,
    "a radian law run without ALIGN (towards a route's key after a switch) would hand over "
    "where the full-circle scan puts the minimum of xi more than align_tolerance_rad away: "
    "a local minimum; ALIGN turns to the scan's minimum (once a run, else FAILED)",
)
RE_ALIGNED = Transition(
    "re-aligned",
    Phase.ROTATE,
    Phase.TRANSLATE,
    "as auto-epipolar, once an epipole has been chosen (after a re-rotation)",
    immediate=True,
)
XI_NOT_DECREASING = Transition(
    "xi not decreasing",
    Phase.ROTATE,
    Phase.FAILED,
    "rotated more than max_rotation_rad in this phase, or it would hand over "
    "at a local minimum of xi (xi > xi_floor_max; radian laws without ALIGN, on "
    "the first rotation: the full-circle scan puts the minimum beyond "
    "align_tolerance_rad)",
)

# ---------------------------------------------------------------- DISAMBIGUATE
EPIPOLE_CHOSEN = Transition(
    "epipole chosen",
    Phase.DISAMBIGUATE,
    Phase.TRANSLATE,
    "commanded travel >= probe_distance: keep the guess if phi fell, else flip it",
    immediate=True,
)

# ---------------------------------------------------------------- TRANSLATE
ARRIVED = Transition(
    "arrived",
    Phase.TRANSLATE,
    Phase.DONE,
    "the law proposes arrival (or stalls at the floor) and the arrival test "
    "passes: s_mean within its noise floor, the distance estimate consistent "
    "with zero and its bound within claim_distance_m, the heading estimate "
    "and its bound within theirs",
)
FINAL_HEADING_CHECK = Transition(
    "final heading check",
    Phase.TRANSLATE,
    Phase.ROTATE,
    "as arrived, the position passes but the heading does not, recheck_heading "
    "and fewer than final_rotations checks done",
)
STOPPED_SHORT = Transition(
    "stopped short",
    Phase.TRANSLATE,
    Phase.STALLED,
    "the law proposes arrival or stalls, and the arrival test fails (reason, "
    "residual px and distance estimate in the reason)",
)
DIVERGING = Transition(
    "diverging",
    Phase.TRANSLATE,
    Phase.FAILED,
    "the law sees no progress far from the floor",
)
HEADING_DRIFTED = Transition(
    "heading drifted",
    Phase.TRANSLATE,
    Phase.ROTATE,
    "recheck_heading and abs(heading) > heading_exit (xi > xi_exit for laws not "
    "in radians) on enter_frames frames, fewer than max_drift_rotations times",
)
HEADING_KEEPS_DRIFTING = Transition(
    "heading keeps drifting",
    Phase.TRANSLATE,
    Phase.FAILED,
    "as heading drifted, once max_drift_rotations re-rotations are spent",
)

# ---------------------------------------------------------------- the machine's own
STARVED = Transition(
    "starved",
    None,
    Phase.FAILED,
    "fewer than min_pairs usable pairs on starvation_frames consecutive frames "
    "(from any running phase)",
)
NON_FINITE_COMMAND = Transition(
    "non-finite command",
    None,
    Phase.FAILED,
    "a law produced a NaN or infinite command (from any running phase)",
)

#: transitions the machine itself takes, from whichever phase is running
MACHINE_TRANSITIONS: tuple[Transition, ...] = (STARVED, NON_FINITE_COMMAND)

#: every transition: the phases' in run order, then the machine's own
TABLE: tuple[Transition, ...] = (
    ALIGNED,
    AUTO_EPIPOLAR,
    OUT_OF_BASIN,
    RE_ALIGNED,
    XI_NOT_DECREASING,
    EPIPOLE_CHOSEN,
    ARRIVED,
    FINAL_HEADING_CHECK,
    STOPPED_SHORT,
    DIVERGING,
    HEADING_DRIFTED,
    HEADING_KEEPS_DRIFTING,
    *MACHINE_TRANSITIONS,
)

_IDS = frozenset(id(t) for t in TABLE)


def table() -> tuple[Transition, ...]:
    """Every transition, phases in run order, then the machine's own (:data:`TABLE`)."""
    return TABLE


def out_of(source: Phase) -> tuple[Transition, ...]:
    """The transitions a phase declares (source ``source``), in table order."""
    return tuple(t for t in TABLE if t.source is source)


def check_taken(source: Phase, t: Transition) -> Transition:
    """``t`` if it is a row of the table that can leave ``source`` (its own or the machine's),
    else KeyError naming both: a phase returned a transition the table does not hold."""
    if id(t) not in _IDS or (t.source is not None and t.source is not source):
        raise KeyError(f"no transition {t.name!r} out of {source.value}")
    return t


def mermaid() -> str:
    """The table as a mermaid state diagram (what docs/controller.md shows)."""
    lines = [
        "stateDiagram-v2",
        "    [*] --> ALIGN: default controller",
        "    [*] --> ROTATE: paper controller",
    ]
    for t in TABLE:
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
    for t in TABLE:
        src = "any running phase" if t.source is None else t.source.value
        rows.append(
            f"| {t.name} | {src} | {t.target.value} | {t.when}"
            f"{' (the target steps on the same frame)' if t.immediate else ''} |"
        )
    return "\n".join(rows)


def generated_doc_block() -> str:
    """What docs/controller.md holds between its transition-table markers."""
    return "```mermaid\n" + mermaid() + "\n```\n\n" + markdown_table()
