"""One robot of a recorded run, replayed in process open-loop, to trace what it did.

    .venv/bin/python benchmarks/replay_robot.py SOURCE --robot r5 --release 49.5 \
        --until 53 [--seeds 1 2 3 4] [--late-escape-ticks K] [--out FILE]
    .venv/bin/python benchmarks/replay_robot.py RUN.mcap --robot r5 --until 53 \
        --extract benchmarks/replays/CASE.json.gz

SOURCE is a recording (``.mcap``) or a case extracted from one (``--extract``: the
scenario, the robot's own poses and the last path it was given, and what the other
robots published: poses, paths, moving-object tracks; small enough to keep in the
repository, where the recording is not kept).

The robot's agent runs alone on the in-memory bus, simulated time stepped as in
``nrobotic.platform.simrun``. Until ``--release`` it is put, at every control tick, where
the recording has it (position, heading, velocity): its own sensors sense the ground
truth from there, with its own noise (``--seeds``), so its tracks, lanes and map grow as
they did in the run, near enough; the other robots' messages are published as recorded,
at their recorded times. At ``--release`` it takes the last path recorded for it before
then and drives itself to ``--until``. Printed and written per seed: the smallest gap to
each moving object's true shape, contacts (a gap under 0), and the ways out it chose
while getting out of a moving object's way (time, target, or "path").
"""

from __future__ import annotations

import argparse
import bisect
import gzip
import json
import math
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import Point

HERE = Path(__file__).resolve().parent
LEAVES = ("pose", "path", "movers")


def extract(mcap: Path, robot: str, until: float) -> dict[str, Any]:
    """The case of ``robot`` in the recording ``mcap``, messages up to ``until`` s."""
    from nrobotic.keys import Keys
    from nrobotic.platform.reader import read_recording
    from nrobotic.platform.recorder import META_RUN, META_SCENARIO

    rec = read_recording(mcap)
    meta = rec.metadata.get(META_RUN, {})
    scn = rec.metadata.get(META_SCENARIO, {})
    if not meta.get("epoch_ns", "").isdigit() or "json" not in scn:
        raise SystemExit(f"{mcap}: the recording holds no run epoch or scenario to replay")
    epoch_ns = int(meta["epoch_ns"])
    keys = Keys(meta.get("fleet") or "default")
    own: list[dict[str, Any]] = []
    paths: list[dict[str, Any]] = []
    other: list[list[Any]] = []
    for m in rec.messages:
        topic = m.channel.topic
        who = keys.robot_id_of(topic) if topic.startswith(f"{keys.prefix}/robots/") else None
        leaf = topic.rsplit("/", 1)[-1]
        if who is None or leaf not in LEAVES or topic != keys.robot(who, leaf):
            continue
        d = json.loads(bytes(m.data))
        t = (int(d["stamp_ns"]) - epoch_ns) / 1e9
        if t > until:
            continue
        d["t"] = round(t, 6)
        if who != robot:
            other.append([who, leaf, d])
        elif leaf == "pose":
            own.append(d)
        elif leaf == "path":
            paths.append(d)
    if not own:
        raise SystemExit(f"{mcap}: no pose of robot {robot!r} in the recording")
    own.sort(key=lambda d: d["t"])
    other.sort(key=lambda e: e[2]["t"])
    return {"source": mcap.name, "robot": robot, "until": until,
            "scenario": json.loads(scn["json"]), "own": own, "paths": paths, "other": other}


def load_case(source: Path, robot: str, until: float) -> dict[str, Any]:
    if source.suffix == ".mcap":
        return extract(source, robot, until)
    with gzip.open(source, "rt") as f:
        case: dict[str, Any] = json.load(f)
    if case["robot"] != robot:
        raise SystemExit(f"{source}: the case is of robot {case['robot']!r}, not {robot!r}")
    return case


def replay(case: dict[str, Any], release: float, until: float, seed: int,
           late: int = 1) -> dict[str, Any]:
    """One open-loop replay (module docstring); what it measured."""
    from nrobotic.messages import MapMsg, decode
    from nrobotic.planner.scenario import parse_scenario
    from nrobotic.platform.simrun import DT, FleetSim
    from nrobotic.robots.groundtruth import GroundTruth

    raw = dict(case["scenario"])
    rid = case["robot"]
    raw["robots"] = [r for r in raw["robots"] if r["id"] == rid]
    raw["missions"] = [m for m in raw.get("missions", []) if m.get("robot") == rid]
    scn = parse_scenario(raw, "replayed case")
    movers = GroundTruth(scn).dynamic
    sim = FleetSim(scn, seed=seed, late_escape_ticks=late)
    maps: list[MapMsg] = []
    sim.bus.subscribe(sim.keys.map, lambda _k, p: maps.append(decode(MapMsg, p)))
    agent = sim.agents[0]
    own = case["own"]
    times = [d["t"] for d in own]
    paths = [p for p in case["paths"] if p["t"] <= release]
    other = case["other"]
    k, n = 0, 0
    gaps = {m.spec.id: math.inf for m in movers}
    contacts: list[dict[str, Any]] = []
    ways: list[list[Any]] = []
    last_way = None
    released = False
    released_at: list[float] = []
    try:
        while sim.clock.now_s() < until - 1e-9:
            t = sim.clock.now_s() + DT
            while k < len(other) and other[k][2]["t"] <= t:
                who, leaf, d = other[k]
                k += 1
                msg = dict(d)
                msg.pop("t")
                msg["stamp_ns"] = sim.clock.epoch_ns + int(d["t"] * 1e9)
                sim.bus.put(sim.keys.robot(who, leaf), json.dumps(msg).encode())
            if t < release:
                d = own[max(bisect.bisect_right(times, t) - 1, 0)]
                r = agent.robot
                r.x, r.y, r.theta, r.vx, r.vy = d["x"], d["y"], d["theta"], d["vx"], d["vy"]
            elif not released:
                released = True
                if not paths or agent.mission is None:
                    raise SystemExit(f"robot {rid}: no path recorded before {release} s")
                agent._adopt(np.asarray(paths[-1]["points"], dtype=float), "replayed", 0.0,
                             "the path recorded before the release", agent.map_msg)
                # on from where the robot is on it (the path may begin far behind)
                agent.follower.rejoin(agent.robot.x, agent.robot.y)
                released_at = [round(agent.robot.x, 3), round(agent.robot.y, 3)]
            sim.step()
            n += 1
            if n % 10 == 0:
                sim.coord.tick()
            if not released:
                continue
            here = Point(agent.robot.x, agent.robot.y)
            for m in movers:
                gap = float(here.distance(m.shape_at(t))) - agent.radius
                if gap < gaps[m.spec.id]:
                    gaps[m.spec.id] = gap
                if gap < 0 and not any(c["other"] == m.spec.id for c in contacts):
                    contacts.append({"other": m.spec.id, "t": round(t, 2),
                                     "x": round(agent.robot.x, 2), "y": round(agent.robot.y, 2)})
            e = agent.last_escape
            way = None
            if agent.escaping and e is not None:
                way = "path" if e.target is None else [round(float(v), 1) for v in e.target]
            if way is not None and way != last_way:
                ways.append([round(t, 2), way])
            last_way = way
        end = [round(agent.robot.x, 3), round(agent.robot.y, 3)]
        others = sorted(k for k, _ in agent.live_others())
        epoch = sim.clock.epoch_ns
        events = [[round((e.stamp_ns - epoch) / 1e9, 2), e.kind, e.reason]
                  for e in sim.data.events.get(rid, [])]
        # each discovered object: when it came onto the map and when it left it
        discovered: dict[str, list[float | None]] = {}
        for m in maps:
            at = round((m.stamp_ns - epoch) / 1e9, 2)
            ids = {o.id for o in m.obstacles if o.source == "discovered"}
            for oid in ids:
                discovered.setdefault(oid, [at, None])
            for oid, span in discovered.items():
                if oid not in ids and span[1] is None:
                    span[1] = at
    finally:
        sim.close()
    return {"seed": seed, "late_escape_ticks": late, "released_at": released_at,
            "end": end, "others_known": others, "events": events,
            "discovered": [[oid, *span] for oid, span in discovered.items()],
            "least_gap_m": {key: round(v, 3) for key, v in gaps.items()},
            "contacts": contacts, "ways_out": ways}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("source", type=Path, help="a recording (.mcap) or a case (.json.gz)")
    ap.add_argument("--robot", required=True)
    ap.add_argument("--release", type=float, default=None,
                    help="simulated second from which the robot drives itself")
    ap.add_argument("--until", type=float, required=True, help="simulated second to stop at")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--late-escape-ticks", type=int, default=1, metavar="K")
    ap.add_argument("--extract", type=Path, default=None, metavar="CASE.json.gz",
                    help="write the case to this file instead of replaying")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    if not a.source.exists():
        ap.error(f"source {a.source}: no such file")
    case = load_case(a.source, a.robot, a.until)
    if a.extract is not None:
        a.extract.parent.mkdir(parents=True, exist_ok=True)
        with gzip.open(a.extract, "wt") as f:
            json.dump(case, f, separators=(",", ":"))
        print(f"{a.extract}: {len(case['own'])} poses of {a.robot}, "
              f"{len(case['other'])} messages of the others, up to {a.until} s")
        return 0
    if a.release is None:
        ap.error("--release is required to replay")
    if not case["own"][0]["t"] <= a.release < a.until <= case["until"]:
        ap.error(f"--release {a.release} and --until {a.until} must lie in the case's "
                 f"{case['own'][0]['t']:.1f}-{case['until']:.1f} s, release first")
    results = []
    for i, seed in enumerate(a.seeds, 1):
        r = replay(case, a.release, a.until, seed, a.late_escape_ticks)
        results.append(r)
        gaps = ", ".join(f"{key} {v:+.2f} m" for key, v in r["least_gap_m"].items())
        ways = " ".join(f"{t}:{w}" for t, w in r["ways_out"][:8])
        print(f"[{i}/{len(a.seeds)}] seed {seed}: least gap {gaps}; "
              f"{len(r['contacts'])} contact(s); ways out {ways}", flush=True)
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps({
            "command": "benchmarks/replay_robot.py " + " ".join(sys.argv[1:] if argv is None
                                                                 else argv),
            "source": case["source"], "robot": a.robot, "release": a.release,
            "until": a.until, "python": platform.python_version(), "runs": results,
            "contacts": sum(len(r["contacts"]) for r in results),
        }, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
