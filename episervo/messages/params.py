"""A node's parameters on the wire (docs/parameters.md)."""

from __future__ import annotations

from typing import Annotated

from .schema import Message, Stamp, meta, wire


@wire("episervo.Params", 1)
class ParamsMsg(Message, frozen=True, kw_only=True):
    """A node's parameters (docs/parameters.md): its answer on ``<node>/params``, also
    published there at its start and after each change, so a recording holds them. As the
    payload of a query on ``<node>/params/set``: the changes asked for (values typed, or as
    text); the answer then says whether they were taken, or why not."""

    stamp: Stamp
    node: Annotated[str, meta("the node's name")]
    values: Annotated[
        str, meta("JSON object: every parameter by key, with its value (a set: the changes)")
    ]
    live: Annotated[str | None, meta("JSON list: the keys that may change while the node runs")] = (
        None
    )
    ok: Annotated[bool | None, meta("the answer to a set: the changes were taken")] = None
    reason: Annotated[str | None, meta("the answer to a set: why they were not")] = None
    last_frame: Annotated[
        int | None,
        meta(
            "the answer to a set: the newest frame (seq) the node had processed when the "
            "changes took effect; the frames after it run with them"
        ),
    ] = None
