"""The coordinator: global map, fleet registry and missions, over the bus.

* Map: known obstacles plus merged reports (:mod:`.mapservice`); every change
  is published on ``map`` and served to late joiners by a queryable.
* Fleet: poses, paths and events of every robot; liveliness tokens tell who is
  alive; a snapshot is published on ``fleet`` at ``fleet_rate_hz``.
* Missions: ``missions/submit`` validates and accepts (or rejects with a
  structured error); missions are queued and assigned to the named robot, or
  to the nearest idle one; their states are published on ``missions/<id>``.
* When an obstacle is added, every robot whose path ahead crosses it is asked
  to replan (``robots/<id>/replan``).
"""

from __future__ import annotations

import json
import math
import threading
import time
import uuid
from dataclasses import dataclass, field

import shapely
from pydantic import ValidationError
from shapely.geometry import LineString, Point
from shapely.ops import substring

from nrobotic.bus import Bus, Handle
from nrobotic.config import SimClock
from nrobotic.keys import RESERVED_MISSION_NAMES, Keys, valid_id
from nrobotic.messages import (
    TERMINAL_MISSION_STATES,
    Event,
    FleetMsg,
    MapMsg,
    Mission,
    MissionCancel,
    MissionError,
    MissionList,
    MissionReply,
    MissionRequest,
    MissionRequestLog,
    MissionState,
    ObstacleReport,
    PathMsg,
    Pose,
    ReplanRequest,
    RobotStatus,
    decode,
    encode,
)
from nrobotic.planner.scenario import Scenario
from nrobotic.platform.mapservice import GlobalMap, ReportRejected
from nrobotic.platform.store import Snapshot, Store, restore_map

#: Robot event kind -> mission state it implies.
EVENT_STATES: dict[str, MissionState] = {
    "planned": "moving",
    "replanning": "replanning",
    "blocked": "replanning",
    "arrived": "succeeded",
    "failed": "failed",
    "cancelled": "cancelled",
}


@dataclass
class RobotRecord:
    robot_id: str
    radius: float = 0.0
    pose: Pose | None = None
    pose_ns: int = 0
    alive: bool = False
    path: list[tuple[float, float]] = field(default_factory=list)
    mission_id: str | None = None
    #: when the robot was last told that the mission it drives is no longer its own
    corrected_ns: int = 0


class Coordinator:
    def __init__(
        self,
        bus: Bus,
        scenario: Scenario,
        keys: Keys | None = None,
        clock: SimClock | None = None,
        log: list[str] | None = None,
        store: Store | None = None,
        lost_grace_s: float = 3.0,
    ) -> None:
        self.bus = bus
        self.scenario = scenario
        self.keys = keys or Keys()
        self.clock = clock or SimClock()
        self.map = GlobalMap.from_scenario(scenario)
        self.robots: dict[str, RobotRecord] = {
            r.id: RobotRecord(r.id, r.radius) for r in scenario.fleet()
        }
        self.missions: dict[str, Mission] = {}
        self.requests: dict[str, str] = {}  # client id -> canonical request JSON
        # missions ended from a robot's pose (its end event not heard yet): mission -> robot
        self._ended_unheard: dict[str, str] = {}
        self.lock = threading.RLock()
        self.handles: list[Handle] = []
        self.log = log if log is not None else []
        self._seq = 0
        #: durable state (``None``: kept in memory only); reloaded here when given
        self.store = store
        #: after a reload, robots that hold a mission have this long (wall s) to re-announce
        self.lost_grace_s = lost_grace_s
        self._restored_at: float | None = None
        self._dirty_poses: set[str] = set()
        self._poses_saved_at = 0.0
        if store is not None:
            self._restore(store.load())

    # -- wiring ----------------------------------------------------------------------

    def start(self) -> None:
        k = self.keys
        b = self.bus
        self.handles += [
            b.subscribe(k.all_poses, self._on_pose),
            b.subscribe(k.all_paths, self._on_path),
            b.subscribe(k.all_events, self._on_event),
            b.subscribe(k.obstacle_reports, self._on_report),
            b.watch_alive(k.all_alive, self._on_alive),
            b.serve(k.map, lambda _k, _p: encode(self.map_message())),
            b.serve(k.mission_submit, self.handle_submit),
            b.serve(k.mission_cancel, self.handle_cancel),
            b.serve(k.mission_list, self.handle_list),
            b.serve(k.all_last_poses, self.handle_last_pose),
        ]
        self.publish_map()
        with self.lock:
            active = [m for m in self.missions.values() if m.state not in TERMINAL_MISSION_STATES]
        for m in active:  # after a restart: robots pick their missions up again
            self.bus.put(self.keys.mission(m.id), encode(m))

    def stop(self) -> None:
        for h in self.handles:
            h.undeclare()
        self.handles.clear()

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def map_message(self) -> MapMsg:
        with self.lock:
            return self.map.message(self.clock.now_ns())

    def publish_map(self) -> None:
        with self.lock:
            msg = self.map.message(self.clock.now_ns())
        self.bus.put(self.keys.map, encode(msg))

    # -- robots ----------------------------------------------------------------------

    def _record(self, robot_id: str) -> RobotRecord:
        rec = self.robots.get(robot_id)
        if rec is None:
            rec = self.robots[robot_id] = RobotRecord(robot_id)
        return rec

    def _on_pose(self, key: str, payload: bytes) -> None:
        try:
            pose = decode(Pose, payload)
        except ValidationError:
            return
        with self.lock:
            rec = self._record(pose.robot_id)
            rec.pose = pose
            rec.pose_ns = self.clock.now_ns()
            rec.radius = pose.radius
            self._dirty_poses.add(pose.robot_id)
            if pose.state == "planning" and rec.mission_id:
                self._set_state(rec.mission_id, "planning", only_from={"assigned"})
            lost = self._reconcile(rec, pose)
            self._correct(rec, pose)
        if lost:
            self.dispatch()

    def _on_path(self, key: str, payload: bytes) -> None:
        try:
            msg = decode(PathMsg, payload)
        except ValidationError:
            return
        with self.lock:
            self._record(msg.robot_id).path = [tuple(p) for p in msg.points]  # type: ignore[misc]

    def _on_event(self, key: str, payload: bytes) -> None:
        try:
            ev = decode(Event, payload)
        except ValidationError:
            return
        with self.lock:
            rec = self._record(ev.robot_id)
            mid = ev.mission_id
            if mid is not None and self._ended_unheard.get(mid) == ev.robot_id:
                # the robot's pose told of the end first (poses and events come on
                # different keys, in no fixed order between them): the event's reason
                if EVENT_STATES.get(ev.kind) == self.missions[mid].state:
                    del self._ended_unheard[mid]
                    self._amend_reason(mid, ev.reason)
                return
            if mid is None or mid not in self.missions or rec.mission_id != mid:
                return  # not (or no longer) this robot's mission: e.g. it was declared lost
            state = EVENT_STATES.get(ev.kind)
            if state is None:
                return
            self._set_state(mid, state, reason=ev.reason)
            if state in TERMINAL_MISSION_STATES and rec.mission_id == mid:
                rec.mission_id = None
                rec.path = []
        self.dispatch()

    def _on_alive(self, key: str, alive: bool) -> None:
        rid = self.keys.robot_id_of(key)
        if rid is None:
            return
        with self.lock:
            rec = self._record(rid)
            rec.alive = alive
            self.log.append(f"robot {rid} {'alive' if alive else 'lost'}")
            if not alive:
                self._robot_lost(rec)
        self.dispatch()

    def _robot_lost(self, rec: RobotRecord) -> None:
        """The robot is gone: its mission fails (``robot_lost``) or is queued again."""
        if self.store is not None and rec.pose is not None:
            self.store.save_poses([rec.pose])
        mid, rec.mission_id = rec.mission_id, None
        rec.path = []
        m = self.missions.get(mid) if mid else None
        if m is None or m.state in TERMINAL_MISSION_STATES:
            return
        if not m.requeue_on_loss:
            self._set_state(m.id, "failed", reason="robot_lost")
            return
        named = json.loads(self.requests.get(m.id, "{}")).get("robot")
        m = m.model_copy(update={
            "state": "queued", "robot": named, "reason": "robot_lost: queued again",
            "stamp_ns": self.clock.now_ns(), "seq": m.seq + 1,
        })
        self.missions[m.id] = m
        self.log.append(f"mission {m.id} queued again (robot {rec.robot_id} lost)")
        self._publish_mission(m)

    def _reconcile(self, rec: RobotRecord, pose: Pose) -> bool:
        """Catch up with what a robot did while this coordinator was not listening.

        A robot that holds no mission any more, while its mission here is under way,
        finished it unheard (``arrived``/``failed``) or was restarted and lost it
        (``idle``: handled as a lost robot). Returns True when the robot was lost.
        """
        mid = rec.mission_id
        m = self.missions.get(mid) if mid else None
        if m is None or m.state in TERMINAL_MISSION_STATES:
            return False
        if pose.mission_id == m.id:
            if m.state == "assigned" and pose.state in ("moving", "blocked", "yielding"):
                self._set_state(m.id, "moving")
            return False
        if pose.mission_id is not None or m.state == "assigned" or pose.stamp_ns <= m.stamp_ns:
            return False
        if pose.state == "arrived":
            self._set_state(m.id, "succeeded", reason="goal reached")
        elif pose.state == "failed":
            self._set_state(m.id, "failed", reason="failed while the coordinator was away")
        else:
            self._robot_lost(rec)
            return True
        self._ended_unheard[m.id] = rec.robot_id
        rec.mission_id = None
        rec.path = []
        return True

    def _correct(self, rec: RobotRecord, pose: Pose) -> None:
        """A robot still driving a mission taken from it (it was lost and came back, and
        missed the change) is told the mission's state again, at most once a second."""
        m = self.missions.get(pose.mission_id) if pose.mission_id else None
        now = self.clock.now_ns()
        if m is None or pose.mission_id == rec.mission_id or now - rec.corrected_ns < 1e9:
            return
        rec.corrected_ns = now
        self.bus.put(self.keys.mission(m.id), encode(m))

    def _restore(self, snap: Snapshot) -> None:
        """Take over a reloaded state: missions, client ids, map, robot registry."""
        self.missions = {m.id: m for m in snap.missions}
        self.requests = dict(snap.requests)
        if snap.map is not None:
            restore_map(self.map, snap.map)
        for rid, pose in snap.poses.items():
            rec = self._record(rid)
            rec.pose, rec.radius = pose, pose.radius
        for m in self.missions.values():
            if m.state not in TERMINAL_MISSION_STATES and m.state != "queued" and m.robot:
                self._record(m.robot).mission_id = m.id
                self._restored_at = time.monotonic()
        active = sum(m.state not in TERMINAL_MISSION_STATES for m in self.missions.values())
        self.log.append(f"state reloaded: {len(self.missions)} missions ({active} open), "
                        f"map version {self.map.version}, {len(snap.poses)} robots")

    def handle_last_pose(self, key: str, payload: bytes) -> bytes:
        """The last pose this coordinator has of a robot, or ``null``."""
        rid = self.keys.robot_id_of(key)
        with self.lock:
            rec = self.robots.get(rid) if rid else None
            pose = rec.pose if rec is not None else None
        return encode(pose) if pose is not None else b"null"

    # -- map -------------------------------------------------------------------------

    def _on_report(self, key: str, payload: bytes) -> None:
        try:
            report = decode(ObstacleReport, payload)
        except ValidationError as err:
            self.log.append(f"obstacle report rejected: malformed ({err.error_count()} errors)")
            return
        with self.lock:
            try:
                change = self.map.clear(report) if report.clears else self.map.merge(report)
            except ReportRejected as err:
                self.log.append(f"obstacle report from {report.robot_id} rejected: {err}")
                return
            if self.store is not None:
                self.store.save_map(self.map)
            version = self.map.version
            crossing = [] if change.cleared else self._robots_crossing(
                change.geometry, exclude=report.robot_id)
            if change.cleared:
                self.log.append(f"obstacle {change.obstacle_id} cleared by {report.robot_id}: "
                                "its sensors saw free space through it")
        self.publish_map()
        for rid in crossing:
            req = ReplanRequest(
                stamp_ns=self.clock.now_ns(),
                seq=version,
                robot_id=rid,
                reason=f"obstacle {change.obstacle_id} crosses your path",
                obstacle_id=change.obstacle_id,
                map_version=version,
            )
            self.bus.put(self.keys.replan(rid), encode(req))

    def _robots_crossing(self, geom: object, exclude: str | None) -> list[str]:
        out = []
        for rid, rec in self.robots.items():
            if rid == exclude or len(rec.path) < 2 or rec.mission_id is None:
                continue
            line = LineString(rec.path)
            if rec.pose is not None:
                at = line.project(Point(rec.pose.x, rec.pose.y))
                ahead = substring(line, at, line.length)
                if ahead.length > 0:
                    line = ahead
            if line.distance(geom) < rec.radius + 1e-6:
                out.append(rid)
        return out

    # -- missions --------------------------------------------------------------------

    def _publish_mission(self, m: Mission) -> None:
        if self.store is not None:  # durable before anyone hears of it
            self.store.save_mission(m, self.requests.get(m.id))
        self.bus.put(self.keys.mission(m.id), encode(m))

    def _set_state(
        self,
        mid: str,
        state: MissionState,
        reason: str = "",
        only_from: set[str] | None = None,
    ) -> None:
        m = self.missions[mid]
        if m.state in TERMINAL_MISSION_STATES or m.state == state:
            return
        if only_from is not None and m.state not in only_from:
            return
        self._update_mission(mid, state, reason)

    def _amend_reason(self, mid: str, reason: str) -> None:
        """Give an ended mission the reason its robot's event tells (published again)."""
        m = self.missions[mid]
        if reason and m.reason != reason:
            self._update_mission(mid, m.state, reason)

    def _update_mission(self, mid: str, state: MissionState, reason: str) -> None:
        """The mission with this state and reason, stamped now, logged and published."""
        m = self.missions[mid].model_copy(
            update={"state": state, "reason": reason, "stamp_ns": self.clock.now_ns(),
                    "seq": self.missions[mid].seq + 1}
        )
        self.missions[mid] = m
        self.log.append(f"mission {mid} {state}{' (' + reason + ')' if reason else ''}")
        self._publish_mission(m)

    def _error(self, code: str, message: str, field_name: str | None = None) -> MissionReply:
        error = MissionError(code=code, message=message, field=field_name)
        return MissionReply(ok=False, error=error)

    def _validate_request(self, payload: bytes) -> MissionRequest | MissionReply:
        try:
            data = json.loads(payload) if payload else None
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            return self._error("malformed_json", f"the request is not valid JSON ({err})")
        except RecursionError:  # arrays or objects nested thousands deep
            return self._error("malformed_json", "the request is nested too deeply")
        if not isinstance(data, dict):
            return self._error("invalid_request", "the request must be a JSON object")
        goal = data.get("goal")
        if "goal" in data and not (isinstance(goal, list) and len(goal) == 2):
            return self._error("invalid_type", f"goal must be [x, y], got {goal!r}", "goal")
        if isinstance(goal, list) and any(
            isinstance(v, float) and not math.isfinite(v) for v in goal
        ):
            return self._error("non_finite", f"goal {goal} is not finite", "goal")
        try:
            req = MissionRequest.model_validate(
                {**data, "goal": tuple(goal)} if isinstance(goal, list) else data
            )
        except ValidationError as err:
            e = err.errors(include_url=False)[0]
            where = ".".join(str(p) for p in e["loc"]) or None
            code = "unknown_field" if e["type"] == "extra_forbidden" else "invalid_type"
            if e["type"] == "missing":
                code = "missing_field"
            if e["type"] == "finite_number":
                code = "non_finite"
            return self._error(code, f"{where}: {e['msg']}", where)
        if req.id is not None and (not valid_id(req.id) or req.id in RESERVED_MISSION_NAMES):
            return self._error(
                "invalid_id", f"mission id {req.id!r} must be 1-64 of A-Z a-z 0-9 _ - "
                "and not a reserved name", "id"
            )
        x, y = req.goal
        xmin, ymin, xmax, ymax = self.map.bounds
        if not (xmin <= x <= xmax and ymin <= y <= ymax):
            return self._error(
                "out_of_bounds", f"goal {[x, y]} is outside the map bounds {list(self.map.bounds)}",
                "goal",
            )
        if req.robot is not None and req.robot not in self.robots:
            return self._error("unknown_robot", f"no robot {req.robot!r} in the fleet", "robot")
        radius = (
            self.robots[req.robot].radius
            if req.robot is not None
            else max((r.radius for r in self.robots.values()), default=0.0)
        )
        geoms = list(self.map._geoms.values())
        if geoms:
            blocked = shapely.union_all(geoms)
            if blocked.distance(Point(x, y)) < radius or blocked.contains(Point(x, y)):
                return self._error(
                    "inside_obstacle",
                    f"goal {[x, y]} is inside an obstacle or closer than the robot radius "
                    f"{radius} to one",
                    "goal",
                )
        return req

    def handle_submit(self, key: str, payload: bytes) -> bytes:
        with self.lock:
            reply = self._submit(payload)
        text = payload.decode("utf-8", errors="replace")[:4096]
        log = MissionRequestLog(
            stamp_ns=self.clock.now_ns(), seq=self._next_seq(), request=text, reply=reply
        )
        self.bus.put(self.keys.mission_requests, encode(log))
        if reply.ok:
            self.dispatch()
        return encode(reply)

    def _submit(self, payload: bytes) -> MissionReply:
        got = self._validate_request(payload)
        if isinstance(got, MissionReply):
            return got
        req = got
        canonical = req.model_dump_json(exclude={"id"})
        if req.id is not None and req.id in self.missions:
            if self.requests.get(req.id) == canonical:
                return MissionReply(ok=True, mission=self.missions[req.id])
            return self._error(
                "id_conflict", f"mission {req.id!r} exists with different content", "id"
            )
        mid = req.id or f"m-{uuid.uuid4().hex[:10]}"
        now = self.clock.now_ns()
        m = Mission(
            stamp_ns=now, seq=1, id=mid, robot=req.robot, goal=req.goal,
            priority=req.priority, state="queued", created_ns=now,
            requeue_on_loss=req.requeue_on_loss,
        )
        self.missions[mid] = m
        self.requests[mid] = canonical
        self.log.append(f"mission {mid} queued (goal {list(req.goal)}, robot {req.robot})")
        self._publish_mission(m)
        return MissionReply(ok=True, mission=m)

    def handle_cancel(self, key: str, payload: bytes) -> bytes:
        try:
            req = MissionCancel.model_validate_json(payload)
        except ValidationError as err:
            return encode(self._error("invalid_request", str(err.errors()[0]["msg"])))
        with self.lock:
            m = self.missions.get(req.id)
            if m is None:
                return encode(self._error("unknown_mission", f"no mission {req.id!r}", "id"))
            if m.state in TERMINAL_MISSION_STATES:
                return encode(
                    self._error("already_finished", f"mission {req.id!r} is {m.state}", "id")
                )
            self._set_state(req.id, "cancelled", reason="cancelled by operator")
            for rec in self.robots.values():
                if rec.mission_id == req.id:
                    rec.mission_id = None
            m = self.missions[req.id]
        self.dispatch()
        return encode(MissionReply(ok=True, mission=m))

    def handle_list(self, key: str, payload: bytes) -> bytes:
        with self.lock:
            msg = MissionList(
                stamp_ns=self.clock.now_ns(), seq=self._next_seq(),
                missions=list(self.missions.values()),
            )
        return encode(msg)

    def _idle(self, rec: RobotRecord) -> bool:
        if not rec.alive or rec.mission_id is not None:
            return False
        return rec.pose is None or rec.pose.state in ("idle", "arrived", "failed")

    def dispatch(self) -> None:
        """Assign queued missions (by priority, then age) to idle robots."""
        with self.lock:
            queued = sorted(
                (m for m in self.missions.values() if m.state == "queued"),
                key=lambda m: (-m.priority, m.created_ns),
            )
            for m in queued:
                rec: RobotRecord | None
                if m.robot is not None:
                    rec = self.robots.get(m.robot)
                    if rec is None or not self._idle(rec):
                        continue
                else:
                    idle = [r for r in self.robots.values() if self._idle(r) and r.pose]
                    if not idle:
                        continue
                    gx, gy = m.goal
                    rec = min(
                        idle,
                        key=lambda r: math.hypot(r.pose.x - gx, r.pose.y - gy)  # type: ignore[union-attr]
                    )
                rec.mission_id = m.id
                self.missions[m.id] = m.model_copy(update={"robot": rec.robot_id})
                self._set_state(m.id, "assigned")

    # -- fleet -----------------------------------------------------------------------

    def fleet_message(self) -> FleetMsg:
        now = self.clock.now_ns()
        with self.lock:
            robots = [
                RobotStatus(
                    robot_id=r.robot_id,
                    x=r.pose.x, y=r.pose.y, theta=r.pose.theta,
                    state=r.pose.state,
                    mission_id=r.mission_id,
                    alive=r.alive,
                    age_s=(now - r.pose_ns) / 1e9,
                    radius=r.radius,
                )
                for r in self.robots.values()
                if r.pose is not None
            ]
        return FleetMsg(stamp_ns=now, seq=self._next_seq(), robots=robots)

    def tick(self) -> None:
        self.bus.put(self.keys.fleet, encode(self.fleet_message()))
        self._check_restored()
        self._save_poses()
        self.dispatch()

    def _check_restored(self, now: float | None = None) -> None:
        """After a reload: a robot holding a mission that has not re-announced itself is lost."""
        now = time.monotonic() if now is None else now
        with self.lock:
            if self._restored_at is None or now - self._restored_at < self.lost_grace_s:
                return
            self._restored_at = None
            for rec in list(self.robots.values()):
                if rec.mission_id is not None and not rec.alive:
                    self.log.append(f"robot {rec.robot_id} did not come back")
                    self._robot_lost(rec)

    def _save_poses(self, every_s: float = 1.0) -> None:
        if self.store is None or time.monotonic() - self._poses_saved_at < every_s:
            return
        self._poses_saved_at = time.monotonic()
        with self.lock:
            dirty, self._dirty_poses = self._dirty_poses, set()
            poses = [p for rid in dirty if (p := self.robots[rid].pose) is not None]
        self.store.save_poses(poses)
