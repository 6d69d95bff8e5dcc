"""Hostile payloads for the message boundary: deeply nested, huge, truncated msgpack and
random bytes (the unit test of episervo.messages and the multi-process fuzz test use them)."""

from __future__ import annotations

import struct

import msgspec
import numpy as np

_ENC = msgspec.msgpack.Encoder()


def nested_map(depth: int) -> bytes:
    """A msgpack map ``{"a": {"a": ... nil}}`` ``depth`` deep (3 bytes a level)."""
    return b"\x81\xa1a" * depth + b"\xc0"


def nested_array(depth: int) -> bytes:
    """``[[[...nil]]]`` ``depth`` deep (1 byte a level)."""
    return b"\x91" * depth + b"\xc0"


def with_header(schema: str, **raw: bytes) -> bytes:
    """A map with a valid ``schema`` and ``v`` and the given fields as raw msgpack values."""
    items = [(b"schema", _ENC.encode(schema)), (b"v", _ENC.encode(1))]
    items += [(k.encode(), v) for k, v in raw.items()]
    out = bytes([0x80 | len(items)])
    for k, v in items:
        out += _ENC.encode(k.decode()) + v
    return out


def hostile_payloads(valid: bytes, schema: str, rng: np.random.Generator, n_random: int = 8):
    """(name, payload) pairs none of which is a valid message: ``valid`` is one good payload
    of the key's message (truncated, it must be refused too), ``schema`` its schema name. The
    huge ones stay within a few MB."""
    deep = 100_000  # the 300 KB map nested 100 000 deep
    out = [
        ("nested map 100000 deep", nested_map(deep)),
        ("nested array 100000 deep", nested_array(deep)),
        ("nested under schema", b"\x81" + _ENC.encode("schema") + nested_array(deep)),
        ("nested in an unknown field", with_header(schema, zzz=nested_map(deep))),
        ("nested in the stamp", with_header(schema, stamp=nested_array(deep))),
        ("array claiming 2^32-1 items", b"\xdd\xff\xff\xff\xff"),
        ("map claiming 2^32-1 pairs", b"\xdf\xff\xff\xff\xff"),
        ("bin claiming 4 GB", b"\xc6\xff\xff\xff\xff"),
        ("3 MB of nils", b"\xdd" + struct.pack(">I", 3_000_000) + b"\xc0" * 3_000_000),
        ("2 MB string schema", with_header("x" * 2_000_000)),
        ("truncated by one byte", valid[:-1]),
        ("truncated to half", valid[: len(valid) // 2]),
        ("empty", b""),
    ]
    for i in range(n_random):
        size = int(rng.integers(1, 4096))
        out.append((f"random {size} bytes #{i}", rng.bytes(size)))
    return out
