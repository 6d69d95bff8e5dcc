"""Wire messages: round trips, JSON Schemas, and every kind of malformed payload."""

import inspect
import json
import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from episervo.camera import default_camera
from episervo.errors import MessageError
from episervo.messages import (
    ALL_MESSAGES,
    CalibrationMsg,
    ControllerStateMsg,
    ImageMsg,
    MatchesMsg,
    TwistMsg,
    decode_any,
)


def samples():
    img = (np.arange(640 * 640) % 251).astype(np.uint8).reshape(640, 640)
    return [
        TwistMsg(1.5, 7, 0.1, -0.2, 0.3),
        ImageMsg.from_array(img, 2.0, 9),
        CalibrationMsg.from_camera(default_camera(), 0.0, 1.0),
        MatchesMsg(
            stamp=3.0,
            seq=4,
            status="OK",
            reason="fine",
            ids=np.arange(5),
            desired_px=np.random.rand(5, 2) * 600,
            current_px=np.random.rand(5, 2) * 600,
            quality=np.ones(5, np.float32),
        ),
        ControllerStateMsg(
            stamp=1.0,
            seq=2,
            phase="ROTATE",
            reason="rotating",
            xi=math.nan,
            s=math.nan,
            n_pairs=12,
            vx=0,
            vy=0,
            omega=0.1,
        ),
    ]


@pytest.mark.parametrize("msg", samples(), ids=lambda m: m.SCHEMA)
def test_round_trip(msg):
    back = type(msg).decode(msg.encode())
    for f in msg.FIELDS:
        a, b = getattr(msg, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        elif isinstance(a, float) and math.isnan(a):
            assert math.isnan(b)
        else:
            assert a == b
    assert type(decode_any(msg.encode())) is type(msg)


@pytest.mark.parametrize("msg", samples(), ids=lambda m: m.SCHEMA)
def test_payload_is_the_documented_msgpack_map(msg):
    # what a driver in another language would build from docs/protocol.md, packed by the
    # reference msgpack library: schema, v, then the fields (arrays as little-endian bin)
    doc = {"schema": msg.SCHEMA, "v": msg.VERSION}
    for f in msg.FIELDS:
        v = getattr(msg, f.name)
        if v is not None:
            doc[f.name] = (
                np.asarray(v, np.dtype(f.dtype).newbyteorder("<")).tobytes()
                if f.kind == "array"
                else float(v)
                if f.kind == "float"
                else v
            )
    assert msg.encode() == msgpack.packb(doc, use_bin_type=True)


def test_calibration_round_trips_to_the_camera():
    cam = default_camera()
    assert CalibrationMsg.decode(CalibrationMsg.from_camera(cam).encode()).to_camera() == cam


def test_json_schemas_are_complete():
    for cls in ALL_MESSAGES:
        js = cls.json_schema()
        json.dumps(js)
        assert js["title"] == cls.SCHEMA
        assert set(js["properties"]) == {"schema", "v"} | {f.name for f in cls.FIELDS}


BAD = [
    (b"\xc1", "not msgpack"),
    (msgpack.packb([1, 2]), "expected a msgpack map"),
    (msgpack.packb({"schema": "episervo.Pose", "v": 1}), "schema is 'episervo.Pose'"),
    (msgpack.packb({"schema": "episervo.Twist", "v": 2}), "version 2"),
    (
        msgpack.packb(
            {"schema": "episervo.Twist", "v": 1, "stamp": 0.0, "seq": 1, "vx": 0.0, "vy": 0.0}
        ),
        "missing field 'omega'",
    ),
    (
        msgpack.packb(
            {
                "schema": "episervo.Twist",
                "v": 1,
                "stamp": 0.0,
                "seq": 1,
                "vx": "1",
                "vy": 0.0,
                "omega": 0.0,
            }
        ),
        "vx: expected float",
    ),
    (
        msgpack.packb(
            {
                "schema": "episervo.Twist",
                "v": 1,
                "stamp": 0.0,
                "seq": 1,
                "vx": float("nan"),
                "vy": 0.0,
                "omega": 0.0,
            }
        ),
        "vx: not finite",
    ),
]


@pytest.mark.parametrize("payload,why", BAD)
def test_malformed_twist_is_rejected_with_a_reason(payload, why):
    with pytest.raises(MessageError, match=why.replace("(", r"\(")):
        TwistMsg.decode(payload)


def test_bad_arrays_and_images():
    m = samples()[3]
    d = msgpack.unpackb(m.encode())
    d["current_px"] = d["current_px"][:-16]
    with pytest.raises(MessageError, match="rows"):
        MatchesMsg.decode(msgpack.packb(d))
    d["current_px"] = b"\x00" * 7
    with pytest.raises(MessageError, match="whole number"):
        MatchesMsg.decode(msgpack.packb(d))
    im = msgpack.unpackb(samples()[1].encode())
    im["data"] = im["data"][:-1]
    with pytest.raises(MessageError, match="expected 640 x 640"):
        ImageMsg.decode(msgpack.packb(im))
    with pytest.raises(MessageError, match="unknown schema"):
        decode_any(msgpack.packb({"schema": "x.Y", "v": 1}))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_never_escape_as_other_errors(data):
    for cls in ALL_MESSAGES:
        try:
            cls.decode(data)
        except MessageError:
            pass


@pytest.mark.parametrize("msg", samples(), ids=lambda m: m.SCHEMA)
def test_hostile_payloads_are_malformed_never_another_error(msg):
    """Nested 100 000 deep (a RecursionError inside msgspec), claiming 4 GB, a few MB of
    nils, truncated, random: each decoder says MessageError; a header peek gives a header
    (the header can be fine while the rest is not) or MessageError, never another error."""
    from episervo.messages import peek_header, peek_seq
    from hostile import hostile_payloads

    for name, data in hostile_payloads(msg.encode(), msg.SCHEMA, np.random.default_rng(3)):
        for decode in (type(msg).decode, decode_any):
            with pytest.raises(MessageError):
                decode(data)
        try:
            peek_header(data)
        except MessageError:
            pass
        peek_seq(data)  # None or a seq, nothing raised
    with pytest.raises(MessageError, match="nested too deep"):
        TwistMsg.decode(b"\x81\xa1a" * 100_000 + b"\xc0")


def test_protocol_doc_holds_the_generated_payload_reference():
    from pathlib import Path

    from episervo.cli.protocol_cmds import DOC_BEGIN, DOC_END
    from episervo.messages import markdown_reference

    doc = (Path(__file__).resolve().parents[1] / "docs" / "protocol.md").read_text()
    section = doc[doc.index(DOC_BEGIN) + len(DOC_BEGIN) : doc.index(DOC_END)]
    assert section.strip() == markdown_reference().strip(), "run `episervo schemas`"
    for cls in ALL_MESSAGES:
        assert f"`{cls.SCHEMA}` v{cls.VERSION}" in section, cls.SCHEMA
        for f in cls.FIELDS:
            assert f"`{f.name}`" in section, (cls.SCHEMA, f.name)
    on_disk = json.loads(
        (
            Path(__file__).resolve().parents[1] / "docs" / "schemas" / "episervo.Twist.json"
        ).read_text()
    )
    assert on_disk == TwistMsg.json_schema()


def test_wire_bytes_match_the_golden_files():
    """The bytes on the wire for every message are exactly as recorded (docs/protocol.md):
    an implementation change must not change them; a protocol change bumps a version."""
    from wire_samples import GOLDEN, golden_name, wire_samples

    samples_ = wire_samples()
    assert {type(m) for m in samples_} == set(ALL_MESSAGES)  # every message is covered
    for i, m in enumerate(samples_):
        golden = (GOLDEN / golden_name(i, m)).read_bytes()
        assert m.encode() == golden, golden_name(i, m)
        back = type(m).decode(golden)
        assert back.encode() == golden  # and they decode to the same


def test_a_message_of_more_than_five_fields_is_built_by_keyword():
    """Wide records are keyword-only (``kw_only=True``): ``OdometryMsg(t, i, 0, 0, ...)``
    cannot silently swap two fields. The narrow ones (Twist, Pose, Estop, Teach) stay
    positional. The wire is a map by field name, so neither changes a byte (golden files)."""
    for cls in ALL_MESSAGES:
        kinds = {p.kind for p in inspect.signature(cls).parameters.values()}
        wide = len(cls.FIELDS) > 5
        assert (kinds == {inspect.Parameter.KEYWORD_ONLY}) is wide, cls.__name__
    with pytest.raises(TypeError):
        ControllerStateMsg(1.0, 2, "ROTATE", "rotating", 0.0, 0.0, 12, 0.0, 0.0, 0.1)
