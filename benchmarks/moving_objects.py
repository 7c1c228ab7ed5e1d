"""How often moving objects (and, dodging them, shelves or other robots) reach a robot.

    .venv/bin/python benchmarks/moving_objects.py [--seeds 12] [--process 4] \
        [--scenario crossing4 warehouse6] [--time-scale 5]

For each scenario (a bundled name or a JSON file):

* ``--seeds N`` in-process runs (``nrobotic.platform.simrun``: the coordinator and every
  agent on the in-memory bus, simulated time stepped by hand; one seed per run, which
  seeds the sensors' noise), two at a time;
* ``--agent-option KEY=VALUE`` (repeatable; in process only) sets an ``AgentOptions``
  field of every robot, the value read as JSON (``lane_extend=false``), to measure what
  one rule does;
* ``--process K`` real ``nrobotic launch`` runs (router, coordinator, one process per
  robot over Zenoh on loopback, ``--time-scale``), one at a time; not recorded unless
  ``--record`` (a plain ``nrobotic launch`` records, with a recorder process on the
  same cores); ``--keep-runs DIR`` keeps each run's folder (its recording, logs, plot)
  to trace a contact;
* ``--from-runs DIR...`` no runs, but the totals of launches made already (``nrobotic
  launch SCENARIO --runs-dir DIR``, by hand or in a loop), read from their run folders'
  summaries; with their recordings, also what the plans after each mission's first
  added to the robots' ways, by the kind of their reason (``plan_extra_m_by_reason``:
  where the distance over the first plan's went), the robots' yields by the kind
  of their reason (``yields_by_reason``), the false objects: discovered objects on
  the last map that lie on no hidden object of the scenario (``false_objects``), and
  the objects robots reported gone, each with whether it lay on a hidden object
  (``cleared_objects``; ``cleared_objects_on_hidden`` in the totals), and the plans
  taken crossing the lanes because the way round them was too long
  (``lane_detours_declined``; in process too).

Per robot run: the outcome and the smallest clearance (metres between discs and the real
objects, from every recorded pose) to static objects (known and hidden), to moving
objects and to other robots, and what keeping clear cost (time, distance against the
exact optimum with full knowledge); per run, every contact (what, when, how deep, the
robot's last event before it). A robot run is *clear* when all three are >= 0. In
process, also the fleet's CPU per robot (percent of one core at 1x simulated time;
``sim_cpu_percent_per_robot``); as processes, each robot process's. Writes
``benchmarks/results/moving_objects.json`` with every run and the totals.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import itertools
import json
import platform
import re
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
KINDS = ("min_static_clearance", "min_moving_clearance", "min_robot_clearance")


def _scenario_path(name: str) -> Path:
    """A scenario file, or a bundled scenario's bare name."""
    from nrobotic.cli import _bundled_dir

    p = Path(name)
    if p.exists():
        return p.resolve()
    return Path(str(_bundled_dir().joinpath(f"{name}.json")))


def _gap(r: dict[str, Any], k: str) -> float:
    """A robot run's clearance ``k``; none (a lone robot has no other robot) is no contact."""
    return float("inf") if r[k] is None else float(r[k])


def _robots(summary: dict[str, Any]) -> list[dict[str, Any]]:
    return [
        {"id": r["id"], "outcome": r["outcome"], "reason": r.get("reason"),
         **{k: r[k] for k in KINDS},
         "duration_s": r.get("duration_s"), "distance": r.get("distance"),
         "optimum": r.get("optimum"), "replans": r.get("replans")}
        for r in summary["robots"]
    ]


def in_process(path: str, seed: int, late_escape_ticks: int = 1,
               options: dict[str, Any] | None = None) -> dict[str, Any]:
    from nrobotic.planner.scenario import load_scenario
    from nrobotic.platform.rundata import summarize
    from nrobotic.platform.simrun import FleetSim
    from nrobotic.robots.agent import AgentOptions

    t0 = time.perf_counter()
    sim = FleetSim(load_scenario(Path(path)), seed=seed, late_escape_ticks=late_escape_ticks)
    try:
        for agent in sim.agents if options else []:
            agent.opts = AgentOptions.model_validate({**agent.opts.model_dump(), **(options or {})})
        c0 = time.process_time()
        summary = sim.run(600)
        c1 = time.process_time()
        summarize(sim.scenario, sim.data, sim.clock.epoch_ns, sim.ids)  # what the summary cost
        cpu_s = (c1 - c0) - (time.process_time() - c1)
        robot_s = sim.clock.now_s() * len(sim.agents)
        hidden = _hidden(sim.scenario)
        epoch = sim.clock.epoch_ns
        objects = {
            "false_objects": _false_on(sim.data.map, hidden),
            "cleared_objects": _cleared(
                [(e.detail["obstacle"], e.robot_id, (e.stamp_ns - epoch) / 1e9,
                  e.detail["polygon"]) for evs in sim.data.events.values() for e in evs
                 if e.kind == "obstacle_cleared"], hidden),
            "lane_detours_declined": _declined(sim.data.events),
        }
    finally:
        sim.close()
    return {"seed": seed, "wall_s": round(time.perf_counter() - t0, 1),
            "robots": _robots(summary), "contacts": summary.get("contacts"), **objects,
            # the fleet's CPU (agents and coordinator, in this one process, the run's
            # summary left out) per robot, percent of one core at 1x simulated time
            "sim_cpu_percent_per_robot": round(100.0 * cpu_s / robot_s, 2) if robot_s else None}


def as_processes(path: Path, scale: float, k: int, record: bool = False,
                 keep: Path | None = None) -> dict[str, Any]:
    from nrobotic.planner.scenario import load_scenario
    from nrobotic.platform.launch import LaunchOptions, launch

    with contextlib.ExitStack() as stack:
        if keep is None:
            work = Path(stack.enter_context(tempfile.TemporaryDirectory()))
        else:  # the run's folder (logs, recording, plot) kept for tracing
            work = keep / f"{path.stem}-run{k}"
            work.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        summary = launch(path, load_scenario(path), LaunchOptions(
            time_scale=scale, timeout_s=600, run_dir=work, auto_record=record,
            progress=False))
        if summary.get("interrupted"):  # stopped by a signal: so is the benchmark
            raise SystemExit("the launch was interrupted: benchmark stopped")
    return _process_run(summary, k, round(time.perf_counter() - t0, 1),
                        str(work) if keep is not None else None)


def _process_run(summary: dict[str, Any], k: int, wall_s: float | None,
                 run_dir: str | None) -> dict[str, Any]:
    """One process run's entry, from its launch summary."""
    procs = summary.get("runtime", {}).get("processes", {})
    robots_cpu = [p["cpu_percent"] for n, p in procs.items()
                  if n.startswith("robot-") and p.get("cpu_percent") is not None]
    return {"run": k, "wall_s": wall_s,
            "robots": _robots(summary),
            # the machine's load: CPU per process, percent of one core over the run
            "robot_cpu_percent_mean": (round(sum(robots_cpu) / len(robots_cpu), 1)
                                       if robots_cpu else None),
            # how long robots' control loops stalled (simulated s between poses)
            "pose_gap_s": summary.get("runtime", {}).get("pose_gap_s"),
            # how long replans took: from what caused them to the path, and computing
            "replan_latency_s": summary.get("runtime", {}).get("replan_latency_s"),
            "replan_compute_ms": summary.get("runtime", {}).get("replan_compute_ms"),
            "cpu_percent": {n: p.get("cpu_percent") for n, p in procs.items()},
            "contacts": summary.get("contacts"),
            "run_dir": run_dir}


def _reason_kind(reason: str) -> str:
    """A plan's reason without the robot, obstacle and figures it names."""
    reason = re.sub(r"\b(robot|obstacle) [^\s:,;]+", r"\1 X", reason)
    return re.sub(r"\d+(\.\d+)?", "N", reason)


@functools.lru_cache(maxsize=1)
def _decoded(recording: Path) -> Any:
    """A recording read and decoded (``nrobotic.platform.reader.decode_run``), kept for
    the next reader of the same file."""
    from nrobotic.platform.reader import decode_run, read_recording

    return decode_run(read_recording(recording))


def plan_extras(
    recording: Path,
) -> tuple[dict[str, list[float]], dict[str, float], dict[str, int]]:
    """How much each plan after a mission's first added to the way left (the new path's
    length less that of the plan it replaced, from where the new one starts), metres,
    listed by the kind of its reason; each robot's first plan's length (of its
    mission's, if it had one); and how many times the robots yielded, by the kind of
    the reason (holding for a robot, holding on for it rather than a long detour, a
    moving object near...). A robot's distance is its first plan's length, plus the
    extras, plus what it drove off its paths (out of moving objects' ways, braking)."""
    from shapely.geometry import LineString, Point

    run = _decoded(recording)
    out: dict[str, list[float]] = {}
    first: dict[str, float] = {}
    for rid, plans in run.data.plans.items():
        if not plans or len({p.mission_id for p in plans}) != 1:
            continue  # one mission per robot: else the split is not the robot's distance
        first[rid] = plans[0].length
        for a, b in itertools.pairwise(plans):
            line, start = LineString(a.points), Point(b.points[0])
            left = line.length - line.project(start) + line.distance(start)
            out.setdefault(_reason_kind(b.reason), []).append(round(b.length - left, 2))
    yields = Counter(_reason_kind(e.reason) for events in run.data.events.values()
                     for e in events if e.kind == "yielding")
    return out, first, dict(yields.most_common())


def _hidden(scenario: Any) -> list[Any]:
    """The scenario's hidden objects, grown by 0.5 m."""
    return [o.geometry().buffer(0.5) for o in scenario.hidden_obstacles]


def _false_on(last: Any, hidden: list[Any]) -> list[dict[str, Any]]:
    import shapely
    from shapely.geometry import Polygon

    out = []
    for o in [] if last is None else last.obstacles:
        g = Polygon(o.polygon)
        if o.source == "discovered" and not any(g.intersects(h) for h in hidden):
            out.append({"id": o.id, "bounds": [round(v, 1) for v in shapely.bounds(g)],
                        "reported_by": list(o.reported_by)})
    return out


def _cleared(gone: list[tuple[str, str, float, Any]], hidden: list[Any]) -> list[dict[str, Any]]:
    """``(id, robot, simulated s, outline)`` of each object reported gone, as listed."""
    from shapely.geometry import Polygon

    return [{"id": oid, "by": by, "stamp_s": round(t, 1),
             "on_hidden": any(Polygon(poly).intersects(h) for h in hidden)}
            for oid, by, t, poly in gone]


def _scenario_of(name: str) -> Any:
    from nrobotic.planner.scenario import load_scenario

    return load_scenario(_scenario_path(name))


def _declined(events: Any) -> list[dict[str, Any]] | None:
    """The plans taken crossing the lanes because the way round them was too long
    (``lane_detour``): robot, the way round's length and the longest allowed, metres;
    None if the run's code does not tell (its "planned" events lack ``lanes_first``).
    (A plan to cross the lanes through their gaps declined so is not told: the robot
    keeps its path.)"""
    planned = [e for evs in events.values() for e in evs if e.kind == "planned"]
    if not any("lanes_first" in e.detail for e in planned):
        return None
    return [{"robot": e.robot_id, "round_m": e.detail["lanes_declined_m"][0],
             "allowed_m": e.detail["lanes_declined_m"][1]}
            for e in planned if "lanes_declined_m" in e.detail]


def lane_detours_declined(recording: Path) -> list[dict[str, Any]] | None:
    """:func:`_declined` of a recorded run."""
    return _declined(_decoded(recording).data.events)


def cleared_objects(recording: Path, scenario: str) -> list[dict[str, Any]]:
    """The discovered objects robots reported gone (they saw free space through them),
    each with whether its outline lies on one of the scenario's hidden objects (within
    0.5 m: a real object taken off the map, found again only when sensed again)."""
    gone = [(r.clears, r.robot_id, r.stamp_ns / 1e9, r.polygon)
            for r in _decoded(recording).reports if r.clears]
    return _cleared(gone, _hidden(_scenario_of(scenario)))


def false_objects(recording: Path, scenario: str) -> list[dict[str, Any]]:
    """The discovered objects on the run's last map that lie on none of the scenario's
    hidden objects (within 0.5 m): a moving object or noise reported as a static one,
    which robots plan round until one of them sees free space through it and it is
    taken off the map (``cleared_objects``)."""
    return _false_on(_decoded(recording).data.map, _hidden(_scenario_of(scenario)))


def _objects_totals(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """False objects left on the last maps, and objects reported gone (how many of
    those lay on a hidden object), over the runs that list them."""
    out: dict[str, Any] = {}
    found = [run["false_objects"] for run in runs if "false_objects" in run]
    if found:
        out["false_objects"] = sum(len(f) for f in found)
        out["runs_with_false_objects"] = sum(1 for f in found if f)
        out["runs_checked_for_false_objects"] = len(found)
    if any("cleared_objects" in run for run in runs):
        gone = [c for run in runs for c in run.get("cleared_objects", [])]
        out["cleared_objects"] = len(gone)
        out["cleared_objects_on_hidden"] = sum(1 for c in gone if c["on_hidden"])
    told = [run["lane_detours_declined"] for run in runs
            if run.get("lane_detours_declined") is not None]
    if told:
        declined = [d for t in told for d in t]
        out["lane_detours_declined"] = len(declined)
        out["lane_detours_declined_round_m_max"] = max(
            (d["round_m"] for d in declined), default=None)
        out["runs_checked_for_lane_detours"] = len(told)
    return out


def _extras_totals(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per kind of reason: plans, the metres they added in all (and their share of all
    added), p90 and most added by one."""
    by: dict[str, list[float]] = {}
    for run in runs:
        for kind, extras in (run.get("plan_extra_m") or {}).items():
            by.setdefault(kind, []).extend(extras)
    total = sum(sum(v) for v in by.values())
    out: dict[str, Any] = {}
    for kind, v in sorted(by.items(), key=lambda kv: -sum(kv[1])):
        v = sorted(v)
        out[kind] = {"plans": len(v), "added_m": round(sum(v), 1),
                     "share": round(sum(v) / total, 3) if total else None,
                     "p90_m": v[int(0.9 * (len(v) - 1))], "max_m": v[-1]}
    return out


def from_runs(dirs: list[Path]) -> list[dict[str, Any]]:
    """Process runs made already (``nrobotic launch ... --runs-dir DIR``), from the
    summaries in their run folders under ``dirs`` (a folder with a ``summary.json``
    and a ``coordinator.log``), in the order of their paths."""
    folders = sorted({f.parent for d in dirs for f in d.rglob("summary.json")
                      if (f.parent / "coordinator.log").exists()})
    runs = []
    for k, folder in enumerate(folders, 1):
        summary = json.loads((folder / "summary.json").read_text())
        run = _process_run(summary, k, None, str(folder))
        recordings = sorted(folder.glob("*.mcap"))
        if recordings:
            extras, first, yields = plan_extras(recordings[0])
            run["plan_extra_m"] = extras
            run["yields"] = yields
            run["false_objects"] = false_objects(recordings[0], str(summary["scenario"]))
            run["cleared_objects"] = cleared_objects(recordings[0], str(summary["scenario"]))
            run["lane_detours_declined"] = lane_detours_declined(recordings[0])
            # the robots' distances: the optimum, the first plans over it, what the
            # plans after added, and what was driven off the paths
            rr = [r for r in summary["robots"] if r["id"] in first and r.get("distance")
                  and r.get("optimum")]
            added = sum(sum(v) for v in extras.values()) if len(rr) == len(first) else None
            if added is not None and rr:
                optimum = sum(float(r["optimum"]) for r in rr)
                firsts = sum(first[r["id"]] for r in rr)
                distance = sum(float(r["distance"]) for r in rr)
                run["distance_split_m"] = {
                    "optimum": round(optimum, 1),
                    "first_plans_over_optimum": round(firsts - optimum, 1),
                    "added_by_plans_after": round(added, 1),
                    "off_the_paths": round(distance - firsts - added, 1),
                }
        runs.append(run)
    return runs


def totals(runs: list[dict[str, Any]]) -> dict[str, Any]:
    rr = [r for run in runs for r in run["robots"]]
    out: dict[str, Any] = {
        "runs": len(runs),
        "robot_runs": len(rr),
        "arrived": sum(r["outcome"] == "succeeded" for r in rr),
        "clear_robot_runs": sum(all(_gap(r, k) >= 0 for k in KINDS) for r in rr),
        "clear_runs": sum(all(all(_gap(r, k) >= 0 for k in KINDS) for r in run["robots"])
                          for run in runs),
    }
    for k in KINDS:
        name = k.removeprefix("min_").removesuffix("_clearance")
        out[f"contacts_{name}"] = sum(_gap(r, k) < 0 for r in rr)
        out[f"worst_{name}_m"] = round(min((r[k] for r in rr if r[k] is not None),
                                           default=0.0), 3)
    # what keeping clear costs: time and distance of the robots that arrived
    done = [r for r in rr if r["outcome"] == "succeeded" and r.get("duration_s") is not None]
    if done:
        dur = sorted(float(r["duration_s"]) for r in done)
        out["duration_s_median"] = round(dur[len(dur) // 2], 1)
        out["duration_s_p90"] = round(dur[int(0.9 * (len(dur) - 1))], 1)
        out["duration_s_max"] = round(dur[-1], 1)
        ratio = sorted(float(r["distance"]) / float(r["optimum"]) for r in done
                       if r.get("optimum") and r.get("distance") is not None)
        if ratio:
            out["distance_over_optimum_median"] = round(ratio[len(ratio) // 2], 3)
            out["distance_over_optimum_max"] = round(ratio[-1], 3)
    gaps = [run["pose_gap_s"] for run in runs if (run.get("pose_gap_s") or {}).get("n")]
    if gaps:
        p99 = sorted(g["p99"] for g in gaps)
        out["pose_gap_s_p99_median"] = p99[len(p99) // 2]
        out["pose_gap_s_max"] = max(g["max"] for g in gaps)
        robot_min = sum(g.get("robot_s", 0.0) for g in gaps) / 60
        for t in ("0.3", "0.5"):  # stalls of a control loop, per robot-minute
            n = sum(g.get(f"over_{t}", 0) for g in gaps)
            out[f"pose_gaps_over_{t}_s"] = n
            if robot_min:
                out[f"pose_gaps_over_{t}_s_per_robot_min"] = round(n / robot_min, 2)
    for key, digits in (("robot_cpu_percent_mean", 1), ("sim_cpu_percent_per_robot", 2)):
        cpu = [run[key] for run in runs if run.get(key) is not None]
        if cpu:
            out[key] = round(sum(cpu) / len(cpu), digits)
    return out


def _line(label: str, run: dict[str, Any]) -> str:
    bad = [f"{r['id']} " + "/".join(f"{_gap(r, k):.2f}" for k in KINDS)
           for r in run["robots"] if any(_gap(r, k) < 0 for k in KINDS)]
    failed = [f"{r['id']} failed: {r.get('reason')}" for r in run["robots"]
              if r["outcome"] != "succeeded"]
    text = "clear" if not bad else "contact " + ", ".join(bad)
    where: list[str] = []
    if run.get("contacts"):  # (a copy of an older src on PYTHONPATH lists none)
        from nrobotic.platform.rundata import contact_lines

        where = [c.removeprefix("contact: ") for c in contact_lines(run["contacts"])]
    wall = "" if run["wall_s"] is None else f" ({run['wall_s']} s)"
    return f"{label}: {'; '.join([text, *failed, *where])}{wall}"


def _agent_options(ap: argparse.ArgumentParser, items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` items as AgentOptions fields, checked (a bad one ends the run)."""
    from pydantic import ValidationError

    from nrobotic.robots.agent import AgentOptions

    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or key not in AgentOptions.model_fields:
            ap.error(f"--agent-option {item!r}: expected KEY=VALUE with KEY an AgentOptions "
                     f"field")
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw
    try:
        AgentOptions.model_validate(out)
    except ValidationError as e:
        err = e.errors()[0]
        ap.error(f"--agent-option {err['loc'][0]}: {err['msg']}")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", nargs="+", default=["crossing4", "warehouse6"])
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--first-seed", type=int, default=1,
                    help="in process, seeds FIRST .. FIRST + SEEDS - 1")
    ap.add_argument("--process", type=int, default=4)
    ap.add_argument("--time-scale", type=float, default=5.0)
    ap.add_argument("--record", action="store_true",
                    help="process runs record to MCAP, as a plain `nrobotic launch` does "
                    "(a recorder process on the same cores)")
    ap.add_argument("--late-escape-ticks", type=int, default=1, metavar="K",
                    help="in process, a busy machine: while a robot gets out of a moving "
                    "object's way only every K-th of its control ticks runs")
    ap.add_argument("--agent-option", action="append", default=[], metavar="KEY=VALUE",
                    help="in process, set an AgentOptions field of every robot (the value "
                    "read as JSON), e.g. lane_extend=false; repeatable")
    ap.add_argument("--keep-runs", type=Path, default=None, metavar="DIR",
                    help="keep each process run's folder (logs, recording with --record, "
                    "plot, summary) under DIR, for tracing a contact")
    ap.add_argument("--from-runs", type=Path, nargs="+", default=None, metavar="DIR",
                    help="no runs: the totals of launches made already, from the run "
                    "folders under each DIR (`nrobotic launch SCENARIO --runs-dir DIR`)")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "moving_objects.json")
    args = ap.parse_args()
    options = _agent_options(ap, args.agent_option)
    results: dict[str, Any] = {
        "command": "benchmarks/moving_objects.py " + " ".join(sys.argv[1:]),
        "machine": {"python": platform.python_version(), "machine": platform.machine()},
        "scenarios": {},
    }
    if args.from_runs is not None:
        return _write_from_runs(args.from_runs, args.out, results)
    for name in args.scenario:
        path = _scenario_path(name)
        entry: dict[str, Any] = {"in_process": [], "processes": []}
        with ProcessPoolExecutor(max_workers=2) as pool:
            futs = [pool.submit(in_process, str(path), s, args.late_escape_ticks, options)
                    for s in range(args.first_seed, args.first_seed + args.seeds)]
            for f in futs:
                run = f.result()
                entry["in_process"].append(run)
                print(_line(f"{name} in-process seed {run['seed']}", run), flush=True)
        for k in range(1, args.process + 1):
            run = as_processes(path, args.time_scale, k, args.record, args.keep_runs)
            entry["processes"].append(run)
            print(_line(f"{name} processes run {k}", run), flush=True)
        entry["totals_in_process"] = {**totals(entry["in_process"]),
                                      **_objects_totals(entry["in_process"])}
        entry["totals_processes"] = totals(entry["processes"])
        print(name, "in-process", entry["totals_in_process"], flush=True)
        print(name, "processes", entry["totals_processes"], flush=True)
        results["scenarios"][path.stem] = entry
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


def _write_from_runs(dirs: list[Path], out: Path, results: dict[str, Any]) -> int:
    missing = [str(d) for d in dirs if not d.is_dir()]
    if missing:
        raise SystemExit(f"--from-runs: no such folder: {', '.join(missing)}")
    runs = from_runs(dirs)
    if not runs:
        raise SystemExit(f"--from-runs: no run folder (summary.json, coordinator.log) "
                         f"under {', '.join(map(str, dirs))}")
    by_scenario: dict[str, list[dict[str, Any]]] = {}
    for run in runs:
        stem = json.loads((Path(run["run_dir"]) / "summary.json").read_text())["scenario"]
        by_scenario.setdefault(str(stem), []).append(run)
    for name, entries in by_scenario.items():
        for run in entries:
            print(_line(f"{name} {run['run_dir']}", run), flush=True)
        tot = totals(entries)
        if any(run.get("plan_extra_m") for run in entries):
            tot["plan_extra_m_by_reason"] = _extras_totals(entries)
        yields = sum((Counter(run.get("yields") or {}) for run in entries), Counter())
        if yields:
            tot["yields_by_reason"] = dict(yields.most_common())
        tot.update(_objects_totals(entries))
        splits = [run["distance_split_m"] for run in entries if run.get("distance_split_m")]
        if splits:
            tot["distance_split_m"] = {k: round(sum(sp[k] for sp in splits), 1)
                                       for k in splits[0]}
            tot["distance_split_m"]["runs"] = len(splits)
        print(name, "processes", tot, flush=True)
        results["scenarios"][name] = {"in_process": [], "processes": entries,
                                      "totals_in_process": totals([]),
                                      "totals_processes": tot}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
