"""What a robot's control tick costs, in CPU time: all ticks, the ticks of an escape
from a moving object, and the moving-object check (``mover_keep_out``) alone.

    .venv/bin/python benchmarks/tick_cost.py [--scenario warehouse6] [--seeds 1 2] \
        [--seconds 160] [--out benchmarks/results/tick_cost.json]

Runs the scenario in process (``nrobotic.platform.simrun``, simulated time advanced by
hand, one seed per run) and times every robot's ``tick`` and ``mover_keep_out`` with
``time.process_time`` (CPU time of the process: the planner runs inline there, and a
tick that plans is counted with its plan). In a robot process at ``--time-scale K``
a tick must take under 50/K ms of wall time (docs/architecture.md, "Time scale and
load"). The plans are bounded by wall time, so two runs of one seed differ a little.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent


def run(path: Path, seed: int, seconds: float) -> dict[str, list[float]]:
    from nrobotic.planner.scenario import load_scenario
    from nrobotic.platform.simrun import FleetSim
    from nrobotic.robots import agent as agent_mod

    times: dict[str, list[float]] = {"tick": [], "escape_tick": [], "keep_out": []}
    cls = agent_mod.RobotAgent
    tick, keep_out = cls.tick, cls.mover_keep_out

    def timed_keep_out(self: Any, *a: Any, **k: Any) -> Any:
        t0 = time.process_time()
        out = keep_out(self, *a, **k)
        times["keep_out"].append((time.process_time() - t0) * 1e3)
        return out

    def timed_tick(self: Any, dt: float) -> None:
        t0 = time.process_time()
        tick(self, dt)
        ms = (time.process_time() - t0) * 1e3
        times["tick"].append(ms)
        if self._escaping:
            times["escape_tick"].append(ms)

    cls.tick, cls.mover_keep_out = timed_tick, timed_keep_out  # type: ignore[method-assign]
    try:
        sim = FleetSim(load_scenario(path), seed=seed)
        try:
            sim.run(seconds)
        finally:
            sim.close()
    finally:
        cls.tick, cls.mover_keep_out = tick, keep_out  # type: ignore[method-assign]
    return times


def stats(xs: list[float]) -> dict[str, float | int]:
    if not xs:
        return {"n": 0}
    a = np.asarray(xs)
    return {"n": len(a), "mean_ms": round(float(a.mean()), 3),
            "p50_ms": round(float(np.percentile(a, 50)), 3),
            "p90_ms": round(float(np.percentile(a, 90)), 3),
            "p99_ms": round(float(np.percentile(a, 99)), 3),
            "max_ms": round(float(a.max()), 3)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="warehouse6")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--seconds", type=float, default=160.0)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "tick_cost.json")
    args = ap.parse_args(argv)
    from nrobotic.cli import _bundled_dir

    path = Path(args.scenario)
    if not path.exists():
        path = Path(str(_bundled_dir().joinpath(f"{args.scenario}.json")))
    rows = []
    total: dict[str, list[float]] = {"tick": [], "escape_tick": [], "keep_out": []}
    for seed in args.seeds:
        times = run(path, seed, args.seconds)
        for k, v in times.items():
            total[k] += v
        row = {"seed": seed, **{k: stats(v) for k, v in times.items()}}
        rows.append(row)
        print(f"seed {seed}: tick {row['tick']}, escape tick {row['escape_tick']}",
              file=sys.stderr)
    import nrobotic

    out = {
        "command": "benchmarks/tick_cost.py " + " ".join(argv if argv is not None
                                                         else sys.argv[1:]),
        "scenario": args.scenario, "seconds": args.seconds,
        "code": str(Path(nrobotic.__file__).resolve().parent),
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "runs": rows, "all": {k: stats(v) for k, v in total.items()},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out["all"], indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
