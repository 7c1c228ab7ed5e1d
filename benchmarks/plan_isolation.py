"""How much a plan being made slows a robot's control ticks down: no plan, a plan on a
thread of the robot's process, a plan in the robot's planner process.

    .venv/bin/python benchmarks/plan_isolation.py [--scenario warehouse6] [--seeds 1 2] \
        [--seconds 120] [--block-steps 40] [--pace-ms 25] [--one-core] \
        [--out benchmarks/results/plan_isolation.json]

Runs the scenario in process (``nrobotic.platform.simrun``, simulated time advanced by
hand) and times every robot tick in wall time. The run goes in blocks of
``--block-steps`` steps, the three ways taking turns: "alone" (nothing else runs),
"thread" (a thread of this process makes plans one after another, as a robot's planner
thread did) and "process" (a ``PlannerProcess`` makes them, as a robot's planner does).
The plans are those the first robot with a mission would make from where it is at the
start of the block (its request, with the full planner budget), so they are the work
a robot's planner really does. Ticks that made a plan inline (the simulation's own
plans: its clock is manual) are left out. After each step the loop sleeps ``--pace-ms``
of wall time, as a robot's control loop waits for its next tick: a planner thread has
the GIL meanwhile, and the tick that follows has to get it back. ``--one-core`` pins
this process and the planner process to one CPU, as on a machine whose other cores are
busy.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from moving_objects import _scenario_path  # noqa: E402

MODES = ("alone", "thread", "process")


class Load:
    """Plans made one after another, on a thread or in a planner process, until stopped."""

    def __init__(self, mode: str, request: Any, pool: Any) -> None:
        from nrobotic.robots.planproc import solve

        self.stop = threading.Event()
        self.plans = 0

        def loop() -> None:
            while not self.stop.is_set():
                if mode == "thread":
                    solve(request)
                else:
                    pool.submit(solve, request).result()
                self.plans += 1

        self.thread = threading.Thread(target=loop, daemon=True)
        self.thread.start()

    def end(self) -> None:
        self.stop.set()
        self.thread.join()


def run(path: Path, seed: int, seconds: float, block: int, pace_s: float) -> dict[str, Any]:
    from nrobotic.planner.scenario import load_scenario
    from nrobotic.platform.simrun import DT, FleetSim
    from nrobotic.robots import agent as agent_mod
    from nrobotic.robots.planproc import PlannerProcess

    ticks: dict[str, list[float]] = {m: [] for m in MODES}
    plans = dict.fromkeys(MODES, 0)
    cls = agent_mod.RobotAgent
    tick, own_solve = cls.tick, cls._solve
    state = {"mode": "alone", "planned": False}

    def solve_inline(self: Any, job: Any) -> Any:
        state["planned"] = True
        return own_solve(self, job)

    def timed_tick(self: Any, dt: float) -> None:
        state["planned"] = False
        t0 = time.perf_counter()
        tick(self, dt)
        ms = (time.perf_counter() - t0) * 1e3
        if not state["planned"]:
            ticks[state["mode"]].append(ms)

    cls.tick, cls._solve = timed_tick, solve_inline  # type: ignore[method-assign]
    pool = PlannerProcess("bench")
    pool.submit(time.sleep, 0.0).result(timeout=60)  # started before the first block
    try:
        sim = FleetSim(load_scenario(path), seed=seed)
        try:
            n = 0
            steps = int(seconds / DT)
            while n < steps and not sim.data.all_missions_done(sim.ids):
                mode = MODES[(n // block) % len(MODES)]
                load = None
                if mode != "alone":
                    busy = next((a for a in sim.agents if a.mission is not None), None)
                    if busy is not None:
                        job = busy._plan_job("benchmark", None, None, False, False, begin=False)
                        load = Load(mode, job.request, pool)
                state["mode"] = mode if mode == "alone" or load is not None else "skip"
                for _ in range(block):
                    sim.step()
                    n += 1
                    time.sleep(pace_s)
                if load is not None:
                    load.end()
                    plans[mode] += load.plans
        finally:
            sim.close()
    finally:
        pool.shutdown()
        cls.tick, cls._solve = tick, own_solve  # type: ignore[method-assign]
    return {"ticks": ticks, "plans": plans}


def stats(ms: list[float]) -> dict[str, Any]:
    a = np.asarray(ms)
    if not len(a):
        return {"ticks": 0}
    return {"ticks": len(a), "mean_ms": round(float(a.mean()), 2),
            **{f"p{q}_ms": round(float(np.percentile(a, q)), 2) for q in (50, 90, 99)},
            "max_ms": round(float(a.max()), 1),
            "over_25ms": round(float((a > 25.0).mean()), 4)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="warehouse6")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--seconds", type=float, default=120.0, help="simulated seconds per seed")
    ap.add_argument("--block-steps", type=int, default=40)
    ap.add_argument("--pace-ms", type=float, default=25.0,
                    help="wall time slept after each step, as a control loop waits for "
                         "its next tick (the planner thread has the GIL meanwhile)")
    ap.add_argument("--one-core", action="store_true",
                    help="pin this process and its planner process to one CPU")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "plan_isolation.json")
    args = ap.parse_args()
    if args.block_steps < 1:
        ap.error(f"--block-steps: {args.block_steps} is not a positive number of steps")
    path = _scenario_path(args.scenario)
    if args.one_core:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    all_ticks: dict[str, list[float]] = {m: [] for m in MODES}
    plans = dict.fromkeys(MODES, 0)
    for seed in args.seeds:
        print(f"seed {seed} ...", flush=True)
        out = run(path, seed, args.seconds, args.block_steps, args.pace_ms / 1e3)
        for m in MODES:
            all_ticks[m] += out["ticks"][m]
            plans[m] += out["plans"][m]
    rows = {m: {**stats(all_ticks[m]), "background_plans": plans[m]} for m in MODES}
    alone = rows["alone"].get("p50_ms")
    print(f"{'plan made':<10} {'ticks':>6} {'plans':>6} {'p50 ms':>7} {'p90 ms':>7} "
          f"{'p99 ms':>7} {'max ms':>7} {'p50 x':>6}")
    for m, r in rows.items():
        ratio = round(r["p50_ms"] / alone, 2) if alone and r.get("p50_ms") else None
        r["p50_vs_alone"] = ratio
        print(f"{m:<10} {r['ticks']:>6} {r['background_plans']:>6} {r.get('p50_ms')!s:>7} "
              f"{r.get('p90_ms')!s:>7} {r.get('p99_ms')!s:>7} {r.get('max_ms')!s:>7} "
              f"{ratio!s:>6}")
    result = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "scenario": args.scenario, "seeds": args.seeds, "seconds": args.seconds,
        "block_steps": args.block_steps, "pace_ms": args.pace_ms, "one_core": args.one_core,
        "machine": {"cpus": len(os.sched_getaffinity(0)), "python": platform.python_version(),
                    "platform": platform.platform()},
        "modes": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
