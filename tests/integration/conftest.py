"""Helpers for tests that run real processes on real Zenoh (loopback, free ports).

Every process is started in its own session (process group) and stopped by its
PID in a ``finally``; waits poll against a deadline.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "src" / "nrobotic" / "data" / "scenarios"

#: a one-robot trip of a few simulated seconds round one box: for tests of what goes
#: round a run (recording, credentials), not of the robot's behaviour
SHORT_SCENARIO = {
    "name": "short_trip",
    "bounds": [0, 0, 20, 20],
    "obstacles": [{"polygon": [[8, 8], [12, 8], [12, 12], [8, 12]]}],
    "robots": [{"id": "r1", "start": [2, 2], "radius": 0.3, "max_speed": 2.0}],
    "missions": [{"robot": "r1", "goal": [18, 18]}],
}


def short_scenario(folder: Path) -> Path:
    path = folder / "short_trip.json"
    path.write_text(json.dumps(SHORT_SCENARIO))
    return path


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def nrobotic(*args: str) -> list[str]:
    return [sys.executable, "-m", "nrobotic", *args]


def wait_for(pred: Callable[[], bool], timeout_s: float, what: str, every_s: float = 0.1) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(every_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


class Procs:
    """Processes a test started; all stopped (SIGTERM, then SIGKILL) at the end."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.items: list[subprocess.Popen[bytes]] = []

    def start(self, name: str, args: list[str]) -> subprocess.Popen[bytes]:
        log = open(self.log_dir / f"{name}.log", "wb")  # noqa: SIM115
        p = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True, cwd=self.log_dir)
        log.close()
        self.items.append(p)
        return p

    def stop_all(self) -> None:
        for p in self.items:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGTERM)
        for p in self.items:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5)

    def log(self, name: str) -> str:
        return (self.log_dir / f"{name}.log").read_text(errors="replace")


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    ps = Procs(tmp_path)
    try:
        yield ps
    finally:
        ps.stop_all()


def run_launch(tmp_path: Path, scenario: Path | str, time_scale: float, timeout_s: float,
               extra: list[str] | None = None) -> tuple[int, dict[str, object], str]:
    """``nrobotic launch`` as a process (itself stopped by PID if it overruns)."""
    summary = tmp_path / "summary.json"
    args = nrobotic("launch", str(scenario), "--time-scale", str(time_scale),
                    "--summary", str(summary), "--timeout", str(timeout_s),
                    "--runs-dir", str(tmp_path / "runs"), *(extra or []))
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         stdin=subprocess.DEVNULL, start_new_session=True, cwd=tmp_path)
    try:
        out, _ = p.communicate(timeout=timeout_s + 60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    data = json.loads(summary.read_text()) if summary.exists() else {}
    return p.returncode, data, out.decode(errors="replace")
