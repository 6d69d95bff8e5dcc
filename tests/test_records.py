"""Wide records are built by keyword: every dataclass, msgspec Struct and NamedTuple of more
than five fields in episervo/, sim/ and services/ is keyword-only, and no call anywhere passes
more than three positional arguments to one.

Checked on the source (AST), so a record that no test builds is held to it too. Fields are the
annotated class-level names (``ClassVar`` excluded), counted with those of the record's bases
found in the same scan; a record is keyword-only when it and every base that declares fields
are (``@dataclass(kw_only=True)``, ``class M(msgspec.Struct, kw_only=True)``, or every field
after a ``KW_ONLY`` marker)."""

import ast
import functools
from dataclasses import dataclass
from pathlib import Path

import pytest

PROJECT = Path(__file__).resolve().parents[1]
RECORD_DIRS = ("episervo", "sim", "services")
CALL_DIRS = RECORD_DIRS + ("tests", "benchmarks", "deploy")
WIDE = 5  # a record of more fields than this is built by keyword
MAX_POSITIONAL = 3

# wide NamedTuples that must stay tuples ("path:Class": the reason). None today: the one
# NamedTuple, recording/reader.py's RecordedMessage, has five fields (key, schema,
# log_time_ns, publish_time_ns, payload) and stays a tuple because callers unpack a read as
# one; a sixth field would need it listed here, with the reason, or made a dataclass.
TUPLES: dict[str, str] = {}


@dataclass(frozen=True, kw_only=True)
class Record:
    where: str  # "path:Class"
    kind: str  # "dataclass", "struct" or "namedtuple"
    line: int
    bases: tuple[str, ...]
    fields: tuple[str, ...]  # its own annotated fields
    kw_only: bool  # its own fields are keyword-only


def _name(node: ast.expr) -> str:
    """``a.b.C`` -> ``C``; ``C`` -> ``C``; anything else -> ``""``."""
    if isinstance(node, ast.Attribute):
        return node.attr
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Call):
        return _name(node.func)
    if isinstance(node, ast.Subscript):
        return _name(node.value)
    return ""


def _true(keywords: list[ast.keyword], name: str) -> bool:
    return any(
        k.arg == name and isinstance(k.value, ast.Constant) and k.value.value is True
        for k in keywords
    )


def _own_fields(cls: ast.ClassDef) -> tuple[tuple[str, ...], bool]:
    """The class's annotated fields, and whether a ``KW_ONLY`` marker makes all of them
    keyword-only (it comes before every other field)."""
    fields, marker_at = [], None
    for stmt in cls.body:
        if not (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)):
            continue
        ann = _name(stmt.annotation)
        if ann == "ClassVar":
            continue
        if ann == "KW_ONLY":
            marker_at = len(fields)
            continue
        fields.append(stmt.target.id)
    return tuple(fields), marker_at == 0


@functools.cache
def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text())


def _files(dirs: tuple[str, ...]) -> list[Path]:
    return [f for d in dirs for f in sorted((PROJECT / d).rglob("*.py"))]


def _classes(tree: ast.Module):
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            yield node


def scan() -> dict[str, Record]:
    """Every record class in RECORD_DIRS, by ``path:Class``. Struct subclasses are found
    through bases of any module (resolved by class name), so the scan runs to a fixed point."""
    classes = []
    for f in _files(RECORD_DIRS):
        classes += [(str(f.relative_to(PROJECT)), c) for c in _classes(_tree(f))]
    records: dict[str, Record] = {}
    struct_names = {"Struct"}
    grew = True
    while grew:
        grew = False
        for rel, c in classes:
            where = f"{rel}:{c.name}"
            if where in records:
                continue
            bases = tuple(_name(b) for b in c.bases)
            deco = [d for d in c.decorator_list if _name(d) == "dataclass"]
            fields, marker = _own_fields(c)
            if deco:
                d = deco[0]
                kw = isinstance(d, ast.Call) and _true(d.keywords, "kw_only")
                rec = Record(
                    where=where,
                    kind="dataclass",
                    line=c.lineno,
                    bases=bases,
                    fields=fields,
                    kw_only=kw or marker,
                )
            elif any(b in struct_names for b in bases):
                struct_names.add(c.name)
                rec = Record(
                    where=where,
                    kind="struct",
                    line=c.lineno,
                    bases=bases,
                    fields=fields,
                    kw_only=_true(c.keywords, "kw_only") or marker,
                )
            elif "NamedTuple" in bases:
                rec = Record(
                    where=where,
                    kind="namedtuple",
                    line=c.lineno,
                    bases=bases,
                    fields=fields,
                    kw_only=False,
                )
            else:
                continue
            records[where] = rec
            grew = True
    return records


def _lineage(rec: Record, by_name: dict[str, list[Record]]) -> list[Record]:
    """The record and its record bases (by class name), nearest first."""
    out, todo = [], [rec]
    while todo:
        r = todo.pop(0)
        if r in out:
            continue
        out.append(r)
        for b in r.bases:
            todo += by_name.get(b, [])
    return out


@functools.cache
def wide_records() -> dict[str, tuple[Record, list[Record]]]:
    """The records of more than WIDE fields, by ``path:Class``: each with its lineage."""
    records = scan()
    by_name: dict[str, list[Record]] = {}
    for r in records.values():
        by_name.setdefault(r.where.split(":")[1], []).append(r)
    out = {}
    for where, r in records.items():
        line = _lineage(r, by_name)
        if len({f for x in line for f in x.fields}) > WIDE:
            out[where] = (r, line)
    return out


def test_every_wide_record_is_keyword_only():
    bad = []
    for where, (rec, line) in sorted(wide_records().items()):
        if rec.kind == "namedtuple":
            if where not in TUPLES:
                bad.append(f"{where}: a NamedTuple (a frozen kw_only dataclass, or in TUPLES)")
            continue
        loose = [x.where for x in line if x.fields and not x.kw_only]
        if loose:
            bad.append(f"{where}:{rec.line}: not keyword-only in {loose}")
    assert not bad, "\n".join(bad)


def test_the_tuple_exceptions_are_still_wide_named_tuples():
    wide = wide_records()
    stale = [w for w in TUPLES if w not in wide or wide[w][0].kind != "namedtuple"]
    assert not stale, stale


def _positional(call: ast.Call) -> bool:
    """More than MAX_POSITIONAL positional arguments, or any ``*args``."""
    starred = any(isinstance(a, ast.Starred) for a in call.args)
    return starred or len(call.args) > MAX_POSITIONAL


def _refused(tree: ast.Module) -> set[int]:
    """The ids of the calls inside a ``with pytest.raises(...)`` block: a test showing that
    positional construction is refused builds one by position on purpose."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.With) and any(
            _name(i.context_expr) == "raises" for i in node.items
        ):
            out |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return out


def test_no_wide_record_is_built_by_position():
    """A call to a wide record's class name (``Name(...)`` or ``mod.Name(...)``) passes at
    most three positional arguments, and never ``*args``: a simple name match, so a class of
    another module with the same name is held to it too."""
    names = {where.split(":")[1] for where in wide_records()} - {w.split(":")[1] for w in TUPLES}
    bad = []
    for f in _files(CALL_DIRS):
        tree = _tree(f)
        refused = _refused(tree)
        for node in ast.walk(tree):
            if not (isinstance(node, ast.Call) and _name(node.func) in names):
                continue
            if isinstance(node.func, (ast.Call, ast.Subscript)) or id(node) in refused:
                continue
            if _positional(node):
                rel = f.relative_to(PROJECT)
                bad.append(f"{rel}:{node.lineno}: {_name(node.func)} {len(node.args)} args")
    assert not bad, "\n".join(bad)


def test_no_wide_record_builds_itself_by_position():
    """Inside a wide record's own class, ``cls(...)`` and ``type(self)(...)`` (an alternate
    constructor) are held to the same rule."""
    wide = wide_records()
    bad = []
    for rel in sorted({w.split(":")[0] for w in wide}):
        for c in _classes(_tree(PROJECT / rel)):
            if f"{rel}:{c.name}" not in wide or f"{rel}:{c.name}" in TUPLES:
                continue
            for node in ast.walk(c):
                if not isinstance(node, ast.Call):
                    continue
                own = (isinstance(node.func, ast.Name) and node.func.id == "cls") or (
                    isinstance(node.func, ast.Call) and _name(node.func) == "type"
                )
                if own and _positional(node):
                    bad.append(f"{rel}:{node.lineno}: {c.name} {len(node.args)} args")
    assert not bad, "\n".join(bad)


def test_the_checks_catch_a_wide_record_built_by_position(tmp_path, monkeypatch):
    """On a tree of one module: a wide dataclass, a Struct subclass of a kw_only base that
    adds fields without it, a wide NamedTuple and a positional build are each found; the
    same build inside ``pytest.raises`` and a narrow record are not."""
    (tmp_path / "episervo").mkdir()
    (tmp_path / "episervo" / "m.py").write_text(
        "import msgspec, typing\n"
        "from dataclasses import dataclass\n"
        "@dataclass(frozen=True)\n"
        "class Wide:\n    a: int\n    b: int\n    c: int\n    d: int\n    e: int\n    f: int\n"
        "    k: typing.ClassVar[int] = 0\n"
        "@dataclass\n"
        "class Narrow:\n    a: int\n    b: int\n    c: int\n    d: int\n    e: int\n"
        "class Base(msgspec.Struct, kw_only=True):\n    a: int\n    b: int\n    c: int\n"
        "class Child(Base):\n    d: int\n    e: int\n    f: int\n"
        "class Tup(typing.NamedTuple):\n    a: int\n    b: int\n    c: int\n    d: int\n"
        "    e: int\n    f: int\n"
        "w = Wide(1, 2, 3, 4, 5, 6)\n"
        "n = Narrow(1, 2, 3, 4, 5)\n"
        "with pytest.raises(TypeError):\n    Wide(1, 2, 3, 4, 5, 6)\n"
    )
    monkeypatch.setattr(__import__(__name__), "PROJECT", tmp_path)
    wide_records.cache_clear()
    try:
        assert set(wide_records()) == {f"episervo/m.py:{c}" for c in ("Wide", "Child", "Tup")}
        with pytest.raises(AssertionError) as kw:
            test_every_wide_record_is_keyword_only()
        for c in ("Wide", "Child", "Tup"):
            assert f"episervo/m.py:{c}" in str(kw.value), c
        assert "'episervo/m.py:Base'" not in str(kw.value)  # keyword-only itself
        with pytest.raises(AssertionError) as pos:
            test_no_wide_record_is_built_by_position()
        assert "episervo/m.py:34: Wide 6 args" in str(pos.value)
        assert "m.py:37" not in str(pos.value) and "Narrow" not in str(pos.value)
    finally:
        wide_records.cache_clear()
