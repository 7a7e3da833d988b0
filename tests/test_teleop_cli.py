"""``hs-robot teleop`` on the command line: outputs, exit codes, flag errors, the progress line,
and a real pose stream over 127.0.0.1 (bounded: a few hundred datagrams, runs of 1-2 s; the
checks do not depend on how the scheduler paces the frames)."""

from __future__ import annotations

import io
import json
import socket
import threading
import time
from pathlib import Path

import pytest

from hs_robot.cli import main
from hs_robot.cli.teleop import ProgressLine
from hs_robot.recording import load_recording
from hs_robot.teleop.keyfile import write_key_file
from hs_robot.teleop.sender import PoseSender
from hs_robot.teleop.source import TeleopStatus


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_bound(port: int, timeout: float = 20.0) -> None:
    """Wait (bounded) until a UDP socket is bound to ``port`` (read from /proc/net/udp, so the
    check never takes the port itself)."""
    needle = f":{port:04X} "
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        table = Path("/proc/net/udp").read_text()
        if any(line.split()[1].endswith(needle.strip()) for line in table.splitlines()[1:]):
            return
        time.sleep(0.01)
    raise AssertionError(f"nothing listened on port {port}")


def test_synthetic_run_writes_report_and_recording(tmp_path: Path) -> None:
    """A 1 s synthetic pose run exits 0 and writes a complete report and a recording."""
    report, record = tmp_path / "t.json", tmp_path / "t.npz"
    code = main(["teleop", "--source", "synthetic:circle", "--duration", "1", "--quiet",
                 "--report", str(report), "--record", str(record)])
    assert code == 0
    r = json.loads(report.read_text())
    assert r["schema"] == "hs_robot.teleop/1" and r["outcome"] == "completed"
    assert r["rate_hz"]["asked"] == 100.0 and r["realtime"] is True
    assert len(load_recording(record)["t"]) == r["frames"] == 100


@pytest.mark.parametrize(("args", "needle"), [
    (["--source", "bogus"], "source"),
    (["--source", "synthetic"], "synthetic needs"),
    (["--source", "synthetic:circle", "--stop-after", "0.05"], "--hold-after"),
    (["--source", "synthetic:circle", "--rate", "5000"], "--rate"),
    (["--source", "synthetic:circle", "--max-gap", "-1"], "--max-gap"),
    (["--source", "synthetic:circle", "--key", "k"], "--key"),
    (["--source", "leader"], "--leader-config"),
    (["--source", "pose", "--listen", "udp://0.0.0.0:0"], "--key"),
    (["--source", "pose", "--listen", "tcp://127.0.0.1:5555"], "ZeroMQ"),
    (["--source", "synthetic:circle", "--video", "x.mp4"], "does not take --video"),
    (["--source", "synthetic:circle", "--rt-priority", "5"], "does not take --rt-priority"),
    (["--source", "synthetic:circle", "--backend", "dynamixel", "--rt-priority", "100"],
     "--rt-priority: value: must be an integer in [0, 99]"),
    (["--source", "synthetic:circle", "--controller", "nope"], "controller"),
    (["--source", "synthetic:spiral"], "unknown pattern"),
])
def test_bad_input_is_one_line_exit_2(args: list[str], needle: str, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    """Bad flags exit 2 with one line naming the flag, before any follower moves."""
    report = tmp_path / "r.json"
    code = main(["teleop", *args, "--duration", "1", "--quiet", "--report", str(report)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err and needle in err[-1], err
    assert not report.exists()


def test_progress_line_shows_rate_latency_and_engagement() -> None:
    """The progress line names the rate, the latency p95, the state and the engaged time."""
    out = io.StringIO()
    line = ProgressLine(out)
    line(TeleopStatus(t=3.0, frames=300, rate_hz=99.7, state="following", latency_p95_ms=1.25,
                      engaged_s=2.5, dropped=3, input_age_ms=4.0))
    text = out.getvalue()
    for needle in ("99.7 Hz", "latency p95 1.2 ms", "following", "engaged 2.5 s", "dropped 3"):
        assert needle in text, text


def test_a_stalled_pose_stream_exits_1_after_the_safe_stop(tmp_path: Path) -> None:
    """A pose sender that stops after 0.5 s: the run holds, then safe-stops long before its
    duration, exits 1 naming the lost input, and writes its outputs."""
    port = _free_port()
    report, record = tmp_path / "s.json", tmp_path / "s.npz"

    def send() -> None:
        _wait_bound(port)
        with PoseSender(f"udp://127.0.0.1:{port}") as s:
            for k in range(50):
                s.send(s.pose(time.time(), [0.2, 0.0, 0.12 + 0.0002 * k]))
                time.sleep(0.01)

    th = threading.Thread(target=send, daemon=True)
    th.start()
    t0 = time.monotonic()
    code = main(["teleop", "--source", "pose", "--listen", f"udp://127.0.0.1:{port}",
                 "--duration", "20", "--quiet", "--report", str(report), "--record",
                 str(record)])
    th.join(timeout=10)
    assert code == 1 and time.monotonic() - t0 < 15
    r = json.loads(report.read_text())
    assert r["outcome"] == "aborted" and "StaleInputError" in r["fault"]
    # A loaded machine may pause the sender thread past 100 ms too: then one more hold.
    assert r["stale_events"]["hold"] >= 1 and r["stale_events"]["stop"] == 1
    assert r["engage_events"] >= 1 and r["latency_ms"]["input_to_command"]["count"] > 0
    assert len(load_recording(record)["t"]) == r["frames"]


def test_an_authenticated_listener_drops_unsigned_datagrams(tmp_path: Path) -> None:
    """With --key, datagrams without a MAC are all dropped and counted; the follower never
    engages (it waits, holding)."""
    key = write_key_file(tmp_path / "k.key")
    port = _free_port()
    report = tmp_path / "a.json"

    def send() -> None:
        _wait_bound(port)
        with PoseSender(f"udp://127.0.0.1:{port}") as s:
            for _ in range(20):
                s.send(s.pose(time.time(), [0.2, 0.0, 0.12]))
                time.sleep(0.01)

    th = threading.Thread(target=send, daemon=True)
    th.start()
    code = main(["teleop", "--source", "pose", "--listen", f"udp://127.0.0.1:{port}",
                 "--key", str(key), "--duration", "3", "--quiet", "--report", str(report)])
    th.join(timeout=10)
    r = json.loads(report.read_text())
    assert code == 0 and r["dropped_packets"]["unauthenticated"] == 20
    assert r["engage_events"] == 0 and r["engaged_s"] == 0.0
    assert r["source_stats"]["accepted"] == 0


def test_output_paths_are_checked_before_anything_opens(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    """A recording path with the wrong suffix, or a report in a folder that is a file, is one
    line naming the flag, exit 2, before the listener binds or the follower connects."""
    code = main(["teleop", "--source", "synthetic:circle", "--duration", "1", "--quiet",
                 "--record", str(tmp_path / "t.txt")])
    assert code == 2 and "--record" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("")
    code = main(["teleop", "--source", "synthetic:circle", "--duration", "1", "--quiet",
                 "--report", str(blocker / "r.json")])
    assert code == 2 and "--report" in capsys.readouterr().err
