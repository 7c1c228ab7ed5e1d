"""Process entry points: the coordinator, a robot, and a router, each until SIGINT/SIGTERM."""

from __future__ import annotations

import queue
import signal
import threading
import time

from nrobotic.bus import Endpoints, ZenohBus
from nrobotic.config import SimClock
from nrobotic.errors import ScenarioError
from nrobotic.keys import Keys
from nrobotic.planner.scenario import Scenario


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM (installed in the main thread).

    The handler does not set the event itself: a handler runs in the main thread
    between any two bytecodes, also while that thread holds the event's own lock
    inside ``Event.wait``, and ``Event.set`` would then wait on that lock forever.
    The handler only puts the signal on a :class:`queue.SimpleQueue` (reentrant,
    safe in a signal handler); a daemon thread takes it off and sets the event.
    """
    stop = threading.Event()
    signals: queue.SimpleQueue[int] = queue.SimpleQueue()

    def setter() -> None:
        signals.get()
        stop.set()

    def handler(signum: int, frame: object) -> None:
        signals.put(signum)

    threading.Thread(target=setter, name="stop-on-signals", daemon=True).start()
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def run_coordinator(
    scenario: Scenario,
    endpoints: Endpoints,
    keys: Keys,
    clock: SimClock,
    fleet_rate_hz: float = 5.0,
    stop: threading.Event | None = None,
    state: str | None = None,
) -> None:
    """``state``: the SQLite state file (``":memory:"`` for none; ``None``: the default)."""
    from nrobotic.platform.coordinator import Coordinator
    from nrobotic.platform.store import Store, default_state_file

    stop = stop or stop_on_signals()
    store = Store(state or default_state_file(keys.fleet_name), scenario.name)
    try:
        with ZenohBus(endpoints) as bus:
            coord = Coordinator(bus, scenario, keys, clock, store=store)
            coord.start()
            period = 1.0 / fleet_rate_hz
            try:
                while not stop.is_set():
                    coord.tick()
                    stop.wait(period)
            finally:
                coord.stop()
    finally:
        store.close()


def last_pose(bus: ZenohBus, keys: Keys, robot_id: str,
              timeout_s: float = 2.0) -> tuple[float, float] | None:
    """Where the coordinator last saw this robot (``None``: no coordinator, or never seen)."""
    from pydantic import ValidationError

    from nrobotic.messages import Pose, decode

    for payload in bus.query(keys.last_pose(robot_id), b"", timeout_s=timeout_s):
        if payload.strip() == b"null":
            continue
        try:
            pose = decode(Pose, payload)
        except ValidationError:
            continue
        return pose.x, pose.y
    return None


def run_robot(
    scenario: Scenario,
    robot_id: str,
    endpoints: Endpoints,
    keys: Keys,
    clock: SimClock,
    start: tuple[float, float] | None = None,
    seed: int = 1,
    stop: threading.Event | None = None,
) -> None:
    from nrobotic.robots.agent import AgentOptions, RobotAgent

    spec = next((r for r in scenario.fleet() if r.id == robot_id), None)
    if spec is None:
        known = ", ".join(r.id for r in scenario.fleet()) or "none"
        raise ScenarioError(scenario.name, "robots", f"no robot {robot_id!r} (known: {known})")
    stop = stop or stop_on_signals()
    with ZenohBus(endpoints) as bus:
        if start is None:  # a restarted robot goes on from where it was last seen
            start = last_pose(bus, keys, robot_id)
            if start is not None:
                print(f"robot {robot_id}: starting from its last recorded pose {start}",
                      flush=True)
        agent = RobotAgent(bus, scenario, spec, keys, clock, AgentOptions(seed=seed), start)
        agent.start()
        def relay_stop() -> None:
            stop.wait()
            agent.stop_flag.set()

        watcher = threading.Thread(target=relay_stop, daemon=True)
        watcher.start()
        try:
            agent.run()
        finally:
            agent.stop()


def run_router(endpoints: Endpoints, stop: threading.Event | None = None) -> None:
    stop = stop or stop_on_signals()
    ep = Endpoints(connect=endpoints.connect, listen=endpoints.listen, mode="router",
                   lease_ms=endpoints.lease_ms, keep_alive=endpoints.keep_alive,
                   extra=endpoints.extra)
    with ZenohBus(ep):
        while not stop.is_set():
            stop.wait(0.5)
    time.sleep(0)
