"""A recording's integrity as the tools state it: ``info --verify``'s exit status."""

import json

from episervo.cli.main import main
from test_recording import write_session


def test_info_verify_exits_1_on_a_truncated_file_and_0_on_an_intact_one(tmp_path, capsys):
    good = tmp_path / "good.mcap"
    write_session(good, n=200)
    cut = tmp_path / "cut.mcap"
    data = good.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    assert main(["info", "--verify", str(good)]) == 0
    assert "every chunk's CRC checks" in capsys.readouterr().out
    assert main(["info", "--verify", str(cut)]) == 1
    out = capsys.readouterr().out
    assert "INCOMPLETE" in out and "verify: INCOMPLETE" in out
    assert main(["info", "--verify", "--json", str(cut)]) == 1
    assert json.loads(capsys.readouterr().out)["complete"] is False
    # without --verify, info describes what it can and succeeds (the file is readable)
    assert main(["info", str(cut)]) == 0
    capsys.readouterr()
    assert main(["info", "--verify", str(tmp_path / "missing.mcap")]) == 1
    assert "cannot open" in capsys.readouterr().err
