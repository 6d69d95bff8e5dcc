"""The recording package's named layouts: reads yield RecordedMessage records (named fields,
still a 5-tuple), and the footer is read by mcap's own Footer record, as mcap reads it."""

from mcap.records import Footer
from mcap.stream_reader import StreamReader

from episervo.recording import RecordedMessage, read_recording, recording_info
from episervo.recording.summary import TAIL_SIZE, footer_of, summary_intact
from test_recording import write_session


def test_reads_yield_named_records_that_still_unpack(tmp_path):
    p = tmp_path / "s.mcap"
    write_session(p, n=3)
    msgs = read_recording(p).messages
    m = msgs[1]
    assert isinstance(m, RecordedMessage)
    assert (m.key, m.schema) == ("episervo/t/camera/image", "episervo.Image")
    assert m.log_time_ns == 1_000_000_001 and m.publish_time_ns == 0  # stamp 0.0 s
    key, schema, t_log, t_pub, data = m
    assert (key, schema, t_log, t_pub, data) == tuple(m) and data == m.payload
    assert [x.log_time_ns for x in msgs] == sorted(x.log_time_ns for x in msgs)


def test_the_footer_is_read_by_name_as_mcaps_stream_reader_reads_it(tmp_path):
    p = tmp_path / "s.mcap"
    write_session(p, n=3)
    raw = p.read_bytes()
    with open(p, "rb") as f:
        theirs = list(StreamReader(f).records)[-1]
    assert isinstance(theirs, Footer) and theirs.summary_crc != 0
    assert footer_of(raw[-TAIL_SIZE:]) == theirs
    with open(p, "rb") as f:
        assert summary_intact(f, len(raw))
    # a summary byte changed: the CRC no longer matches, and info reads every chunk instead
    bad = bytearray(raw)
    bad[theirs.summary_start + 12] ^= 0xFF
    (tmp_path / "bad.mcap").write_bytes(bytes(bad))
    with open(tmp_path / "bad.mcap", "rb") as f:
        assert not summary_intact(f, len(bad))
    assert recording_info(tmp_path / "bad.mcap")["verified"]
    # not a footer and the magic: no footer
    assert footer_of(raw[-TAIL_SIZE - 1 : -1]) is None
    assert footer_of(raw[-TAIL_SIZE + 1 :]) is None
