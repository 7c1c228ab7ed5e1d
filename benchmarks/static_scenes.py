"""What a robot does in scenes without moving objects: replans, yields, clearance, time.

    .venv/bin/python benchmarks/static_scenes.py [--scenario fig10_unknown fig11_partial] \
        [--seeds 3]

Runs each scenario in process (``nrobotic.platform.simrun``, one seed per run, which
seeds the sensors' noise) and reports per robot run its outcome, its replans, how often
it yielded ("yielding" events: to a moving object or a robot; a scene without moving
objects and with one robot has neither, so each is a phantom: a static object taken
for a moving one), its smallest clearance to obstacles and its time. Writes
``benchmarks/results/static_scenes.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from moving_objects import _scenario_path  # noqa: E402


def run(path: Path, seed: int) -> list[dict[str, Any]]:
    from nrobotic.planner.scenario import load_scenario
    from nrobotic.platform.simrun import FleetSim

    sim = FleetSim(load_scenario(path), seed=seed)
    try:
        summary = sim.run(600)
    finally:
        sim.close()
    out = []
    for r in summary["robots"]:
        events = sim.data.events.get(r["id"], [])
        out.append({
            "id": r["id"], "seed": seed, "outcome": r["outcome"], "replans": r["replans"],
            "yields": sum(e.kind == "yielding" for e in events),
            "min_obstacle_clearance": r["min_obstacle_clearance"],
            "duration_s": r.get("duration_s"),
        })
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", nargs="+", default=["fig10_unknown", "fig11_partial"])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "static_scenes.json")
    args = ap.parse_args()
    results: dict[str, Any] = {
        "command": "benchmarks/static_scenes.py " + " ".join(sys.argv[1:]),
        "machine": {"python": platform.python_version(), "machine": platform.machine()},
        "scenarios": {},
    }
    for name in args.scenario:
        path = _scenario_path(name)
        rows = [r for seed in range(1, args.seeds + 1) for r in run(path, seed)]
        for r in rows:
            print(f"{path.stem} seed {r['seed']} {r['id']}: {r['outcome']}, "
                  f"{r['replans']} replans, {r['yields']} yields, clearance "
                  f"{r['min_obstacle_clearance']:.2f} m, {r['duration_s']} s", flush=True)
        results["scenarios"][path.stem] = rows
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
