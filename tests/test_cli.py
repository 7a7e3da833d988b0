"""The command line: bad input is one line on stderr with exit 2; a run writes its outputs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hs_robot.cli import main


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--dominance", "1.5,0.5"], "[0, 1]"),
        (["--dominance", "nan,0.5"], "[0, 1]"),
        (["--dominance", "abc"], "not a number"),
        (["--scale", "0,1"], "(0, 10]"),
        (["--scale", "-1"], "(0, 10]"),
        (["--controllers", "jt,foo"], "valid: ccd, dls, fuzzy, jt"),
        (["--separation", "2.0"], "reaches sum to"),
        (["--backend", "nope"], "valid: dynamixel, mock, mujoco"),
        (["--shakes", "0"], "[1, 50]"),
        (["--rate", "5000"], "[1, 1000]"),
        (["--video", "x.mp4"], "mock"),
    ],
)
def test_bad_input_is_one_line_exit_2(args: list[str], needle: str, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    """Each bad value is named with its valid range on one stderr line, exit status 2, and no
    report is written (nothing ran)."""
    report = tmp_path / "r.json"
    code = main(["handshake", *args, "--report", str(report)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert needle in err and "Traceback" not in err
    assert not report.exists()


def test_handshake_command_writes_outputs(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    """`hs-robot handshake` prints a summary and writes report, recording and plot."""
    code = main(["handshake", "--shakes", "1", "--report", str(tmp_path / "r.json"),
                 "--record", str(tmp_path / "r.npz"), "--plot", str(tmp_path / "r.png")])
    out = capsys.readouterr().out
    assert code == 0
    assert "outcome shook" in out and "complete" in out
    assert json.loads((tmp_path / "r.json").read_text())["outcome"] == "shook"
    assert (tmp_path / "r.npz").exists() and (tmp_path / "r.png").exists()


def test_fault_exits_1_after_writing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A run ending in a fault exits 1, with the report still written."""
    from hs_robot.cli import handshake as cli_handshake

    orig = cli_handshake.settings_from_args

    def with_fault(args):  # type: ignore[no-untyped-def]
        s = orig(args)
        from dataclasses import replace

        return replace(s, backend_options={"fault_at": 0.5})

    monkeypatch.setattr(cli_handshake, "settings_from_args", with_fault)
    code = main(["handshake", "--report", str(tmp_path / "r.json")])
    assert code == 1
    assert json.loads((tmp_path / "r.json").read_text())["outcome"] == "aborted"
