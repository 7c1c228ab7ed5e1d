"""The process entry points' stop on SIGINT/SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

#: The signal comes while the main thread holds the event's lock, as it does for a moment
#: at the end of every ``Event.wait`` (the idle loops wait on the stop event). A handler
#: that sets the event itself would wait for that lock forever.
_SIGNAL_INSIDE_WAIT = """
import signal, sys
from nrobotic.platform.runner import stop_on_signals

stop = stop_on_signals()
with stop._cond:
    signal.raise_signal(signal.{name})
sys.exit(0 if stop.wait(10) else 3)
"""


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_stop_signal_inside_the_events_wait_sets_the_event(signum: int) -> None:
    name = signal.Signals(signum).name
    p = subprocess.run([sys.executable, "-c", _SIGNAL_INSIDE_WAIT.format(name=name)],
                       capture_output=True, timeout=20, check=False)
    assert p.returncode == 0, p.stderr.decode(errors="replace")
