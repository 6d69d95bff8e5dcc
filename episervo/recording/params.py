"""The parameters every node ran with, in a recording (docs/parameters.md).

Each node publishes its parameters (an ``episervo.Params`` message on
``episervo/<robot>/<node>/params``) at its start and after each change; a recorder keeps
them as any other message, and at its close states the last ones of each node in a
metadata record (:data:`PARAMS_METADATA`), so ``episervo info`` reads them from the
summary alone. A file without a summary (a killed recorder) gives them from its messages.
"""

from __future__ import annotations

import json
from collections.abc import Iterable

from ..errors import MessageError
from ..messages import ParamsMsg

#: the MCAP metadata record of the parameters: node name -> JSON object of its values
PARAMS_METADATA = "episervo.params"


def latest_params(messages: Iterable[tuple[str, bytes]], first: bool = False) -> dict[str, dict]:
    """{node: {key: value}} from (schema, payload) pairs: each node's last Params message
    (``first``: its first, what it started with); a malformed one is passed over."""
    out: dict[str, dict] = {}
    for schema, data in messages:
        if schema != ParamsMsg.SCHEMA:
            continue
        try:
            m = ParamsMsg.decode(data)
            values = json.loads(m.values)
        except (MessageError, ValueError):
            continue
        if isinstance(values, dict) and m.ok is not False and not (first and m.node in out):
            out[m.node] = values
    return out


def to_metadata(params: dict[str, dict]) -> dict[str, str]:
    return {node: json.dumps(values) for node, values in sorted(params.items())}


def from_metadata(record: dict[str, str]) -> dict[str, dict]:
    out = {}
    for node, text in record.items():
        try:
            out[node] = json.loads(text)
        except ValueError:
            continue
    return out
