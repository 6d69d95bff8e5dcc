"""The base's e-stop latch on disk (episervo/drivers/latch.py): any reason fits, a release
that fails leaves "latched" behind, and a file made late holds the record being saved."""

import errno
import json
import os

import pytest


@pytest.mark.parametrize(
    "reason",
    ["é" * 1000, "\x00\x1f" * 2500, "😀" * 2000, "x" * 5000, "e-stop: " + "ü" * 700],
    ids=["latin", "control", "astral", "ascii", "mixed"],
)
def test_an_engage_with_any_reason_is_saved_its_reason_cut_to_fit(tmp_path, reason):
    from episervo.drivers.latch import Latch
    from episervo.drivers.state import RECORD_BYTES

    path = tmp_path / "r.latch"
    latch = Latch(path)
    assert latch.restore() == (False, "")
    assert latch.save(True, reason) is None, latch.error
    latch.close()
    again = Latch(path)
    engaged, saved = again.restore()
    again.close()
    assert engaged is True and reason.startswith(saved) and saved
    assert path.stat().st_size == RECORD_BYTES
    if saved != reason:  # cut as little as fits
        from episervo.drivers.state import fits

        assert not fits({"estop": True, "reason": reason[: len(saved) + 1]})


def test_a_release_that_fails_to_sync_leaves_latched_in_the_file(tmp_path, monkeypatch):
    """A failed fdatasync may leave "released" in the page cache (marked clean): the latched
    record is written back over it at once, so what the file reads is latched."""
    from episervo.drivers.latch import Latch

    path = tmp_path / "r.latch"
    latch = Latch(path)
    latch.restore()
    assert latch.save(True, "operator") is None

    def failing(fd):
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(os, "fdatasync", failing)
    assert latch.save(False, "") == "e-stop state cannot be saved: Input/output error"
    assert json.loads(path.read_bytes()) == {"estop": True, "reason": "operator"}
    latch.close()


def test_a_file_made_by_a_save_holds_that_record_from_the_start(tmp_path, monkeypatch):
    """When the latch file cannot be made at start (latched, cannot be saved) and a later
    engage makes it, the file is made holding the engage: a crash before any further write
    finds it latched, never "released"."""
    from episervo.drivers.latch import Latch
    from episervo.drivers.state import RecordFile

    blocked = tmp_path / "latch"
    blocked.write_text("")  # a file where the folder should be: the latch cannot be made
    latch = Latch(blocked / "r.latch")
    engaged, why = latch.restore()
    assert engaged and why.startswith("e-stop state cannot be saved: ")
    blocked.unlink()  # the folder can be made now

    def crash(self, record, sync):  # the base dies before its write
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(RecordFile, "write", crash)
    latch.save(True, "operator")
    latch.close()
    monkeypatch.undo()
    again = Latch(blocked / "r.latch")
    assert again.restore() == (True, "operator")
    again.close()
