"""The process entry points' stop on SIGINT/SIGTERM."""

from __future__ import annotations

import os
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


def test_a_stop_signal_to_the_launcher_is_raised_where_it_waits_not_where_it_lands() -> None:
    """Ctrl-C (or SIGTERM) on `nrobotic launch` becomes `Terminated` at the launcher's
    next wait, not inside whatever code the main thread was running then (a lock's, a
    progress display's: the cleanup then hung on it)."""
    from nrobotic.platform import launch

    restore = launch._raise_on_stop_signals()
    assert restore is not None
    try:
        os.kill(os.getpid(), signal.SIGINT)  # delivered at once, to this main thread
        done = True  # reached: the handler raised nothing here
        with pytest.raises(launch.Terminated, match="SIGINT"):
            launch._check_stop()
        assert done
    finally:
        restore()
        launch._received.clear()
