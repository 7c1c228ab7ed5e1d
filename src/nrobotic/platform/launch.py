"""``nrobotic launch``: a whole scenario as separate processes on loopback.

The launcher opens a Zenoh router on a free loopback port, starts the
coordinator and one robot process per robot as its clients (each in its own
process group), waits until the coordinator serves the map and every robot is
alive, submits the scenario's missions, shows progress until they all end (or
the timeout), then writes the summary and a PNG of the run. Every process it
started is stopped on exit, on Ctrl-C, on SIGTERM or SIGHUP, and on errors.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from pydantic import BaseModel, ValidationError

from nrobotic.bus import Endpoints, ZenohBus
from nrobotic.config import SimClock
from nrobotic.keys import Keys
from nrobotic.messages import Event, MapMsg, Mission, PathMsg, Pose, decode
from nrobotic.planner.scenario import Scenario
from nrobotic.platform import client
from nrobotic.platform.rundata import RunData, summarize

RECORDER = "recorder"


class Terminated(KeyboardInterrupt):
    """SIGTERM, SIGHUP or SIGINT (Ctrl-C) reached the launcher: stop the fleet."""


_STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)
#: the stop signals received, by name (the handler appends; the launcher's loops look)
_received: list[str] = []


def _raise_on_stop_signals() -> Callable[[], None] | None:
    """Turn SIGTERM, SIGHUP and SIGINT into :class:`Terminated`, raised at the next
    point where the launcher waits (:func:`_check_stop`); returns what restores them.

    Python's default for SIGTERM and SIGHUP ends the process at once, skipping every
    ``finally``: the robots, the coordinator and the recorder (each in its own
    process group) would be left running. An exception raised by the handler itself
    (SIGINT's default) can land inside any code of the main thread, a lock's or a
    progress display's halfway through, and the cleanup then waited on it: a launch
    stopped by Ctrl-C once did not exit. The handler only notes the signal. Signal
    handlers can be set only from the main thread; elsewhere this does nothing and
    returns None.
    """
    if threading.current_thread() is not threading.main_thread():
        return None
    _received.clear()

    def on_signal(signum: int, _frame: object) -> None:
        _received.append(signal.Signals(signum).name)

    before = {s: signal.signal(s, on_signal) for s in _STOP_SIGNALS}

    def restore() -> None:
        for s, handler in before.items():
            signal.signal(s, handler)

    return restore


def _check_stop() -> None:
    """Raise :class:`Terminated` if a stop signal came."""
    if _received:
        raise Terminated(_received[0])


def _ignore_stop_signals() -> None:
    for s in _STOP_SIGNALS:
        signal.signal(s, signal.SIG_IGN)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen[bytes]
    log: IO[bytes]
    first: tuple[float, float] | None = None
    last: tuple[float, float] | None = None
    rss_max_kb: int = 0


@dataclass
class Fleet:
    """The processes of one launch."""

    procs: list[Proc] = field(default_factory=list)

    def spawn(self, name: str, args: list[str], log_dir: Path) -> Proc:
        log = open(log_dir / f"{name}.log", "wb")  # noqa: SIM115 - closed in stop()
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        p = subprocess.Popen(
            [sys.executable, "-m", "nrobotic", *args],
            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True, env=env,
        )
        proc = Proc(name, p, log)
        self.procs.append(proc)
        return proc

    def sample_usage(self) -> None:
        """Read every live process's CPU time and resident memory from /proc (Linux),
        with those of its child processes (a robot's planner process)."""
        tick = os.sysconf("SC_CLK_TCK")
        now = time.monotonic()
        for p in self.procs:
            cpu_s, rss_kb, seen = 0.0, 0, False
            for pid in _with_children(p.popen.pid):
                try:
                    stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
                    cpu_s += (int(stat[11]) + int(stat[12])) / tick
                    rss_kb += next(
                        int(line.split()[1])
                        for line in Path(f"/proc/{pid}/status").read_text().splitlines()
                        if line.startswith("VmRSS:")
                    )
                    seen = True
                except (OSError, StopIteration, IndexError, ValueError):
                    continue
            if not seen:
                continue
            if p.first is None:
                p.first = (now, cpu_s)
            p.last = (now, cpu_s)
            p.rss_max_kb = max(p.rss_max_kb, rss_kb)

    def usage(self) -> dict[str, dict[str, float]]:
        out = {}
        for p in self.procs:
            if p.first is None or p.last is None or p.last[0] <= p.first[0]:
                continue
            cpu = (p.last[1] - p.first[1]) / (p.last[0] - p.first[0])
            out[p.name] = {"cpu_percent": round(100 * cpu, 1),
                           "rss_mb": round(p.rss_max_kb / 1024, 1)}
        return out

    def dead(self) -> list[Proc]:
        return [p for p in self.procs if p.popen.poll() is not None]

    def stop(self, grace_s: float = 5.0) -> None:
        """Stop every process; the recorder last, so that it keeps the tail of the run."""
        last = [p for p in self.procs if p.name == RECORDER]
        self._stop([p for p in self.procs if p.name != RECORDER], grace_s)
        self._stop(last, grace_s)

    @staticmethod
    def _stop(procs: list[Proc], grace_s: float) -> None:
        for p in procs:
            if p.popen.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.popen.pid, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for p in procs:
            left = max(0.1, deadline - time.monotonic())
            try:
                p.popen.wait(timeout=left)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.popen.pid, signal.SIGKILL)
                p.popen.wait(timeout=5)
            p.log.close()


def _with_children(pid: int) -> list[int]:
    """``pid`` and its child processes, from /proc (children of any of its threads)."""
    out = [pid]
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return out
    for task in tasks:
        with contextlib.suppress(OSError, ValueError):
            out += [int(c) for c in (task / "children").read_text().split()]
    return out


class Monitor:
    """Collects the run's messages from the bus into :class:`RunData`."""

    def __init__(self, bus: ZenohBus, keys: Keys, clock: SimClock | None = None) -> None:
        self.data = RunData()
        self.lock = threading.Lock()
        self.alive: set[str] = set()
        self.clock = clock or SimClock()
        #: wall-clock delay of each pose from its robot to this process, milliseconds
        self.pose_latency_ms: list[float] = []
        self.handles = [
            bus.subscribe(keys.all_poses, self._wrap(Pose, self._on_pose)),
            bus.subscribe(keys.all_paths, self._wrap(PathMsg, self.data.add_path)),
            bus.subscribe(keys.all_events, self._wrap(Event, self.data.add_event)),
            bus.subscribe(keys.all_missions, self._wrap(Mission, self.data.add_mission)),
            bus.subscribe(keys.map, self._wrap(MapMsg, self.data.add_map)),
            bus.watch_alive(keys.all_alive, self._on_alive),
        ]
        self.keys = keys

    def _wrap(
        self, model: type[BaseModel], add: Callable[[Any], None]
    ) -> Callable[[str, bytes], None]:
        def cb(key: str, payload: bytes) -> None:
            try:
                msg = decode(model, payload)
            except ValidationError:
                return
            with self.lock:
                add(msg)

        return cb

    def _on_pose(self, pose: Pose) -> None:
        self.data.add_pose(pose)
        delay = (self.clock.now_ns() - pose.stamp_ns) / self.clock.scale / 1e6
        self.pose_latency_ms.append(delay)

    def _on_alive(self, key: str, alive: bool) -> None:
        rid = self.keys.robot_id_of(key)
        if rid is None:
            return
        with self.lock:
            (self.alive.add if alive else self.alive.discard)(rid)

    def close(self) -> None:
        for h in self.handles:
            h.undeclare()


@dataclass
class LaunchOptions:
    time_scale: float = 1.0
    timeout_s: float = 600.0
    fleet: str = "default"
    summary: Path | None = None
    plot: Path | None = None
    #: The MCAP file; ``None``: ``<run folder>/<scenario>-<timestamp>.mcap`` (see ``auto_record``).
    record: Path | None = None
    auto_record: bool = True
    run_dir: Path = Path("runs")
    progress: bool = True
    extra_missions: list[dict[str, Any]] = field(default_factory=list)
    #: A folder from ``nrobotic security init``: the router uses its router.json5 and
    #: every child process its own credential file.
    security: Path | None = None


def launch(scenario_path: Path, scenario: Scenario, opts: LaunchOptions) -> dict[str, Any]:
    """Run the scenario; returns the summary (also written to ``opts.summary``)."""
    from rich.console import Console

    console = Console(stderr=True)
    keys = Keys(opts.fleet)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    epoch_ns = time.time_ns()
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run_dir = opts.run_dir / f"{scenario.name}-{stamp}"
    run_dir.mkdir(parents=True, exist_ok=True)
    common = [
        "--connect", endpoint, "--mode", "client", "--fleet", opts.fleet,
        "--time-scale", repr(opts.time_scale), "--epoch-ns", str(epoch_ns),
    ]
    fleet = Fleet()
    router = ZenohBus(Endpoints(listen=[endpoint], mode="router",
                                extra=_router_security(opts.security)))
    monitor = Monitor(router, keys, SimClock(opts.time_scale, epoch_ns))
    interrupted = False
    mission_ids: list[str] = []
    record = opts.record
    if record is None and opts.auto_record:
        record = run_dir / f"{scenario.name}-{stamp}.mcap"
    restore_signals = _raise_on_stop_signals()
    try:
        if record is not None:
            rec = fleet.spawn(RECORDER, ["record", "-o", str(record), "--scenario",
                                         str(scenario_path), *common,
                                         *_credentials(opts.security, "recorder")], run_dir)
            _wait_recorder(rec, record, deadline_s=30.0)
        fleet.spawn("coordinator", ["coordinator", "--scenario", str(scenario_path),
                                    "--state", str(run_dir / "coordinator.db"), *common,
                                    *_credentials(opts.security, "coordinator")], run_dir)
        robots = [r.id for r in scenario.fleet()]
        for k, rid in enumerate(robots):
            fleet.spawn(f"robot-{rid}", ["robot", "--id", rid, "--scenario", str(scenario_path),
                                         "--seed", str(k + 1), *common,
                                         *_credentials(opts.security, f"robot-{rid}")],
                        run_dir)
        _wait_ready(router, keys, monitor, robots, fleet, deadline_s=60.0)
        mission_ids = _submit_all(router, keys, scenario, opts)
        _follow(console, monitor, fleet, mission_ids, opts)
    except KeyboardInterrupt as err:
        interrupted = True
        why = (f"{err} received" if isinstance(err, Terminated) and str(err) != "SIGINT"
               else "interrupted")
        console.print(f"[yellow]{why}: stopping every process[/yellow]")
        mission_ids = []  # the summary then has no mission results
    finally:
        if restore_signals is not None:
            _ignore_stop_signals()  # the fleet is stopped in any case, within its grace
        try:
            fleet.stop()
            monitor.close()
            router.close()
        finally:
            if restore_signals is not None:
                restore_signals()
    with monitor.lock:
        summary = summarize(scenario, monitor.data, epoch_ns, mission_ids)
        summary["runtime"] = runtime_figures(monitor, fleet)
    summary["interrupted"] = interrupted
    summary["run_dir"] = str(run_dir)
    summary["recording"] = str(record) if record is not None else None
    if opts.summary is not None:
        opts.summary.parent.mkdir(parents=True, exist_ok=True)
        opts.summary.write_text(json.dumps(summary, indent=2))
    plot = opts.plot or run_dir / "run.png"
    from nrobotic.platform.runplot import plot_run

    summary["plot"] = str(plot_run(scenario, monitor.data, plot))
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


class LaunchError(RuntimeError):
    pass


def _router_security(folder: Path | None) -> dict[str, str]:
    if folder is None:
        return {}
    from nrobotic.platform.security import ROUTER_CONFIG, SecurityError, router_extra

    try:
        return router_extra(folder / ROUTER_CONFIG)[0]
    except SecurityError as err:
        raise LaunchError(str(err)) from err


def _credentials(folder: Path | None, user: str) -> list[str]:
    if folder is None:
        return []
    path = folder / f"{user}.json"
    if not path.exists():
        raise LaunchError(f"{path}: no credential for {user} (run nrobotic security init "
                          "with this robot)")
    return ["--credentials", str(path.resolve())]


def _wait_recorder(proc: Proc, path: Path, deadline_s: float) -> None:
    """Until the recorder has subscribed (it writes the file's header only then)."""
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        if proc.popen.poll() is not None:
            raise LaunchError(f"the recorder exited early (code {proc.popen.returncode}); "
                              f"see {proc.log.name}")
        if path.exists() and path.stat().st_size > 0:
            return
        time.sleep(0.05)
        _check_stop()
    raise LaunchError(f"the recorder did not start within {deadline_s:g} s; see {proc.log.name}")


def _wait_ready(
    bus: ZenohBus, keys: Keys, monitor: Monitor, robots: list[str], fleet: Fleet,
    deadline_s: float,
) -> None:
    deadline = time.monotonic() + deadline_s
    have_map = False
    while time.monotonic() < deadline:
        dead = fleet.dead()
        if dead:
            raise LaunchError(f"{dead[0].name} exited early (code {dead[0].popen.returncode}); "
                              f"see {dead[0].log.name}")
        if not have_map:
            have_map = bool(bus.query(keys.map, b"", timeout_s=0.5))
        with monitor.lock:
            up = set(robots) <= monitor.alive
            posed = all(r in monitor.data.trails for r in robots)
        if have_map and up and posed:
            return
        time.sleep(0.1)
        _check_stop()
    raise LaunchError("the coordinator and robots did not come up within "
                      f"{deadline_s:g} s (alive: {sorted(monitor.alive)})")


def _submit_all(bus: ZenohBus, keys: Keys, scenario: Scenario, opts: LaunchOptions) -> list[str]:
    ids = []
    for k, m in enumerate(scenario.mission_list()):
        mid = m.id or f"{scenario.name}-{k + 1}"
        reply = client.submit(bus, keys, m.goal, m.robot, m.priority, mid)
        if not reply.ok or reply.mission is None:
            err = reply.error
            raise LaunchError(f"mission {mid} rejected: {err.code if err else '?'}: "
                              f"{err.message if err else ''}")
        ids.append(reply.mission.id)
    for body in opts.extra_missions:
        reply = client.submit_raw(bus, keys, json.dumps(body).encode())
        if reply.ok and reply.mission is not None:
            ids.append(reply.mission.id)
    return ids


def _follow(console: Any, monitor: Monitor, fleet: Fleet, ids: list[str],
            opts: LaunchOptions) -> None:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    deadline = time.monotonic() + opts.timeout_s
    with Progress(
        TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(), console=console, disable=not opts.progress, transient=False,
    ) as progress:
        task = progress.add_task("missions", total=len(ids))
        while time.monotonic() < deadline:
            _check_stop()
            with monitor.lock:
                done = sum(
                    1 for i in ids
                    if i in monitor.data.missions
                    and monitor.data.missions[i].state in ("succeeded", "failed", "cancelled")
                )
                states = ", ".join(
                    f"{monitor.data.missions[i].robot}:{monitor.data.missions[i].state}"
                    for i in ids if i in monitor.data.missions
                )
            progress.update(task, completed=done, description=f"missions [{states}]")
            if done == len(ids):
                return
            dead = [p for p in fleet.dead() if p.name != RECORDER]
            if dead:
                console.print(f"[red]{dead[0].name} exited (code {dead[0].popen.returncode}); "
                              f"see {dead[0].log.name}[/red]")
                return
            fleet.sample_usage()
            time.sleep(0.2)
        console.print(f"[red]timeout after {opts.timeout_s:g} s[/red]")


def _quantiles(values: list[float]) -> dict[str, float | int | None]:
    import numpy as np

    if not values:
        return {"n": 0, "p50": None, "p99": None, "max": None}
    a = np.asarray(values, dtype=float)
    return {"n": len(values), "p50": round(float(np.quantile(a, 0.5)), 3),
            "p99": round(float(np.quantile(a, 0.99)), 3), "max": round(float(a.max()), 3)}


#: pose gaps longer than these (simulated s) are counted: stalls of a control loop
STALL_S = (0.3, 0.5)


def _gap_figures(gaps: list[float]) -> dict[str, float | int | None]:
    """Quantiles of the pose gaps, how many were stalls and the robots' time they span."""
    return {**_quantiles(gaps), **{f"over_{t:g}": sum(g > t for g in gaps) for t in STALL_S},
            "robot_s": round(sum(gaps), 1)}


def pose_gaps_s(data: RunData) -> list[float]:
    """Simulated seconds between one robot's consecutive poses (by their stamps), for
    every robot: a control loop at 20 Hz publishes one every 0.05 s; a longer gap is a
    loop that stalled (its process starved of the CPU) or a pose lost on the way."""
    out: list[float] = []
    for trail in data.trails.values():
        stamps = sorted(s for s, *_ in trail)
        out += [(b - a) / 1e9 for a, b in itertools.pairwise(stamps)]
    return out


def runtime_figures(monitor: Monitor, fleet: Fleet) -> dict[str, Any]:
    """Latency and load figures of a run: pose delivery, replanning, CPU and memory."""
    replans = [
        p for plans in monitor.data.plans.values() for p in plans
        if p.plan_no > 1 and p.trigger_ns is not None
    ]
    return {
        "pose_latency_ms": _quantiles(monitor.pose_latency_ms),
        "pose_gap_s": _gap_figures(pose_gaps_s(monitor.data)),
        "replan_latency_s": _quantiles([(p.stamp_ns - (p.trigger_ns or 0)) / 1e9 for p in replans]),
        "replan_compute_ms": _quantiles([p.compute_ms for p in replans]),
        "processes": fleet.usage(),
    }
