"""Runtime figures with 1, 4, 8 and 16 robots running at once on this machine.

    .venv/bin/python benchmarks/runtime_scaling.py [--robots 1 4 8 16] [--time-scale 2]

Each run is a real ``nrobotic launch`` (router, coordinator, one process per robot):
robots start on a ring of radius 32 m around the centre of an 80 m square and each drives
to the point of the ring opposite its start; four hidden boxes lie across the ring's
inside, so robots sense them, stop, report and replan. Measured per run:

* replan latency: from the sensor sweep that first showed the blocking object (or the
  coordinator's replan request) to the new path being published, in simulated seconds
  (it includes braking to a stop and the ``confirm_s`` wait), and the planner's compute
  time (wall-clock ms);
* pose latency: from a robot's pose stamp to its arrival in another process through the
  router, wall-clock ms;
* CPU (percent of one core) and peak resident memory of each robot process, its
  planner process included (the sum of the two).

Writes ``benchmarks/results/runtime_scaling.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

from nrobotic.planner.scenario import parse_scenario
from nrobotic.platform.launch import LaunchOptions, launch
from nrobotic.platform.reader import decode_run, read_recording

HERE = Path(__file__).resolve().parent


def ring_scenario(n: int) -> dict[str, Any]:
    robots, missions = [], []
    for k in range(n):
        a = 2 * math.pi * k / max(n, 1) + 0.1
        sx, sy = 40 + 32 * math.cos(a), 40 + 32 * math.sin(a)
        robots.append({"id": f"r{k + 1}", "start": [round(sx, 3), round(sy, 3)],
                       "radius": 0.5, "max_speed": 2.0})
        missions.append({"robot": f"r{k + 1}",
                         "goal": [round(80 - sx, 3), round(80 - sy, 3)]})
    hidden = [
        {"polygon": [[cx - 2, cy - 2], [cx + 2, cy - 2], [cx + 2, cy + 2], [cx - 2, cy + 2]]}
        for cx, cy in ((28, 28), (52, 28), (52, 52), (28, 52))
    ]
    return {"name": f"ring{n}", "bounds": [0, 0, 80, 80], "hidden_obstacles": hidden,
            "robots": robots, "missions": missions}


def run(n: int, scale: float, work: Path) -> dict[str, Any]:
    doc = ring_scenario(n)
    path = work / f"ring{n}.json"
    path.write_text(json.dumps(doc))
    scenario = parse_scenario(doc, str(path))
    t0 = time.monotonic()
    summary = launch(path, scenario, LaunchOptions(
        time_scale=scale, timeout_s=600.0, run_dir=work / "runs", progress=False,
        summary=work / f"ring{n}-summary.json",
    ))
    if summary.get("interrupted"):  # stopped by a signal: so is the benchmark
        raise SystemExit("the launch was interrupted: benchmark stopped")
    wall = time.monotonic() - t0
    events = [e for evs in decode_run(read_recording(Path(summary["recording"]))).data
              .events.values() for e in evs]
    rt = summary["runtime"]
    robots = {k: v for k, v in rt["processes"].items() if k.startswith("robot-")}
    cpu = [v["cpu_percent"] for v in robots.values()]
    rss = [v["rss_mb"] for v in robots.values()]
    return {
        "robots": n,
        "ok": summary["ok"],
        "succeeded": sum(1 for r in summary["robots"] if r["outcome"] == "succeeded"),
        "wall_s": round(wall, 1),
        "replans": sum(r["replans"] for r in summary["robots"]),
        # why the robots replanned, and why any failed (from the recorded events)
        "replan_reasons": dict(Counter(e.reason for e in events
                                       if e.kind == "replanning").most_common()),
        "failures": [f"{r['id']}: {r['reason']}" for r in summary["robots"]
                     if r["outcome"] != "succeeded"],
        "replan_latency_s": rt["replan_latency_s"],
        "replan_compute_ms": rt["replan_compute_ms"],
        "pose_latency_ms": rt["pose_latency_ms"],
        "pose_gap_s": rt.get("pose_gap_s"),
        "robot_cpu_percent_mean": round(statistics.fmean(cpu), 1) if cpu else None,
        "robot_cpu_percent_max": max(cpu) if cpu else None,
        "robot_rss_mb_mean": round(statistics.fmean(rss), 1) if rss else None,
        "robot_rss_mb_max": max(rss) if rss else None,
        "coordinator": rt["processes"].get("coordinator"),
        "min_robot_clearance": min(
            (r["min_robot_clearance"] for r in summary["robots"]
             if r["min_robot_clearance"] is not None), default=None),
        "min_obstacle_clearance": min(
            (r["min_obstacle_clearance"] for r in summary["robots"]
             if r["min_obstacle_clearance"] is not None), default=None),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 4, 8, 16])
    ap.add_argument("--time-scale", type=float, default=2.0)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "runtime_scaling.json")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.robots:
            print(f"{n} robots ...", file=sys.stderr, flush=True)
            row = run(n, args.time_scale, Path(tmp))
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    result = {
        "command": " ".join(sys.argv),
        "machine": {"uname": platform.uname()._asdict(), "python": sys.version},
        "time_scale": args.time_scale,
        "runs": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(f"{'robots':>6} {'ok':>5} {'replans':>7} {'replan s p50/p99':>17} "
          f"{'plan ms p50/p99':>16} {'pose ms p50/p99':>16} {'cpu %':>6} {'rss MB':>7}")
    for r in rows:
        rl, pc, pl = r["replan_latency_s"], r["replan_compute_ms"], r["pose_latency_ms"]
        print(f"{r['robots']:>6} {r['succeeded']:>2}/{r['robots']:<2} {r['replans']:>7} "
              f"{rl['p50']!s:>8}/{rl['p99']!s:<8} {pc['p50']!s:>7}/{pc['p99']!s:<8} "
              f"{pl['p50']!s:>7}/{pl['p99']!s:<8} {r['robot_cpu_percent_mean']!s:>6} "
              f"{r['robot_rss_mb_mean']!s:>7}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
