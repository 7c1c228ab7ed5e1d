"""How well the robots track a moving object: the velocity error of their tracks.

    .venv/bin/python benchmarks/tracking.py [--scenario warehouse6] [--seeds 2 8] \
        [--seconds 50]

Runs the scenario in process (``nrobotic.platform.simrun``, one seed per run) and, at
every control tick, compares each robot's own tracks that lie within 3.5 m of a moving
object's true centre and were seen in the last 0.3 s with that object's true motion:
the velocity error (m/s) of the *known* tracks (the ones the robots act on as known
motion) and of all of them, and the position error of the known ones (their centres
lie on the face turned to the robot, so about the object's radius off). Writes
``benchmarks/results/tracking.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent


def run(path: Path, seed: int, seconds: float) -> dict[str, list[float]]:
    from nrobotic.planner.scenario import load_scenario
    from nrobotic.platform.simrun import FleetSim
    from nrobotic.robots.groundtruth import GroundTruth

    scn = load_scenario(path)
    movers = GroundTruth.from_scenario(scn).dynamic
    sim = FleetSim(scn, seed=seed)
    out: dict[str, list[float]] = {"known_vel": [], "all_vel": [], "known_pos": []}
    n = 0
    try:
        while sim.clock.now_s() < seconds and not sim.data.all_missions_done(sim.ids):
            sim.step()
            n += 1
            if n % 10 == 0:
                sim.coord.tick()
            for a in sim.agents:
                t = a.sim_s()
                for m in movers:
                    c = m.position(t)
                    v = (m.position(t + 0.01) - m.position(t - 0.01)) / 0.02
                    for trk in a.tracks.tracks:
                        if t - trk.last_seen > 0.3:
                            continue
                        pos = float(np.linalg.norm(trk.at(t) - c))
                        if pos >= 3.5:
                            continue
                        err = float(np.linalg.norm(trk.velocity - v))
                        out["all_vel"].append(err)
                        if trk.known:
                            out["known_vel"].append(err)
                            out["known_pos"].append(pos)
    finally:
        sim.close()
    return out


def stats(x: list[float]) -> dict[str, Any]:
    if not x:
        return {"n": 0}
    a = np.asarray(x)
    return {"n": len(a), "median": round(float(np.median(a)), 3),
            "p90": round(float(np.percentile(a, 90)), 3),
            "frac_over_1.5": round(float(np.mean(a > 1.5)), 3)}


def main() -> int:
    from nrobotic.cli import _bundled_dir

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="warehouse6")
    ap.add_argument("--seeds", type=int, nargs="+", default=[2, 8])
    ap.add_argument("--seconds", type=float, default=50.0)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "tracking.json")
    args = ap.parse_args()
    p = Path(args.scenario)
    path = p if p.exists() else Path(str(_bundled_dir().joinpath(f"{args.scenario}.json")))
    pooled: dict[str, list[float]] = {"known_vel": [], "all_vel": [], "known_pos": []}
    for seed in args.seeds:
        got = run(path, seed, args.seconds)
        for k in pooled:
            pooled[k] += got[k]
        print(f"seed {seed}: known tracks' velocity error {stats(got['known_vel'])}", flush=True)
    result = {
        "command": "benchmarks/tracking.py " + " ".join(sys.argv[1:]),
        "machine": {"python": platform.python_version(), "machine": platform.machine()},
        "scenario": path.stem, "seeds": args.seeds, "seconds": args.seconds,
        "known_velocity_error_m_s": stats(pooled["known_vel"]),
        "all_velocity_error_m_s": stats(pooled["all_vel"]),
        "known_position_error_m": stats(pooled["known_pos"]),
    }
    print(json.dumps(result, indent=1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
