"""A robot's plans, made in a process of their own.

A plan is mostly Python and numpy code, which holds the interpreter's lock (the GIL)
while it runs. Made on a thread of the robot's process it competes with the control
loop for that lock: a tick that gives the lock up at a GEOS or numpy call waits to get
it back (up to the interpreter's switch interval, 5 ms), and while the operating system
has the planner thread off the CPU holding the lock, the loop waits for it to run
again (measured in docs/benchmarks.md, "Plans in a process of their own"). So the plans
of a mission are made here: one worker process per robot, a fresh interpreter
(``python -m nrobotic.robots.planproc``; a fork would not carry over the robot's Zenoh
threads), taking one request at a time in the order they were sent, requests and
outcomes pickled over its stdin and stdout.

The worker ignores SIGINT (the robot's process decides when to stop) and dies with
SIGTERM, which ``nrobotic launch`` sends to each robot's process group, the worker's
too; it ends when its stdin closes, so a robot killed outright leaves no worker behind.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any, NamedTuple, TypeVar

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import nearest_points

from nrobotic.messages import MapMsg
from nrobotic.planner import make_planner
from nrobotic.planner.roadmap import roadmap_paths, shortcut, tighten
from nrobotic.planner.world import World, path_length
from nrobotic.platform.mapservice import world_from_map

Array = npt.NDArray[np.float64]
_A = TypeVar("_A")
_R = TypeVar("_R")

class Solved(NamedTuple):
    """A plan found."""

    #: from the request's start
    path: Array
    #: the index of the attempt that found it
    attempt: int
    planner: str
    #: planning time, ms
    ms: float
    #: the length of a path round the lanes found first and not taken, and the longest
    #: ``lane_detour`` allowed, metres (None: none was declined)
    declined: tuple[float, float] | None = None


@dataclass(frozen=True)
class PlanRequest:
    """Everything a plan needs, taken when it was asked for (it can be sent to another
    process): attempts, each a robot radius to inflate by and extra geometries to keep
    out of, tried in turn until one finds a path."""

    attempts: tuple[tuple[float, tuple[BaseGeometry, ...]], ...]
    map_msg: MapMsg
    sensed: tuple[Polygon, ...]
    start: Array
    goal: Array
    budget_s: float
    planner: str
    seed: int
    #: how far a start inside an inflated margin may be moved out to a free point, m
    start_slack: float
    #: the dashes of the lanes of moving objects, kept out of by the attempts marked in
    #: ``keep_lanes`` (one flag per attempt; none marked if it is shorter)
    lanes: tuple[BaseGeometry, ...] = ()
    keep_lanes: tuple[bool, ...] = ()
    #: (per metre, metres): a path keeping out of the lanes is taken only if it is no
    #: longer than a quick path of the same attempt crossing the lanes anywhere, plus
    #: per metre times that path's length inside the dashes, plus metres
    #: (None: whatever its length)
    lane_detour: tuple[float, float] | None = None

    def keeps_lanes(self, attempt: int) -> bool:
        return attempt < len(self.keep_lanes) and self.keep_lanes[attempt]

    def world(self, attempt: int, lanes: bool = True) -> World:
        radius, extra = self.attempts[attempt]
        kept = self.lanes if lanes and self.keeps_lanes(attempt) else ()
        return world_from_map(self.map_msg, radius, [*self.sensed, *extra, *kept])


def free_start(world: World, p: Array, slack: float) -> Array | None:
    """``p`` if it is free in ``world``; else the nearest free point no more than
    ``slack`` away (a robot stopped a little inside the inflated margin), a little
    inside the free space (its nearest point can lie on a sliver between two inflated
    objects, a line with no room for the robot); None if there is none."""
    if world.points_free(p[None])[0]:
        return p
    free = world.free.buffer(-0.05)
    if free.is_empty:
        return None
    near = nearest_points(free, Point(p))[0]
    q = np.array([near.x, near.y])
    if np.linalg.norm(q - p) > slack:
        return None
    return q if world.points_free(q[None])[0] else None


def coarse_path(world: World, start: Array, goal: Array) -> Array | None:
    """A quick path from ``start`` to ``goal`` in ``world`` (the planners' seed through
    the free space's triangulation, shortcut by line of sight and tightened: within a
    few per cent of the shortest), None if there is none."""
    paths = roadmap_paths(world, start, goal)
    if not paths:
        return None
    return tighten(world, shortcut(world, paths[0]))


def lane_detour_allowed(
    req: PlanRequest, attempt: int, world: Callable[[int, bool], World] | None = None,
) -> float | None:
    """How long a path keeping out of the lanes ``attempt`` may be (``lane_detour``;
    None: whatever its length). ``world(attempt, lanes)`` builds the worlds
    (``req.world`` unless given: :func:`solve` keeps those it built)."""
    if req.lane_detour is None or not req.keeps_lanes(attempt) or not req.lanes:
        return None
    per_m, metres = req.lane_detour
    crossing = (world or req.world)(attempt, False)
    start = free_start(crossing, req.start, req.start_slack)
    coarse = None if start is None else coarse_path(crossing, start, req.goal)
    if coarse is None:
        return None
    inside = shapely.intersection(LineString(coarse), shapely.union_all(req.lanes)).length
    return path_length(coarse) + per_m * float(inside) + metres


def solve(req: PlanRequest) -> Solved | None:
    """The plan of ``req`` (None if no attempt finds one, or only a path keeping out of
    the lanes that ``lane_detour`` finds too long)."""
    t0 = time.perf_counter()
    goal = req.goal
    declined: tuple[float, float] | None = None
    # the world without the lanes that a path round them is measured against is the
    # next attempt's: built once (and its triangulation, cached with it)
    built: dict[tuple[float, tuple[int, ...], bool], World] = {}

    def world_of(i: int, lanes: bool) -> World:
        radius, extra = req.attempts[i]
        key = (radius, tuple(map(id, extra)), lanes and req.keeps_lanes(i))
        if key not in built:
            built[key] = req.world(i, lanes)
        return built[key]

    for i in range(len(req.attempts)):
        world = world_of(i, True)
        start = free_start(world, req.start, req.start_slack)
        if start is None or not world.points_free(goal[None])[0]:
            continue
        planner = make_planner(req.planner, seed=req.seed, time_limit_s=req.budget_s)
        res = planner.plan(
            world, (float(start[0]), float(start[1])), (float(goal[0]), float(goal[1]))
        )
        if res.success:
            pts = np.asarray(res.path, dtype=float)
            if np.linalg.norm(pts[0] - req.start) > 1e-9:
                pts = np.vstack([req.start, pts])
            allowed = lane_detour_allowed(req, i, world_of)
            length = path_length(pts)
            if allowed is not None and length > allowed:
                # a long way round the lanes: the next attempt crosses them
                declined = declined or (length, allowed)
                continue
            return Solved(pts, i, res.planner, (time.perf_counter() - t0) * 1e3, declined)
    return None


def warm(planner: str) -> int:
    """Load the planner's code in the worker before the first plan needs it."""
    make_planner(planner, seed=0, time_limit_s=0.1)
    return 0


class WorkerGone(RuntimeError):
    """The planner process ended before it answered."""


def _serve(recv: Callable[[], Any], send: Callable[[Any], None]) -> None:
    """The worker: run each ``(fn, arg)`` received and send back its outcome."""
    while True:
        try:
            msg = recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        fn, arg = msg
        try:
            out: tuple[str, Any] = ("ok", fn(arg))
        except Exception as e:  # sent back: the robot's process decides what to do
            out = ("error", f"{type(e).__name__}: {e}")
        try:
            send(out)
        except (EOFError, OSError):
            return
        except Exception as e:  # an outcome that cannot be pickled
            send(("error", f"{type(e).__name__}: {e}"))


def main() -> None:
    """``python -m nrobotic.robots.planproc``: a worker, its requests on stdin and its
    outcomes on stdout (its prints go to stderr, so they cannot garble them)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    out = os.dup(1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    with Connection(os.dup(0), writable=False) as rx, Connection(out, readable=False) as tx:
        _serve(rx.recv, tx.send)


@dataclass
class _Worker:
    proc: subprocess.Popen[bytes]
    tx: Connection
    rx: Connection
    pending: deque[Future[Any]]


class PlannerProcess:
    """``ThreadPoolExecutor(1)``'s ``submit`` and ``shutdown``, the calls made in a
    worker process (``fn`` and its argument must pickle). The worker starts at the
    first call and again at the next call after it died; a call it had not answered
    when it died raises :class:`WorkerGone`."""

    def __init__(self, name: str = "planner") -> None:
        self.name = name
        self._lock = threading.Lock()
        self._worker: _Worker | None = None
        self._closed = False

    @property
    def pid(self) -> int | None:
        w = self._worker
        return None if w is None or w.proc.poll() is not None else w.proc.pid

    def _started(self) -> _Worker:
        w = self._worker
        if w is not None and w.proc.poll() is None:
            return w
        proc = subprocess.Popen(
            [sys.executable, "-m", "nrobotic.robots.planproc"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=None,
        )
        assert proc.stdin is not None and proc.stdout is not None
        tx = Connection(os.dup(proc.stdin.fileno()), readable=False)
        rx = Connection(os.dup(proc.stdout.fileno()), writable=False)
        proc.stdin.close()
        proc.stdout.close()
        w = _Worker(proc, tx, rx, deque())
        threading.Thread(
            target=self._read, args=(w,), name=f"{self.name}-results", daemon=True
        ).start()
        self._worker = w
        return w

    def submit(self, fn: Callable[[_A], _R], arg: _A) -> Future[_R]:
        fut: Future[_R] = Future()
        with self._lock:
            if self._closed:
                raise RuntimeError("the planner process was shut down")
            w = self._started()
            w.pending.append(fut)
            try:
                w.tx.send((fn, arg))
            except (OSError, ValueError) as e:
                w.pending.remove(fut)
                fut.set_exception(WorkerGone(f"could not send the plan: {e}"))
        return fut

    def _read(self, w: _Worker) -> None:
        while True:
            try:
                kind, value = w.rx.recv()
            except (EOFError, OSError):
                break
            with self._lock:
                fut = w.pending.popleft() if w.pending else None
            if fut is None or not fut.set_running_or_notify_cancel():
                continue
            if kind == "ok":
                fut.set_result(value)
            else:
                fut.set_exception(RuntimeError(f"the planner failed: {value}"))
        with self._lock:
            left = list(w.pending)
            w.pending.clear()
        code = w.proc.poll()
        for fut in left:
            if fut.set_running_or_notify_cancel():
                fut.set_exception(WorkerGone(f"the planner process ended (exit code {code})"))

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        """Stop the worker at once (a plan it is making is dropped); its calls not
        answered are cancelled."""
        with self._lock:
            self._closed = True
            w, self._worker = self._worker, None
        if w is None:
            return
        for fut in list(w.pending):
            fut.cancel()
        w.tx.close()  # the worker ends when its stdin closes, or at once:
        if w.proc.poll() is None:
            w.proc.terminate()
        try:
            w.proc.wait(2.0 if wait else 0.2)
        except subprocess.TimeoutExpired:
            w.proc.kill()
            w.proc.wait(2.0)
        w.rx.close()


if __name__ == "__main__":
    main()
