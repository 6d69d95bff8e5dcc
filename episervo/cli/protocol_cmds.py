"""Protocol commands: schemas."""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import ConfigError

DOC_BEGIN = (
    "<!-- payload reference: generated from episervo/messages/ by `episervo schemas`; "
    "do not edit -->\n"
)
DOC_END = "<!-- end of payload reference -->\n"


def cmd_schemas(args) -> int:
    from ..messages import ALL_MESSAGES, markdown_reference

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for cls in ALL_MESSAGES:
        (out / f"{cls.SCHEMA}.json").write_text(json.dumps(cls.json_schema(), indent=2) + "\n")
    print(f"wrote {len(ALL_MESSAGES)} JSON Schemas to {out}/")
    if args.doc:
        doc = Path(args.doc)
        text = doc.read_text()
        try:
            a = text.index(DOC_BEGIN) + len(DOC_BEGIN)
            b = text.index(DOC_END)
        except ValueError:
            raise ConfigError(
                f"{doc}: no payload reference markers ({DOC_BEGIN.strip()!r} "
                f"... {DOC_END.strip()!r})"
            ) from None
        doc.write_text(text[:a] + "\n" + markdown_reference() + "\n" + text[b:])
        print(f"updated the payload reference in {doc}")
    return 0


def register(sub) -> None:
    sc_ = sub.add_parser("schemas", help="write the JSON Schema of every wire message")
    sc_.add_argument("--out", default="docs/schemas", metavar="DIR")
    sc_.add_argument(
        "--doc",
        default="docs/protocol.md",
        metavar="FILE",
        help="markdown file whose payload reference to regenerate ('' = none)",
    )
    sc_.set_defaults(func=cmd_schemas)
