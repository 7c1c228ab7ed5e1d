"""``nrobotic inspect``: what a recording holds, and the run it recorded.

The file part is what ``mcap info`` shows: duration, start and end, messages,
chunks and compression, schemas, channels with counts and rates, metadata.
The run part is built from the ``nrobotic.*`` messages (a
:class:`~nrobotic.platform.rundata.RunData`): robots, missions and outcomes,
distances and planned lengths, replans, smallest clearances. With the
scenario in the metadata it is the launcher's summary
(:func:`~nrobotic.platform.rundata.summarize`), with every contact (when, what,
how deep, the robot's last event before it); without it, clearances are
measured against the recorded map. A truncated file gives what was recovered.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon

from nrobotic.platform.reader import Recording, Run, decode_run
from nrobotic.platform.recorder import META_SCENARIO
from nrobotic.platform.rundata import (
    _distance,
    contact_lines,
    min_robot_clearance,
    summarize,
)


def file_report(rec: Recording) -> dict[str, Any]:
    channels = sorted(rec.channels.values(), key=lambda c: c.topic)
    comp = {
        name: {"chunks": rec.chunks[name], "compressed_bytes": rec.compressed_bytes[name],
               "uncompressed_bytes": rec.uncompressed_bytes[name]}
        for name in sorted(rec.chunks)
    }
    meta = {name: dict(values) for name, values in rec.metadata.items()}
    if META_SCENARIO in meta and "json" in meta[META_SCENARIO]:
        meta[META_SCENARIO]["json"] = f"<{len(meta[META_SCENARIO]['json'])} characters>"
    return {
        "file": str(rec.path),
        "parts": [str(p) for p in rec.parts] or [str(rec.path)],
        "size_bytes": rec.size,
        "complete": rec.complete and not rec.problems,
        "problems": list(rec.problems),
        "lost": rec.lost() or None,
        "library": rec.library,
        "profile": rec.profile,
        "messages": rec.message_count,
        "start_ns": rec.start_ns,
        "end_ns": rec.end_ns,
        "duration_s": round(rec.duration_s, 6),
        "chunks": sum(rec.chunks.values()),
        "compression": comp,
        "schemas": [{"id": s.id, "name": s.name, "encoding": s.encoding}
                    for s in sorted(rec.schemas.values(), key=lambda s: s.id)],
        "channels": [
            {"id": c.id, "topic": c.topic, "schema": c.schema or None,
             "message_encoding": c.message_encoding, "messages": c.count,
             "rate_hz": _rate(c.count, c.first_ns, c.last_ns)}
            for c in channels
        ],
        "metadata": meta,
    }


def _rate(n: int, first: int | None, last: int | None) -> float | None:
    if n < 2 or first is None or last is None or last <= first:
        return None
    return round((n - 1) / ((last - first) / 1e9), 3)


def _finite(v: float) -> float | None:
    return round(v, 4) if math.isfinite(v) else None


def _map_clearance(run: Run, rid: str) -> float | None:
    """Smallest gap between the robot's disc and the recorded map's obstacles, metres."""
    trail = run.data.trails.get(rid, [])
    if not trail or run.data.map is None or not run.data.map.obstacles:
        return None
    polys = [Polygon(o.polygon, o.holes) for o in run.data.map.obstacles]
    union = shapely.union_all([p for p in polys if p.is_valid])
    pts = shapely.points(np.array([(x, y) for _, x, y, _ in trail]))
    return _finite(float(np.min(shapely.distance(union, pts))) - trail[0][3])


def run_report(run: Run) -> dict[str, Any] | None:
    d = run.data
    if run.nrobotic_messages == 0:
        return None
    ids = run.mission_ids()
    robots: list[dict[str, Any]]
    ok: bool | None = None
    found: list[dict[str, Any]] | None = None  # measured against the real objects only
    if run.scenario is not None:
        t0 = run.epoch_ns if run.epoch_ns is not None else min(
            (t[0][0] for t in d.trails.values() if t), default=0)
        summary = summarize(run.scenario, d, t0, ids)
        robots, ok = summary["robots"], bool(summary["ok"])
        found = summary["contacts"]
    else:
        clear = min_robot_clearance(d)
        robots = []
        for rid in sorted(set(d.trails) | set(d.plans) | set(d.events)):
            trail = d.trails.get(rid, [])
            ms = [d.missions[i] for i in ids if i in d.missions and d.missions[i].robot == rid]
            robots.append({
                "id": rid,
                "outcome": ms[-1].state if ms else "no_mission",
                "reason": "; ".join(m.reason for m in ms if m.reason),
                "distance": round(_distance(trail), 4),
                "optimum": None,
                "replans": sum(1 for e in d.events.get(rid, []) if e.kind == "replanning"),
                "duration_s": round((trail[-1][0] - trail[0][0]) / 1e9, 3) if trail else 0.0,
                "min_obstacle_clearance": _map_clearance(run, rid),
                "min_robot_clearance": _finite(clear.get(rid, math.inf)),
                "plans": len(d.plans.get(rid, [])),
            })
    for r in robots:
        plans = d.plans.get(r["id"], [])
        r["plan_lengths"] = [round(p.length, 4) for p in plans]
    accepted = [q for q in run.requests if q.reply.ok]
    rejected = [q for q in run.requests if not q.reply.ok]
    return {
        "fleet": run.fleet or None,
        "scenario": run.scenario.name if run.scenario else None,
        "ok": ok,
        "robots": robots,
        "missions": [
            {"id": i, "robot": d.missions[i].robot, "state": d.missions[i].state,
             "reason": d.missions[i].reason, "goal": list(d.missions[i].goal)}
            for i in ids if i in d.missions
        ],
        "mission_requests": {
            "accepted": len(accepted), "rejected": len(rejected),
            "rejections": [f"{q.reply.error.code}: {q.reply.error.message}"
                           for q in rejected if q.reply.error],
        },
        "liveliness": [{"robot": a.robot_id, "alive": a.alive, "stamp_ns": a.stamp_ns}
                       for a in run.liveliness],
        "replan_requests": len(run.replans),
        "obstacle_reports": len(run.reports),
        "obstacles_cleared": sum(1 for r in run.reports if r.clears),
        "map_version": d.map.version if d.map else None,
        "discovered_obstacles": sum(1 for o in d.map.obstacles if o.source == "discovered")
        if d.map else 0,
        "notes": list(run.notes),
        "contacts": found,
    }


def inspect_report(rec: Recording) -> dict[str, Any]:
    """Everything ``nrobotic inspect --json`` prints."""
    out = file_report(rec)
    out["run"] = run_report(decode_run(rec))
    return out


# -- text --------------------------------------------------------------------------------


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n} B"


def _when(ns: int | None) -> str:
    if ns is None:
        return "-"
    t = datetime.fromtimestamp(ns / 1e9, tz=UTC)
    return f"{t.isoformat(timespec='milliseconds')} ({ns})"


def _fmt(v: Any, digits: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def render_text(rep: dict[str, Any]) -> Any:
    """A rich renderable of the report."""
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    parts: list[Any] = []
    state = "complete" if rep["complete"] else "[bold red]INCOMPLETE[/]"
    head = Table.grid(padding=(0, 2))
    head.add_column(style="bold")
    head.add_column()
    head.add_row("file", f"{rep['file']} ({_size(rep['size_bytes'])}), {state}")
    if len(rep.get("parts", [])) > 1:
        head.add_row("parts", f"{len(rep['parts'])} files: "
                     + ", ".join(Path(p).name for p in rep["parts"]))
    if rep["lost"]:
        head.add_row("lost", Text(rep["lost"], style="red"))
    head.add_row("library", rep["library"] or "-")
    head.add_row("messages", str(rep["messages"]))
    head.add_row("duration", f"{rep['duration_s']:.3f} s")
    head.add_row("start", _when(rep["start_ns"]))
    head.add_row("end", _when(rep["end_ns"]))
    comp = ", ".join(
        f"{name}: {c['chunks']} chunks, {_size(c['compressed_bytes'])} -> "
        f"{_size(c['uncompressed_bytes'])}"
        for name, c in rep["compression"].items()) or "no chunks"
    head.add_row("compression", comp)
    for name, values in rep["metadata"].items():
        shown = ", ".join(f"{k}={v}" for k, v in values.items())
        head.add_row(f"metadata {name}", shown)
    parts.append(head)

    schemas = Table(title="schemas", title_justify="left", box=None)
    for col in ("id", "name", "encoding"):
        schemas.add_column(col)
    for s in rep["schemas"]:
        schemas.add_row(str(s["id"]), s["name"], s["encoding"])
    parts.append(schemas)

    chans = Table(title="channels", title_justify="left", box=None)
    for col, just in (("id", "right"), ("topic", "left"), ("messages", "right"),
                      ("rate Hz", "right"), ("schema", "left"), ("encoding", "left")):
        chans.add_column(col, justify=just)  # type: ignore[arg-type]
    for c in rep["channels"]:
        chans.add_row(str(c["id"]), c["topic"], str(c["messages"]), _fmt(c["rate_hz"]),
                      c["schema"] or "(none)", c["message_encoding"])
    parts.append(chans)

    run = rep["run"]
    if run is None:
        parts.append(Text("run: no nrobotic messages in this file"))
        return Group(*parts)
    title = f"run: scenario {run['scenario'] or '(not recorded)'}, fleet {run['fleet'] or '-'}"
    if run["ok"] is not None:
        title += ", all missions succeeded" if run["ok"] else ", NOT every mission succeeded"
    robots = Table(title=title, title_justify="left")
    for col in ("robot", "outcome", "distance m", "optimum m", "plans", "plan lengths m",
                "replans", "time s", "min obst. clear. m", "min robot clear. m"):
        robots.add_column(col)
    for r in run["robots"]:
        robots.add_row(
            r["id"], r["outcome"] + (f" ({r['reason']})" if r["reason"] else ""),
            _fmt(r["distance"]), _fmt(r["optimum"]), str(r["plans"]),
            ", ".join(f"{x:.1f}" for x in r["plan_lengths"]) or "-", str(r["replans"]),
            _fmt(r["duration_s"], 1), _fmt(r["min_obstacle_clearance"], 3),
            _fmt(r["min_robot_clearance"], 3))
    parts.append(robots)
    missions = Table(title="missions", title_justify="left", box=None)
    for col in ("id", "robot", "state", "goal", "reason"):
        missions.add_column(col)
    for m in run["missions"]:
        missions.add_row(m["id"], m["robot"] or "-", m["state"],
                         f"({m['goal'][0]:g}, {m['goal'][1]:g})", m["reason"])
    parts.append(missions)
    req = run["mission_requests"]
    alive = run["liveliness"]
    lines = [
        f"mission requests: {req['accepted']} accepted, {req['rejected']} rejected"
        + (f" ({'; '.join(req['rejections'])})" if req["rejections"] else ""),
        f"liveliness: {sum(a['alive'] for a in alive)} appeared, "
        f"{sum(not a['alive'] for a in alive)} disappeared",
        f"map: version {_fmt(run['map_version'])}, {run['discovered_obstacles']} discovered "
        f"obstacles, {run['obstacle_reports']} obstacle reports "
        f"({run['obstacles_cleared']} of them objects seen gone), "
        f"{run['replan_requests']} replan requests",
    ]
    lines += [f"note: {n}" for n in run["notes"]]
    parts.append(Text("\n".join(lines)))
    found = run.get("contacts")
    if found:
        parts.append(Text("\n".join(contact_lines(found)), style="bold red"))
    elif found is not None:
        parts.append(Text("contacts: none (every recorded pose clear of the scenario's "
                          "objects and of the other robots)"))
    return Group(*parts)
