"""Process-wide settings shared by every command: the fleet, Zenoh endpoints, simulated time."""

from __future__ import annotations

import time
from dataclasses import dataclass

#: Default epoch of simulated time (2025-01-01T00:00:00Z), integer nanoseconds.
DEFAULT_EPOCH_NS = 1_735_689_600_000_000_000


@dataclass(frozen=True)
class SimClock:
    """Simulated time running ``scale`` times faster than the wall clock.

    ``now_ns() = epoch + (wall - epoch) * scale``: every process with the same
    ``scale`` and ``epoch_ns`` agrees on the time without talking to the others.
    Stamps and durations of the system are in simulated time (integer ns).
    """

    scale: float = 1.0
    epoch_ns: int = DEFAULT_EPOCH_NS

    def __post_init__(self) -> None:
        if not (self.scale > 0):
            raise ValueError(f"time scale must be > 0, got {self.scale}")

    def now_ns(self) -> int:
        wall = time.time_ns()
        return self.epoch_ns + int((wall - self.epoch_ns) * self.scale)

    def now_s(self) -> float:
        """Simulated seconds since the epoch."""
        return (self.now_ns() - self.epoch_ns) / 1e9

    def sleep(self, sim_seconds: float) -> None:
        if sim_seconds > 0:
            time.sleep(sim_seconds / self.scale)

    def wall_timeout(self, sim_seconds: float) -> float:
        return sim_seconds / self.scale


class ManualClock(SimClock):
    """A clock that moves only when told (``advance``): for in-process simulations and tests."""

    def __init__(self, epoch_ns: int = DEFAULT_EPOCH_NS, scale: float = 1.0) -> None:
        super().__init__(scale, epoch_ns)
        self.t_ns = epoch_ns

    def now_ns(self) -> int:
        return self.t_ns

    def now_s(self) -> float:
        return (self.t_ns - self.epoch_ns) / 1e9

    def advance(self, seconds: float) -> None:
        self.t_ns += int(seconds * 1e9)

    def sleep(self, sim_seconds: float) -> None:
        self.advance(max(sim_seconds, 0.0))

    def wall_timeout(self, sim_seconds: float) -> float:
        return sim_seconds
