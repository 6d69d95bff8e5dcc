"""Parameters: each configuration field declared once, next to its dataclass, with its
meaning, unit, range, default and whether it may change while a node runs.

A configuration is a frozen dataclass whose fields are made with :func:`param` (a nested
configuration, e.g. ``limits``, is a field whose type is itself such a dataclass; its keys
are dotted: ``limits.v_max``). From that one declaration come:

- the check of a value (:func:`check_value`: type and range; one-line errors naming the
  key, what was expected and what came), which the dataclass runs in ``__post_init__``
  (:func:`check_fields`), and which a launch file, ``--set`` and ``episervo param set`` use;
- the reading of a value given as text (``--set alpha=400``, :func:`parse_value`);
- flat key/value views and changes (:func:`flat_values`, :func:`with_changes`);
- the reference table of docs/parameters.md (:func:`markdown_table`).

Pure Python (the core may use it): no I/O.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from .errors import ConfigError
from .suggest import did_you_mean

#: the key of a field's metadata that holds its :class:`Param`
PARAM = "episervo.param"
#: the key of a nested configuration's metadata that overrides its fields' ``live``
NESTED = "episervo.nested"
#: the reason a parameter that is not live gives, unless it says another
READ_AT_START = "is read at start"

_KINDS = {"bool": bool, "int": int, "float": float, "str": str}


@dataclass(frozen=True, kw_only=True)
class Param:
    """One parameter's declaration. doc: its meaning. unit: e.g. "m/s" ("" for none).
    gt/ge/lt/le: the range (a number must be > gt, >= ge, < lt, <= le). choices: the
    allowed values of a text parameter. live: it may change while the node runs (taken at
    the node's next frame); else ``why`` says when it is read."""

    doc: str
    unit: str = ""
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[str, ...] = ()
    live: bool = False
    why: str = READ_AT_START


def param(
    default: Any,
    doc: str,
    unit: str = "",
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[str, ...] = (),
    live: bool = False,
    why: str = READ_AT_START,
) -> Any:
    """A dataclass field that is a parameter (see :class:`Param`)."""
    p = Param(
        doc=doc, unit=unit, gt=gt, ge=ge, lt=lt, le=le, choices=tuple(choices), live=live, why=why
    )
    return dataclasses.field(default=default, metadata={PARAM: p})


def nested(cls: type, *, live: bool | None = None, why: str = READ_AT_START) -> Any:
    """A field holding a nested configuration (its default: ``cls()``). live False: none of
    its parameters may change while running here, whatever they declare (``why``)."""
    return dataclasses.field(default_factory=cls, metadata={NESTED: (live, why)})


@dataclass(frozen=True)
class Spec:
    """A parameter as a configuration class holds it: its dotted ``key``, its ``kind``
    (bool, int, float or str), its ``default`` and its declaration."""

    key: str
    kind: type
    default: Any
    param: Param

    @property
    def live(self) -> bool:
        return self.param.live

    def expected(self) -> str:
        """What a value must be, in words: "a number > 0 (m/s)"."""
        p = self.param
        if self.kind is bool:
            return "true or false"
        if self.kind is str:
            return "one of " + ", ".join(repr(c) for c in p.choices) if p.choices else "text"
        what = "a whole number" if self.kind is int else "a finite number"
        bounds = [
            f"{op} {_num(v)}"
            for op, v in ((">", p.gt), (">=", p.ge), ("<", p.lt), ("<=", p.le))
            if v is not None
        ]
        text = what + (" " + " and ".join(bounds) if bounds else "")
        return text + (f" ({p.unit})" if p.unit else "")

    def range_text(self) -> str:
        """The range for docs: "> 0", "[0, 1]", "one of ..."; "" when any value goes."""
        p = self.param
        if self.kind is str:
            return ", ".join(f"`{c}`" for c in p.choices)
        if self.kind is bool:
            return "true, false"
        lo = (f"> {_num(p.gt)}" if p.gt is not None else None) or (
            f">= {_num(p.ge)}" if p.ge is not None else None
        )
        hi = (f"< {_num(p.lt)}" if p.lt is not None else None) or (
            f"<= {_num(p.le)}" if p.le is not None else None
        )
        return " and ".join(t for t in (lo, hi) if t)


def _num(v: float) -> str:
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e15 else repr(v)


def _kind_of(f: dataclasses.Field) -> type:
    t = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
    if t not in _KINDS:
        raise TypeError(f"parameter {f.name}: type {t!r} is not one of {sorted(_KINDS)}")
    return _KINDS[t]


_SPECS: dict[type, dict[str, Spec]] = {}


def specs(cls: type) -> dict[str, Spec]:
    """Every parameter of configuration class ``cls`` by dotted key, in declaration order."""
    if cls not in _SPECS:
        out: dict[str, Spec] = {}
        for f in dataclasses.fields(cls):
            if PARAM in f.metadata:
                out[f.name] = Spec(f.name, _kind_of(f), f.default, f.metadata[PARAM])
            elif NESTED in f.metadata:
                live, why = f.metadata[NESTED]
                inner = f.default_factory
                for k, s in specs(inner).items():  # type: ignore[arg-type]
                    p = (
                        s.param
                        if live is None
                        else dataclasses.replace(s.param, live=live, why=why)
                    )
                    out[f"{f.name}.{k}"] = Spec(f"{f.name}.{k}", s.kind, s.default, p)
        _SPECS[cls] = out
    return _SPECS[cls]


def spec_of(cls: type, key: str, where: str = "", what: str = "parameter") -> Spec:
    """The parameter ``key`` of ``cls``; ConfigError naming close matches if it has none
    (``what``: the noun of the message, e.g. "controller key")."""
    found = specs(cls).get(key)
    if found is None:
        raise unknown_key(cls, key, where, what)
    return found


def unknown_key(cls: type, key: str, where: str = "", what: str = "parameter") -> ConfigError:
    hint = did_you_mean(key, specs(cls)) or "; docs/parameters.md lists them"
    return ConfigError(f"unknown {what} {key!r}{hint}", where or None)


def check_value(spec: Spec, value: Any, where: str = "", given: Any = None) -> Any:
    """``value`` as the parameter takes it (an int for a float becomes a float), or
    ConfigError: "<where><key>: expected <what>, got <value>" (``given``: the value as it
    was given, when that was text)."""
    k = spec.kind
    given = value if given is None else given

    def bad() -> ConfigError:
        got = _shown(given)
        return ConfigError(f"expected {spec.expected()}, got {got}", where or None, spec.key)

    if k is bool:
        if not isinstance(value, bool):
            raise bad()
        return value
    if k is str:
        if not isinstance(value, str) or (spec.param.choices and value not in spec.param.choices):
            raise bad()
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise bad()
    if k is int:
        if not isinstance(value, int):
            raise bad()
    else:
        try:
            value = float(value)
        except OverflowError:  # an integer beyond any float (JSON or TOML with 400 digits)
            raise bad() from None
        if not math.isfinite(value):
            raise bad()
    p = spec.param
    if (
        (p.gt is not None and not value > p.gt)
        or (p.ge is not None and not value >= p.ge)
        or (p.lt is not None and not value < p.lt)
        or (p.le is not None and not value <= p.le)
    ):
        raise bad()
    return value


def _shown(value: Any) -> str:
    """``value`` as an error message shows it: its repr, a huge integer by its size."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 64:
        digits = int(value.bit_length() * math.log10(2)) + 1  # one too many, or exact
        digits -= 10 ** (digits - 1) > abs(value)
        return f"an integer of {digits} digits"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


def parse_value(spec: Spec, text: Any, where: str = "") -> Any:
    """A value given as text (``--set``, ``param set``) read as the parameter's kind, then
    checked; a value that is already typed (a launch file's) is only checked."""
    if not isinstance(text, str) or spec.kind is str:
        return check_value(spec, text, where)
    t = text.strip()
    v: Any = t
    if spec.kind is bool:
        v = True if t.lower() in _TRUE else False if t.lower() in _FALSE else t
    elif spec.kind is int:
        try:
            v = int(t)
        except ValueError:
            pass
    else:
        try:
            v = float(t)
        except ValueError:
            pass
    return check_value(spec, v, where, text)


def text_of(value: Any) -> str:
    """The text :func:`parse_value` reads back to exactly ``value`` (floats by repr)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def check_fields(obj: Any) -> None:
    """Check (and coerce: int to float) every parameter field of ``obj``, a frozen
    configuration dataclass; for its ``__post_init__``."""
    for f in dataclasses.fields(obj):
        if PARAM in f.metadata:
            s = Spec(f.name, _kind_of(f), f.default, f.metadata[PARAM])
            v = check_value(s, getattr(obj, f.name))
            if v is not getattr(obj, f.name):
                object.__setattr__(obj, f.name, v)


def flat_values(obj: Any) -> dict[str, Any]:
    """Every parameter of ``obj`` by dotted key: {"alpha": 3.0, "limits.v_max": 0.8, ...}."""
    out: dict[str, Any] = {}
    for key in specs(type(obj)):
        v: Any = obj
        for part in key.split("."):
            v = getattr(v, part)
        out[key] = v
    return out


def checked_changes(
    cls: type, changes: dict[str, Any], where: str = "", what: str = "parameter"
) -> dict[str, Any]:
    """``changes`` (dotted key -> value, typed or text) with every key known and every value
    checked and read as its parameter takes it."""
    return {k: parse_value(spec_of(cls, k, where, what), v, where) for k, v in changes.items()}


def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """{"limits.v_max": 1} -> {"limits": {"v_max": 1}}."""
    out: dict[str, Any] = {}
    for key, v in flat.items():
        *head, last = key.split(".")
        d = out
        for h in head:
            d = d.setdefault(h, {})
        d[last] = v
    return out


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"limits": {"v_max": 1}} -> {"limits.v_max": 1} (a TOML table of dotted keys)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def with_changes(
    obj: Any, changes: dict[str, Any], where: str = "", what: str = "parameter"
) -> Any:
    """A copy of configuration ``obj`` with ``changes`` (dotted keys; checked, and the
    whole configuration checked again: its cross-field rules too)."""
    ch = checked_changes(type(obj), changes, where, what)

    def apply(o: Any, d: dict[str, Any]) -> Any:
        kw = {k: apply(getattr(o, k), v) if isinstance(v, dict) else v for k, v in d.items()}
        return dataclasses.replace(o, **kw)

    try:
        return apply(obj, nest(ch))
    except ConfigError as exc:
        if where and not exc.source:
            raise ConfigError(str(exc), where) from None
        raise


def markdown_table(cls: type, prefix: str = "") -> str:
    """The reference table of ``cls``'s parameters (keys shown as ``prefix`` + key)."""
    rows = ["| key | default | unit | range | live | meaning |", "|---|---|---|---|---|---|"]
    for s in specs(cls).values():
        live = "yes" if s.live else "no"
        doc = s.param.doc.replace("|", "\\|")
        rows.append(
            f"| `{prefix}{s.key}` | `{text_of(s.default)}` | {s.param.unit} | "
            f"{s.range_text()} | {live} | {doc} |"
        )
    return "\n".join(rows) + "\n"
