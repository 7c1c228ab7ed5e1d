"""The robot agent: the paper's on-line algorithm (its Figure 3), made multi-robot.

A. Plan with ``gsa`` from where the robot stands to the goal, on the
   coordinator's map plus what this robot sensed, the robots standing still
   as discs. B. Follow the path while sensing; when the path ahead is blocked
   by a sensed object, brake to a stop short of it, confirm the object is
   still there (a moving one will have gone), report it, and go back to A.
   The coordinator's replan requests (an object another robot found on our
   path) also send us back to A, before we get there.

Other robots are dynamic obstacles, handled by the yielding rule
(``docs/architecture.md``): robots are totally ordered by (mission priority,
id). A robot yields (holds) when a higher-priority robot's disc or its path
over the next seconds comes near its own path ahead, and steps aside when it
stands in that path itself; any robot whose path is physically blocked by
another robot's disc holds, and replans around it after ``wait_limit_s``.

Ground truth feeds only the sensors; the planner sees only the map and the
robot's own estimates.
"""

from __future__ import annotations

import math
import sys
import threading
from collections import deque
from collections.abc import Callable
from concurrent.futures import CancelledError, Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
import numpy.typing as npt
import shapely
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from scipy.spatial import cKDTree
from shapely.geometry import LineString, Point, Polygon, box
from shapely.geometry.base import BaseGeometry

from nrobotic.bus import Bus, Handle
from nrobotic.config import ManualClock, SimClock
from nrobotic.keys import Keys
from nrobotic.messages import (
    Coord,
    Event,
    EventKind,
    MapMsg,
    Mission,
    MoversMsg,
    MoverTrack,
    ObstacleReport,
    PathMsg,
    Pose,
    ReplanRequest,
    RobotState,
    Scan,
    decode,
    encode,
)
from nrobotic.planner.polyline import cut, locate
from nrobotic.planner.scenario import RobotSpec, Scenario
from nrobotic.planner.world import World, path_length
from nrobotic.platform.mapservice import GlobalMap, world_from_map
from nrobotic.robots.estimate import ObjectEstimator, linked_groups
from nrobotic.robots.freegrid import FreeGrid
from nrobotic.robots.groundtruth import GroundTruth, Scene, polygon_edges
from nrobotic.robots.kinematics import HolonomicRobot, PathFollower, stopping_distance
from nrobotic.robots.lanes import Lanes, same_side
from nrobotic.robots.movers import (
    KNOWN_SIGMA,
    Cones,
    Disc,
    Escape,
    FreeSpace,
    MoverTracks,
    Sighting,
    Track,
    escape,
    fit_disc,
    going_on,
    min_gap,
    return_covariances,
    toward,
)
from nrobotic.robots.planproc import (
    PlannerProcess,
    PlanRequest,
    Solved,
    WorkerGone,
    solve,
    warm,
)
from nrobotic.robots.sensors import (
    Hits,
    InfraredOptions,
    SensorSuite,
    Sweep,
    UltrasonicOptions,
)

#: the messages robots send about themselves (each names its robot_id)
_Sent = TypeVar("_Sent", Pose, PathMsg, MoversMsg)
Array = npt.NDArray[np.float64]


def inside_points(poly: Polygon, most: int = 400) -> Array:
    """Points spread over ``poly``'s area, on a grid of at most ``most`` cells over its
    bounds (at least its representative point)."""
    x0, y0, x1, y1 = poly.bounds
    step = max(math.sqrt(max((x1 - x0) * (y1 - y0), 1e-6) / most), 0.1)
    xs = np.arange(x0 + step / 2, x1, step)
    ys = np.arange(y0 + step / 2, y1, step)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    pts = pts[np.asarray(shapely.contains_xy(poly, pts[:, 0], pts[:, 1]), dtype=bool)]
    rep = poly.representative_point()
    return np.vstack([pts, [[rep.x, rep.y]]])


class AgentOptions(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    control_hz: float = Field(default=20.0, ge=20.0, description="control rate, simulated Hz")
    sense_hz: float = Field(default=10.0, gt=0, description="sensor sweeps per simulated second")
    scan_publish_hz: float = Field(default=5.0, gt=0, description="scans published per second")
    planner: str = "gsa"
    plan_time_limit_s: float = Field(default=2.0, gt=0, description="planner budget, wall s")
    background_plans: bool = Field(
        default=True, description="make the plans of a mission while the control loop "
        "goes on (the robot holds, or keeps its path for a tentative plan round a moving "
        "object's way or along the lanes' gaps; with a manual clock they are made inline "
        "all the same)",
    )
    plan_process: bool = Field(
        default=True, description="make those plans in a process of their own, not on a "
        "thread of the robot's process (a plan on a thread holds the GIL the control loop "
        "waits for; see nrobotic.robots.planproc)",
    )
    reactive_plan_s: float = Field(
        default=0.25, gt=0,
        description="planner budget while on the move (round a moving object's way, back "
        "to the path after dodging one, round more of a sensed object), simulated s",
    )
    clearance: float = Field(
        default=0.3, ge=0, description="extra clearance planned around obstacles, metres"
    )
    robot_margin: float = Field(
        default=0.6, ge=0, description="extra distance kept from other robots, metres"
    )
    confirm_s: float = Field(
        default=1.0, ge=0, description="time stood still before a blocking object is confirmed, s"
    )
    confirm_near: bool = Field(
        default=True, description="a blocking object farther than the infrared sensors reach "
        "is driven up to (no faster than a stop at their reach) before it is confirmed",
    )
    horizon_s: float = Field(
        default=3.0, gt=0, description="how far ahead other robots' paths are considered, s"
    )
    wait_limit_s: float = Field(
        default=6.0, gt=0, description="longest hold before replanning around a robot, s"
    )
    goal_tolerance: float = Field(default=0.15, gt=0, description="arrival distance, metres")
    mover_extent: float = Field(
        default=1.8, ge=0, description="extent added to a moving object's fitted radius, metres"
    )
    mover_speed: float = Field(
        default=3.0, ge=0, description="least speed assumed for a moving object, m/s"
    )
    mover_horizon_s: float = Field(
        default=3.0, ge=0, description="how far ahead a moving object's motion is projected, s"
    )
    mover_memory_s: float = Field(
        default=1.0, ge=0, description="how long a moving object out of sight is remembered, s"
    )
    mover_way_s: float = Field(
        default=6.0, ge=0,
        description="a moving object's way: where its motion takes it in this time, kept "
        "out of when planning (0: off), s",
    )
    wait_detour: float = Field(
        default=1.0, ge=0,
        description="after the waiting limit, a plan round the robot waited for is taken "
        "only if it is no longer than the path ahead plus this share of the driving (at "
        "top speed) the robot could have done in all the time it has held so far; else it "
        "holds on and tries again after another waiting limit (0: any plan is taken; a "
        "robot with no mission, which will not move, is planned round at once)",
    )
    way_detour_s: float = Field(
        default=12.0, ge=0,
        description="a plan round a moving object's way is taken only if it is at most this "
        "much driving (at the cruising speed) longer than the path ahead; else the robot "
        "holds before the way until it clears (0: any plan round it is taken), s",
    )
    lane_dash_m: float = Field(
        default=6.0, ge=0,
        description="plans keep out of the lanes where moving objects were seen driving, cut "
        "into dashes this long with gaps to cross them through (0: off), metres",
    )
    lane_look_s: float = Field(
        default=1.0, ge=0,
        description="before driving into a lane where moving objects were seen driving, the "
        "robot stops short of it and looks along it this long (0: it does not stop), s",
    )
    lane_loop_m: float = Field(
        default=6.0, ge=0,
        description="a robot back within this distance of where a plan to cross the lanes "
        "was adopted in its mission, sent elsewhere by another plan since, plans no more "
        "to cross the lanes there (0: off), m",
    )
    lane_detour_per_m: float = Field(
        default=3.0, ge=0,
        description="a plan keeping out of the lanes is taken only if it is no longer "
        "than a quick path crossing them anywhere, plus this many metres for each metre "
        "of that path inside the lanes' dashes, plus lane_detour_m; else the robot plans "
        "as if there were no lanes or, planning to cross them through their gaps, keeps "
        "its path",
    )
    lane_detour_m: float = Field(
        default=10.0, ge=0,
        description="see lane_detour_per_m (inf: a plan keeping out of the lanes is taken "
        "whatever its length), metres",
    )
    clear_after_s: float = Field(
        default=2.0, ge=0,
        description="a discovered object on the map that the robot's sensors see free "
        "space through this long (clear_free_share of it, and no return inside it) is "
        "reported gone and taken off the map (0: never), s",
    )
    clear_free_share: float = Field(
        default=0.9, gt=0, le=1,
        description="the share of a discovered object's area (less what lies in known "
        "obstacles) the sensors must see free for clear_after_s",
    )
    lane_extend: bool = Field(
        default=True,
        description="a straight lane in a corridor (known obstacles on both sides) goes on "
        "along its heading, both ways, as far as the map's known obstacles and bounds leave "
        "room for the moving object",
    )
    escape_margin: float = Field(
        default=0.15, ge=0,
        description="getting out of a moving object's way, the robot keeps this much "
        "more off the objects whose outline is an estimate, where it can, metres",
    )
    escape_late_tick_s: float = Field(
        default=1.0, gt=0,
        description="a control tick that comes late while the robot gets out of a moving "
        "object's way moves it for the time it waited, up to this long (its motion was "
        "rolled out and checked over the escape's horizon; other late ticks move it 1.5 "
        "periods at most), s",
    )
    mover_overlap_m: float = Field(
        default=0.5, gt=0,
        description="a moving object's sighting (or new track) whose disc overlaps by "
        "more than this a track seen over three sweeps, the last within 0.3 s, is a part "
        "of that object, not one of its own (two solid objects cannot overlap; inf: "
        "never), metres",
    )
    share_movers: bool = Field(
        default=True,
        description="publish the moving objects this robot tracks and use the other robots'",
    )
    shared_mover_memory_s: float = Field(
        default=1.5, ge=0,
        description="how long another robot's sighting of a moving object is used, s",
    )
    sight_speed_floor: float = Field(
        default=0.3, ge=0, le=1,
        description="least cruising speed, as a fraction of the top speed, when the sonar "
        "sees little room ahead",
    )
    pose_timeout_s: float = Field(
        default=2.0, gt=0,
        description="a robot whose pose is older than this is taken as standing still where "
        "it was last seen, until its liveliness token goes (then it is dropped), s",
    )
    seed: int = 1


@dataclass
class Other:
    pose: Pose
    seen_ns: int
    path: list[tuple[float, float]] = field(default_factory=list)
    priority: int = 0


class _InlineExecutor:
    """``ThreadPoolExecutor``'s ``submit`` and ``shutdown`` that run the call at once."""

    def submit(self, fn: Callable[[_PlanJob], Solved | None], job: _PlanJob
               ) -> Future[Solved | None]:
        done: Future[Solved | None] = Future()
        done.set_result(fn(job))
        return done

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        pass


#: how many control periods a late tick moves the robot at most, but while escaping
LATE_TICK_PERIODS = 1.5

#: why a plan crosses the lanes through their gaps (see ``_keep_to_lane_crossings``)
LANE_PLAN_REASON = "the path runs along a moving object's lane"

#: times a plan is sent again when the planner process ends before answering it
PLAN_RESENDS = 2

@dataclass
class _PlanJob:
    """A plan to make, with everything it needs taken when it was asked for."""

    reason: str
    trigger_ns: int
    tentative: bool
    on_the_move: bool
    request: PlanRequest
    mission_id: str
    plan_no: int
    #: a path longer than this is not adopted (a tentative plan's detour limit), metres
    max_length: float = math.inf
    future: Future[Solved | None] | None = None
    #: times the plan was sent again because the planner process ended before answering
    resent: int = 0
    #: what to do when a plan that is not tentative finds no path
    on_fail: Callable[[], None] | None = None
    #: a plan to cross the lanes: the lanes' strips the path it replaces ran into
    crossed: list[Polygon] = field(default_factory=list)


#: another robot's path ahead, and how far its farthest vertex lies from that robot
_Ahead = tuple[LineString, float]


def _span_along(g: BaseGeometry, u: Array) -> float:
    """How far ``g`` spans along the unit vector ``u``, metres (0 for nothing)."""
    xy = shapely.get_coordinates(g)
    return float(np.ptp(xy @ u)) if len(xy) else 0.0


def _standing(o: Other) -> Other:
    """A robot not heard from lately, as a still disc where it was last seen (no path)."""
    pose = o.pose.model_copy(update={"vx": 0.0, "vy": 0.0, "state": "idle"})
    return Other(pose, o.seen_ns, [], o.priority)


def _priority_key(priority: int, robot_id: str) -> tuple[int, str]:
    """Larger wins: higher mission priority first, then the smaller id."""
    inv = "".join(chr(0x10FFFF - ord(c)) for c in robot_id)
    return (priority, inv)


class RobotAgent:
    def __init__(
        self,
        bus: Bus,
        scenario: Scenario,
        spec: RobotSpec,
        keys: Keys | None = None,
        clock: SimClock | None = None,
        options: AgentOptions | None = None,
        start: tuple[float, float] | None = None,
    ) -> None:
        self.bus = bus
        self.keys = keys or Keys()
        self.clock = clock or SimClock()
        self.opts = options or AgentOptions()
        self.spec = spec
        self.id = spec.id
        self.radius = spec.radius
        self.truth = GroundTruth.from_scenario(scenario)
        self.t0_ns = self.clock.epoch_ns
        x0, y0 = start or spec.start
        self.robot = HolonomicRobot(
            x=x0, y=y0, theta=spec.theta, max_speed=spec.max_speed, max_accel=spec.max_accel
        )
        self.follower = PathFollower([(x0, y0)])
        # sonar range: at least twice the distance the robot needs to stop, plus room
        need = 2 * stopping_distance(spec.max_speed, spec.max_accel) + 2 * spec.radius + 2.0
        scale = max(1.0, need / UltrasonicOptions().max_range_m)
        self.sensors = SensorSuite(
            UltrasonicOptions(range_scale=scale), InfraredOptions(range_scale=scale),
            mount_radius=spec.radius, seed=self.opts.seed,
        )
        self.map_msg: MapMsg = GlobalMap.from_scenario(scenario).message(self.clock.now_ns())
        #: the map the path was made on, and the latest it was checked against
        self._path_made_on = self._path_map = self.map_msg
        self._map_geoms: BaseGeometry | None = None
        self._known_geom: BaseGeometry | None = None
        self.estimator = ObjectEstimator(self.map_geometry(), self.map_msg.bounds)
        self.sensed: list[Polygon] = []
        #: discovered objects on the map seen through: id -> since when (simulated s)
        self._seen_through: dict[str, float] = {}
        self._last_through_check = -math.inf
        #: reported gone: id -> its outline then (one that changed since is looked at again)
        self._cleared: dict[str, list[Coord]] = {}
        #: outlines of discovered objects taken off the map, for the sensing to drop
        #: this robot's own reports there
        self._gone: list[BaseGeometry] = []
        #: bumped whenever ``sensed`` changes (a merge keeps its length)
        self._sensed_version = 0
        self.others: dict[str, Other] = {}
        # the plans of a mission (replan, plan_later): a process of their own (or a
        # thread), but with a manual clock (simulated time stands still while the
        # planner runs) made at once, and adopted at once or at the next tick all the same
        self._planner_pool: PlannerProcess | ThreadPoolExecutor | _InlineExecutor = (
            _InlineExecutor()
            if not self.opts.background_plans or isinstance(self.clock, ManualClock)
            else PlannerProcess(f"planner-{self.id}") if self.opts.plan_process
            else ThreadPoolExecutor(1, thread_name_prefix=f"planner-{self.id}")
        )
        self._job: _PlanJob | None = None
        # another robot's path ahead per horizon, with the pose and path it was made of
        self._ahead_memo: dict[tuple[str, float], tuple[Pose, object, _Ahead | None]] = {}
        #: robots whose liveliness token went away (lost), until they announce themselves again
        self.gone: set[str] = set()
        self.lock = threading.Lock()
        self.handles: list[Handle] = []
        self.inbox_missions: list[Mission] = []
        self.replan_requested: str | None = None
        self.replan_stamp: int | None = None
        self.replan_map_version = 0

        self.mission: Mission | None = None
        self.path: Array | None = None
        self.plan_no = 0
        self.replans = 0
        self.state: RobotState = "idle"
        self.blocked_since: float | None = None
        self.still_since: float | None = None
        self.hold_since: float | None = None
        self.seq: dict[str, int] = {}
        self._last_sense = -1e9
        self._last_scan_pub = -1e9
        self.stop_flag = threading.Event()
        self._map_changed = False
        self._objects: list[Polygon] = []
        self.fresh = np.zeros((0, 2))
        self.fresh_steady = np.zeros(0, dtype=bool)
        self._last_hits = np.zeros((0, 2))
        self.movers: list[Sighting] = []
        self.tracks = MoverTracks(memory_s=self.opts.mover_memory_s,
                                  overlap_m=self.opts.mover_overlap_m)
        self.free_space = FreeSpace()
        #: (t, x, y) of the sweeps of the last second
        self._recent_xy: deque[tuple[float, float, float]] = deque()
        #: the moving objects other robots track, their latest message by robot id
        self.shared: dict[str, MoversMsg] = {}
        self._movers_published = False
        self._last_way_plan = -1e9
        self.lanes = Lanes()
        self._last_lane_plan = -1e9
        #: where plans to cross the lanes were adopted: mission id, position, plan
        #: number, and the lanes' strips the path they replaced ran into
        self._lane_plan_spots: list[tuple[str, Array, int, list[Polygon]]] = []
        self._way_hold = False
        #: since when the robot stands at the edge of a lane ahead, looking along it; and
        #: until when it may drive into that lane (it looked)
        self._lane_look_since: float | None = None
        self._lane_cleared_until = -1e9
        self._escaping = False
        self._left_path = False
        self._escape_target: Array | None = None
        #: how many of the discs the way out was chosen against had an assumed velocity
        self._escape_assumed = 0
        self.sight_speed = self.spec.max_speed
        self.last_escape: Escape | None = None
        #: while escaping, the command at a moment of the tick (see ``_move``)
        self._steer: Callable[[float], Array] | None = None
        self._free_cache: tuple[tuple[int, int], World, FreeGrid] | None = None
        self._scene_cache: tuple[tuple[int, int], Scene] | None = None

    # -- bus -------------------------------------------------------------------------

    def _next(self, key: str) -> int:
        self.seq[key] = self.seq.get(key, 0) + 1
        return self.seq[key]

    def _put(self, key: str, msg: BaseModel) -> None:
        self.bus.put(key, encode(msg))

    def start(self) -> None:
        k = self.keys
        if isinstance(self._planner_pool, PlannerProcess):
            # the planner process up, its code loaded, before the robot says it is (its
            # first plan waited for that: 6 s in launches of warehouse6 on two cores)
            try:
                self._planner_pool.submit(warm, self.opts.planner).result(timeout=60.0)
            except (TimeoutError, RuntimeError) as e:
                print(f"robot {self.id}: the planner process is not ready ({e}); its "
                      "plans wait for it", file=sys.stderr, flush=True)
        self.handles += [
            self.bus.subscribe(k.map, self._on_map),
            self.bus.subscribe(k.all_poses, self._on_pose),
            self.bus.subscribe(k.all_paths, self._on_path),
            self.bus.subscribe(k.all_missions, self._on_mission),
            self.bus.subscribe(k.replan(self.id), self._on_replan),
            self.bus.subscribe(k.all_movers, self._on_movers),
            self.bus.token(k.alive(self.id)),
            self.bus.watch_alive(k.all_alive, self._on_alive),
        ]
        for payload in self.bus.query(k.map, b"", timeout_s=1.0):
            self._on_map(k.map, payload)
        self.event("started", "robot process up")

    def stop(self) -> None:
        self.stop_flag.set()
        self._planner_pool.shutdown(wait=False, cancel_futures=True)
        for h in self.handles:
            h.undeclare()
        self.handles.clear()

    def _on_map(self, key: str, payload: bytes) -> None:
        try:
            msg = decode(MapMsg, payload)
        except ValidationError:
            return
        with self.lock:
            if msg.version > self.map_msg.version:
                now = {o.id for o in msg.obstacles}
                self._gone += [Polygon(o.polygon, o.holes) for o in self.map_msg.obstacles
                               if o.source == "discovered" and o.id not in now]
                self.map_msg = msg
                self._map_geoms = None
                self._known_geom = None
                self._map_changed = True

    def _from_other(self, model: type[_Sent], payload: bytes) -> _Sent | None:
        """A message another robot sent, or None (malformed, or this robot's own)."""
        try:
            msg = decode(model, payload)
        except ValidationError:
            return None
        return None if msg.robot_id == self.id else msg

    def _on_pose(self, key: str, payload: bytes) -> None:
        pose = self._from_other(Pose, payload)
        if pose is None:
            return
        with self.lock:
            if pose.robot_id in self.gone:
                return
            o = self.others.get(pose.robot_id)
            if o is None:
                self.others[pose.robot_id] = Other(pose, self.clock.now_ns())
            else:
                o.pose, o.seen_ns = pose, self.clock.now_ns()

    def _on_alive(self, key: str, alive: bool) -> None:
        """A robot known lost is dropped (until then a silent one is a still obstacle)."""
        rid = self.keys.robot_id_of(key)
        if rid is None or rid == self.id:
            return
        with self.lock:
            if alive:
                self.gone.discard(rid)
            else:
                self.gone.add(rid)
                self.others.pop(rid, None)

    def _on_path(self, key: str, payload: bytes) -> None:
        msg = self._from_other(PathMsg, payload)
        if msg is None:
            return
        with self.lock:
            o = self.others.get(msg.robot_id)
            if o is not None:
                o.path = [tuple(p) for p in msg.points]  # type: ignore[misc]

    def _on_movers(self, key: str, payload: bytes) -> None:
        msg = self._from_other(MoversMsg, payload) if self.opts.share_movers else None
        if msg is None:
            return
        with self.lock:
            old = self.shared.get(msg.robot_id)
            if old is None or msg.stamp_ns >= old.stamp_ns:
                self.shared[msg.robot_id] = msg

    def _on_mission(self, key: str, payload: bytes) -> None:
        try:
            m = decode(Mission, payload)
        except ValidationError:
            return
        with self.lock:
            self.inbox_missions.append(m)
            # remember other robots' mission priorities for the yielding rule
            if m.robot and m.robot != self.id and m.robot in self.others:
                self.others[m.robot].priority = m.priority

    def _on_replan(self, key: str, payload: bytes) -> None:
        try:
            req = decode(ReplanRequest, payload)
        except ValidationError:
            return
        with self.lock:
            self.replan_requested = req.reason
            self.replan_stamp = req.stamp_ns
            self.replan_map_version = req.map_version

    # -- messages out ----------------------------------------------------------------

    def event(self, kind: EventKind, reason: str = "", **detail: object) -> None:
        key = self.keys.events(self.id)
        self._put(
            key,
            Event(
                stamp_ns=self.clock.now_ns(), seq=self._next(key), robot_id=self.id, kind=kind,
                reason=reason, mission_id=self.mission.id if self.mission else None,
                x=self.robot.x, y=self.robot.y, detail=dict(detail),
            ),
        )

    def publish_pose(self) -> None:
        key = self.keys.pose(self.id)
        r = self.robot
        self._put(
            key,
            Pose(
                stamp_ns=self.clock.now_ns(), seq=self._next(key), robot_id=self.id,
                x=r.x, y=r.y, theta=r.theta, vx=r.vx, vy=r.vy, radius=self.radius,
                state=self.state, mission_id=self.mission.id if self.mission else None,
                plan_no=self.plan_no,
            ),
        )

    # -- helpers ---------------------------------------------------------------------

    @property
    def position(self) -> Array:
        return np.array([self.robot.x, self.robot.y])

    def sim_s(self) -> float:
        return (self.clock.now_ns() - self.t0_ns) / 1e9

    def _known_geometry(self) -> BaseGeometry:
        """The map's obstacles and what this robot reported, prepared for point tests."""
        geom = self._known_geom  # the map's callback may reset it meanwhile
        if geom is None:
            geom = shapely.union_all([self.map_geometry(), *self.sensed])
            shapely.prepare(geom)
            self._known_geom = geom
        return geom

    def _surveyed(self) -> BaseGeometry:
        """The map's known obstacles (not those found by the robots) and the walls,
        prepared."""
        key = self.map_msg.version
        if self._surveyed_cache is None or self._surveyed_cache[0] != key:
            geoms: list[BaseGeometry] = [
                Polygon(o.polygon, o.holes) for o in self.map_msg.obstacles
                if o.source == "known"
            ]
            geoms.append(box(*self.map_msg.bounds).exterior)
            geom = shapely.union_all(geoms)
            shapely.prepare(geom)
            self._surveyed_cache = (key, geom)
        return self._surveyed_cache[1]

    _surveyed_cache: tuple[int, BaseGeometry] | None = None

    def map_geometry(self) -> BaseGeometry:
        if self._map_geoms is None:
            polys = [Polygon(o.polygon, o.holes) for o in self.map_msg.obstacles]
            self._map_geoms = shapely.union_all(polys) if polys else Polygon()
        return self._map_geoms

    def live_others(self) -> list[tuple[str, Other]]:
        now = self.clock.now_ns()
        limit = self.opts.pose_timeout_s * 1e9
        with self.lock:
            return [
                (k, o if now - o.seen_ns <= limit else _standing(o))
                for k, o in self.others.items()
            ]

    def my_priority(self) -> tuple[int, str]:
        return _priority_key(self.mission.priority if self.mission else -(10**9), self.id)

    def _rest(self) -> list[tuple[float, float]] | None:
        """The path's vertices from the point nearest the robot to its end (asked for
        several times a tick)."""
        if self.path is None or len(self.path) < 2:
            return None
        here = (self.robot.x, self.robot.y)
        memo = self._rest_memo
        if memo is not None and memo[0] is self.path and memo[1] == here:
            return memo[2]
        pts = self.path.tolist()
        rest = cut(pts, locate(pts, *here), math.inf)
        self._rest_memo = (self.path, here, rest)
        return rest

    _rest_memo: tuple[Array, tuple[float, float], list[tuple[float, float]] | None] | None = None

    def ahead(self, distance: float) -> LineString | None:
        """The remaining path from the robot's position, cut after ``distance`` metres."""
        rest = self._rest()
        if rest is None:
            return None
        here = (self.robot.x, self.robot.y)
        if math.hypot(rest[0][0] - here[0], rest[0][1] - here[1]) > 1e-9:
            rest = [here, *rest]
        part = cut(rest, 0.0, distance)
        return None if part is None else LineString(part)

    # -- planning (step A) -----------------------------------------------------------

    def plan(
        self, reason: str, trigger_ns: int | None = None,
        keep_out: list[BaseGeometry] | None = None, on_the_move: bool = False,
        lanes_only: bool = False,
    ) -> bool:
        """Plan from here to the mission goal; publish the path. False when no path exists.

        ``trigger_ns`` is when what caused the plan was first seen (for latency figures).
        With ``keep_out`` (the ways of moving objects) the plan must keep out of those
        too, or nothing is adopted: the robot keeps its path (and holds before them).
        A plan keeps out of the moving objects' lanes (:meth:`lane_keep_out`) if it can,
        and with ``lanes_only`` must (or nothing is adopted).
        ``on_the_move`` (a plan made while moving objects are about, or while driving):
        its budget is ``reactive_plan_s`` of simulated time (at ``--time-scale K``, a
        K-th of that in wall time); the planner then returns the best path it has (its
        roadmap seeds are valid). Made at once, in the calling thread; the control loop
        has its plans made by its planner (a process of its own) while it goes on:
        :meth:`replan` (the robot holds meanwhile) and :meth:`plan_later` (a tentative
        plan, with ``keep_out`` or ``lanes_only``: the robot keeps its path meanwhile).
        """
        job = self._plan_job(reason, trigger_ns, keep_out, on_the_move, lanes_only)
        return job is not None and self._finish_plan(job, self._solve(job))

    def plan_later(
        self, reason: str, keep_out: list[BaseGeometry] | None = None,
        lanes_only: bool = False, max_length: float = math.inf,
        crossed: list[Polygon] | None = None,
    ) -> bool:
        """Start a tentative plan (:meth:`plan` with ``keep_out`` or ``lanes_only``: the
        robot keeps its path unless one is found, no longer than ``max_length``) by the
        planner. The control loop goes on meanwhile and adopts the path at the first
        tick after it is found (:meth:`_collect_plan`); made inline (a manual clock), it
        is adopted at once, as :meth:`plan` would. False if a plan is running already or
        none could be started. ``crossed``: for a plan to cross the lanes, the strips
        the path ran into (remembered with it, :meth:`_back_where_lanes_turned_it`)."""
        if self._job is not None:
            return False
        job = self._plan_job(reason, None, keep_out, True, lanes_only)
        if job is None:
            return False
        job.max_length = max_length
        job.crossed = list(crossed or [])
        self._send(job)
        self._collect_plan()
        return True

    def replan(
        self, reason: str, on_fail: Callable[[], None], trigger_ns: int | None = None,
        on_the_move: bool = False, max_length: float = math.inf,
    ) -> bool:
        """:meth:`plan` made by the planner, the control loop going on meanwhile: the
        robot holds (brakes, and still gets out of a moving object's way) until the path
        is adopted, at the first tick after it is found; ``on_fail`` runs at that tick
        if none is (or only one longer than ``max_length``). A tentative plan running
        is given up. True when the path was adopted at once (made inline: a manual
        clock)."""
        job = self._plan_job(reason, trigger_ns, None, on_the_move, False)
        assert job is not None
        job.on_fail = on_fail
        job.max_length = max_length
        return self._submit(job)

    def _submit(self, job: _PlanJob) -> bool:
        before = self.plan_no
        self._send(job)
        self._collect_plan()
        return self.plan_no != before

    def _send(self, job: _PlanJob) -> None:
        pool = self._planner_pool
        job.future = (
            pool.submit(solve, job.request) if isinstance(pool, PlannerProcess)
            else pool.submit(self._solve, job)
        )
        self._job = job

    @property
    def planning(self) -> bool:
        """The planner is making a plan."""
        return self._job is not None

    @property
    def holding_for_plan(self) -> bool:
        """The planner is making a plan that is not tentative: the robot holds."""
        return self._job is not None and not self._job.tentative

    def _collect_plan(self) -> None:
        """Adopt (or give up) the planner's plan once it is done."""
        job = self._job
        if job is None or job.future is None or not job.future.done():
            return
        self._job = None
        error: str | None = None
        try:
            found = job.future.result()
        except WorkerGone as e:
            if job.resent < PLAN_RESENDS:
                # the planner process ended (killed, out of memory): a new one makes it
                print(f"robot {self.id}: {e}; sending the plan again", file=sys.stderr,
                      flush=True)
                job.resent += 1
                self._send(job)
                return
            error = f"{e}, {job.resent + 1} times for this plan"
        except CancelledError:  # the robot is stopping
            return
        except Exception as e:  # the planner raised (in its process: a RuntimeError)
            error = str(e) if str(e).startswith("the planner failed") else (
                f"the planner failed: {type(e).__name__}: {e}")
        current = (
            self.mission is not None and self.mission.id == job.mission_id
            and self.plan_no == job.plan_no and not (job.tentative and self.aside)
        )
        if error is not None:
            print(f"robot {self.id}: {error}", file=sys.stderr, flush=True)
            if current and not job.tentative:
                # the robot holds for this plan: it stops there and says why (a
                # tentative one is only dropped: the robot keeps its path)
                self._fail(error)
            return
        if not current:
            # the mission ended, a path was adopted meanwhile, or the robot stepped aside
            # since a tentative plan began (a plan not tentative ends a step aside)
            return
        if found is not None:
            here = self._from_here(job, found)
            if here is None and not job.tentative:
                # found, but the robot moved meanwhile (out of a moving object's way)
                # and cannot go straight back to it: plan again from where it is
                again = self._plan_job(job.reason, job.trigger_ns, None, job.on_the_move,
                                       False, begin=False)
                assert again is not None
                again.on_fail, again.max_length = job.on_fail, job.max_length
                self._submit(again)
                return
            found = here
        if not self._finish_plan(job, found) and job.on_fail is not None:
            job.on_fail()

    def _from_here(self, job: _PlanJob, found: Solved) -> Solved | None:
        """A path found from where the robot was when planning began, from where it is
        now: on from the point of its first stretch nearest the robot, if the straight
        way there is free (else None)."""
        pts, attempt = found.path, found.attempt
        p = self.position
        if float(np.linalg.norm(pts[0] - p)) <= 1e-9:
            return found
        coords = pts.tolist()
        head = cut(coords, 0.0, float(np.linalg.norm(pts[0] - p)) + 1.0)
        rest = cut(coords, locate(head or coords[:1], float(p[0]), float(p[1])), math.inf)
        if rest is None:
            rest = [coords[-1]]
        if len(rest) > 1 and math.hypot(rest[0][0] - p[0], rest[0][1] - p[1]) <= 1e-9:
            rest = rest[1:]  # the robot is on the path
        out = np.vstack([p, np.asarray(rest, dtype=float)])
        if not job.request.world(attempt).segments_valid(out[:1], out[1:2])[0]:
            return None
        return found._replace(path=out)

    def _plan_job(
        self, reason: str, trigger_ns: int | None, keep_out: list[BaseGeometry] | None,
        on_the_move: bool, lanes_only: bool, begin: bool = True,
    ) -> _PlanJob | None:
        """What a plan needs, taken now (the planner reads nothing else); one not
        tentative begins (``_begin_plan``) unless ``begin`` is False (a plan made again)."""
        assert self.mission is not None
        lanes = self.lane_keep_out()
        if lanes_only and not lanes:
            return None
        tentative = keep_out is not None or lanes_only
        if not tentative and begin:
            self._begin_plan(reason)
        goal = np.array(self.mission.goal, dtype=float)
        still = [
            Point(o.pose.x, o.pose.y).buffer(o.pose.radius + self.opts.robot_margin * 0.5)
            for _, o in self.live_others()
            if math.hypot(o.pose.vx, o.pose.vy) < 0.05
            and math.hypot(o.pose.x - goal[0], o.pose.y - goal[1]) > o.pose.radius + self.radius
        ]
        attempts: list[tuple[float, list[BaseGeometry]]] = [
            (self.radius + self.opts.clearance, still),
            (self.radius + self.opts.clearance * 0.3, still),
            (self.radius, []),
        ]
        if keep_out is not None:
            attempts = [(r, [*extra, *keep_out]) for r, extra in attempts[:2]]
        keep_lanes = [False] * len(attempts)
        if lanes_only:
            attempts, keep_lanes = attempts[:2], [True, True]
        elif lanes:
            # first a path that only crosses the lanes of moving objects
            attempts, keep_lanes = [attempts[0], *attempts], [True, *keep_lanes]
        per_m, metres = self.opts.lane_detour_per_m, self.opts.lane_detour_m
        budget = self.opts.plan_time_limit_s
        if on_the_move or tentative:
            budget = min(budget, self.opts.reactive_plan_s / self.clock.scale)
        request = PlanRequest(
            attempts=tuple((r, tuple(extra)) for r, extra in attempts),
            map_msg=self.map_msg, sensed=tuple(self.sensed), start=self.position, goal=goal,
            budget_s=budget, planner=self.opts.planner, seed=self.opts.seed + self.plan_no,
            start_slack=self.start_slack, lanes=tuple(lanes), keep_lanes=tuple(keep_lanes),
            lane_detour=None if math.isinf(metres) else (per_m, metres),
        )
        return _PlanJob(
            reason=reason,
            trigger_ns=trigger_ns if trigger_ns is not None else self.clock.now_ns(),
            tentative=tentative, on_the_move=on_the_move or tentative, request=request,
            mission_id=self.mission.id, plan_no=self.plan_no,
        )

    def _solve(self, job: _PlanJob) -> Solved | None:
        """The plan of ``job`` made here (inline, or on a planner thread): its path (from
        its start), the attempt that found it, the planner's name and the planning time
        (ms); None if no attempt finds one."""
        return solve(job.request)

    def _finish_plan(self, job: _PlanJob, found: Solved | None) -> bool:
        self.too_long = None
        if found is None:
            return False
        if path_length(found.path) > job.max_length:
            self.too_long = path_length(found.path)
            return False
        if job.tentative:
            self._begin_plan(job.reason)
        self._trigger_ns = job.trigger_ns
        self._adopt(found.path, found.planner, found.ms, job.reason, job.request.map_msg,
                    job.request.keeps_lanes(0), found.declined)
        if job.reason == LANE_PLAN_REASON:
            self._lane_plan_spots.append(
                (job.mission_id, job.request.start.copy(), self.plan_no, job.crossed)
            )
        return True

    def _begin_plan(self, reason: str) -> None:
        self.state = "planning" if self.plan_no == 0 else "replanning"
        self.publish_pose()
        if self.plan_no > 0:
            self.replans += 1
            self.event("replanning", reason)

    @property
    def start_slack(self) -> float:
        """How far a plan may move its start out of an inflated margin to a free point."""
        return 3 * max(self.radius, 0.5) + self.opts.clearance

    def _adopt(
        self, pts: Array, planner: str, compute_ms: float, reason: str, made_on: MapMsg,
        lanes_first: bool = False, declined: tuple[float, float] | None = None,
    ) -> None:
        """Follow ``pts``, a plan made on the map ``made_on`` (the path message gives its
        version; a newer map is checked against the path at the next tick). Told in the
        "planned" event: whether the plan first tried to keep out of the lanes
        (``lanes_first``), and ``declined``, a way round them found first and not taken
        (its length and the longest allowed)."""
        assert self.mission is not None
        self.plan_no += 1
        self.path = pts
        self._path_made_on = self._path_map = made_on
        self.follower = PathFollower(pts)
        self.aside = False  # a path to the goal ends any stepping aside
        key = self.keys.path(self.id)
        self._put(
            key,
            PathMsg(
                stamp_ns=self.clock.now_ns(), seq=self._next(key), robot_id=self.id,
                points=[(float(x), float(y)) for x, y in pts], planner=planner,
                length=path_length(pts), compute_ms=compute_ms, plan_no=self.plan_no,
                mission_id=self.mission.id, map_version=made_on.version, reason=reason,
                trigger_ns=self._trigger_ns,
            ),
        )
        self.state = "moving"
        self.blocked_since = None
        self.still_since = None
        self.hold_since = None
        self._held_from = None
        extra: dict[str, object] = {"lanes_first": lanes_first}
        if declined is not None:
            extra["lanes_declined_m"] = [round(declined[0], 1), round(declined[1], 1)]
        self.event("planned", reason, plan_no=self.plan_no, length=path_length(pts), **extra)

    # -- missions --------------------------------------------------------------------

    def _take_missions(self) -> None:
        with self.lock:
            inbox, self.inbox_missions = self.inbox_missions, []
        for m in inbox:
            if self.mission is not None and m.id == self.mission.id:
                if m.state == "cancelled":
                    self.event("cancelled", m.reason or "cancelled")
                    self._end("idle")
                elif m.robot != self.id or m.state in ("queued", "failed", "succeeded"):
                    # taken back (this robot was declared lost meanwhile): drop it quietly
                    self._end("idle")
                continue
            if m.robot == self.id and m.state == "assigned" and self.mission is None:
                self.mission = m
                self.plan_no = 0
                self.replans = 0
                self.sensed_before = len(self.sensed)
                self.replan("initial", lambda: self._fail("no path to the goal on the known map"))

    def _end(self, state: RobotState) -> None:
        self.mission = None
        self.path = None
        self.state = state
        self.aside = False
        self._stopped_plan = None
        self._held_from = None
        self._job = None  # a plan running is given up
        self.follower.stop()

    def _fail(self, reason: str) -> None:
        self.event("failed", reason)
        self._end("failed")

    # -- sensing ---------------------------------------------------------------------

    def sense(self, t: float) -> list[Polygon]:
        """One sweep; returns the objects it shows that are not on the map."""
        others = [
            (o.pose.x, o.pose.y, o.pose.radius) for _, o in self.live_others()
        ]
        scene = self.truth.scene(t, others if others else None)
        pose = (self.robot.x, self.robot.y, self.robot.theta)
        discs = [(x, y, r + 0.1) for x, y, r in others]
        # and what the sensors would read if the world were the robot's own map
        expected = self._map_scene().with_discs(discs if discs else None)
        sweep, expect = self.sensors.sweep_expecting(pose, scene, expected)
        assert expect is not None
        self.sight_speed = self._speed_within_sight(sweep)
        if self.clock.now_s() - self._last_scan_pub >= 1.0 / self.opts.scan_publish_hz:
            self._last_scan_pub = self.clock.now_s()
            self._publish_scan(sweep)
        if self._map_changed:
            self._map_changed = False
            self._drop_gone()
            self.estimator.set_known([self.map_geometry(), *self.sensed])
        hits = sweep.hits()
        # a return the map explains, but nearer than the map (and the other robots)
        # would give along that sensor, is something in front of it: fresh too
        by_map, by_robots, by_surveyed = self.estimator.explanations(
            hits, discs if discs else None, self._surveyed()
        )
        new = ~(by_map | by_robots)
        new |= self._nearer_than_map(sweep, expect)
        fresh = hits.points[new]
        cones = Cones.from_sweep(sweep)
        # a sign of motion: the object behind a return came into space an earlier sweep
        # saw free, or one seen near it before has left (a static object's face never
        # lies in free space, however its returns shift)
        known = self._known_geometry()
        fresh_hits = hits.subset(new)
        moving = self.free_space.moving(
            fresh_hits, cones, t,
            lambda q: ~np.asarray(shapely.contains_xy(known, q[:, 0], q[:, 1]), dtype=bool),
        )
        # returns only a found object's outline explains are watched for motion too:
        # an outline is an estimate, maybe of a moving object's returns, and a mover
        # inside it gives returns the map explains (traced, crossing4: a robot took the
        # cart crossing its line of sight 13 m off for a standing object; when the cart
        # came back through that outline the robot tracked nothing until the cart was
        # 3 m off, and met it). Those moving feed the tracker, not the estimator.
        found = by_map & ~by_surveyed & ~by_robots & ~new
        surveyed = self._surveyed()
        found_moving = np.zeros(len(hits), dtype=bool)
        if found.any():
            found_moving[found] = self.free_space.moving(
                hits.subset(found), cones, t,
                lambda q: ~np.asarray(shapely.contains_xy(surveyed, q[:, 0], q[:, 1]),
                                      dtype=bool),
            )
        # what the sweeps saw, for the sign that an object seen before has left: the
        # fresh returns only (those of found outlines, stored too, showed a pallet's
        # face leaving between the samples of an old arc: in process, warehouse6
        # seed 77, a one-hit phantom track on pallet2 sent a robot against a shelf)
        self.free_space.add(t, cones, fresh_hits)
        self._look_through_found(t, hits)
        # seen from where the robot has stood for a while, a static object's returns pile
        # up where they were: a return with no old one near it moves (an object crossing
        # a wide cone's face shows no free-space sign until it enters the next cone)
        self._recent_xy.append((t, self.robot.x, self.robot.y))
        while self._recent_xy and self._recent_xy[0][0] < t - 1.0:
            self._recent_xy.popleft()
        if self._recent_xy[0][0] <= t - 0.8 and all(
            math.hypot(x - self.robot.x, y - self.robot.y) < 0.1 for _, x, y in self._recent_xy
        ):
            moving |= ~self.estimator.persistent(fresh, t, min_age_s=0.8, radius_m=0.3)
        steady = ~moving
        self.fresh = fresh
        self.fresh_steady = steady
        # what escapes keep off: returns the surveyed map (the known obstacles, whose
        # outlines are exact, and the walls) does not explain: an object not on the map
        # yet, another robot, or an object found (its outline is an estimate, and the
        # object can reach past it: traced, an escape beside a pallet's outline drove
        # into the pallet). Those of a shelf are on the map already, and a wide cone's
        # return, placed on its axis, can lie well off the shelf's face.
        self._last_hits = hits.points[new | ~by_surveyed]
        # the moving objects: this sweep's fresh returns, and those in found outlines
        # that moved
        pick = new | found_moving
        lateral = hits.ranges * np.tan(hits.half_angle)
        shows = np.zeros(len(hits), dtype=bool)
        shows[new] = moving
        shows |= found_moving
        covs = return_covariances(
            hits.directions[pick], hits.ranges[pick], hits.sigma[pick], hits.half_angle[pick]
        )
        # each group's disc is fitted to every sensor's reading (robots/movers.py)
        hit_cone = Cones.of_hits(sweep)[pick]
        viewer = self.position

        def refine(mask: npt.NDArray[np.bool_], c: Array) -> tuple[Array, Array, float] | None:
            return fit_disc(cones, np.unique(hit_cone[mask]), c, viewer)

        self.movers = _clusters(hits.points[pick], 3.0, moving=shows[pick], min_moving=0.3,
                                covs=covs, lateral=lateral[pick],
                                viewer=self.position, refine=refine)
        self._track_movers(t)
        self._publish_movers(t)
        self.estimator.add(hits, t, discs if discs else None, explained=by_map | by_robots,
                           moving=shows & new)
        return [e.geometry() for e in self.estimator.estimates(t)]

    def _look_through_found(self, t: float, hits: Hits) -> None:
        """Report gone the discovered objects on the map that the sensors have seen free
        space through for ``clear_after_s``: ``clear_free_share`` of the object's area
        (less what lies in known obstacles: a sensor never sees into those) in the free
        space of the last sweeps, and no return of a sweep in it, checked every half
        second. A real object under an outline gives returns on its face, inside the
        outline, and its own area is never free. Why: a moving object's returns taken
        for a static object's stayed on the map for the whole run (traced in recorded
        warehouse6 runs: 22 such objects in the forklift's lane in 84 launches), and
        robots went round them."""
        if self.opts.clear_after_s <= 0 or t - self._last_through_check < 0.5:
            return
        self._last_through_check = t
        here = Point(self.robot.x, self.robot.y)
        reach = self.sensors.max_range + self.radius
        near = [(o, poly) for o in self.map_msg.obstacles
                if o.source == "discovered" and self._cleared.get(o.id) != o.polygon
                and (poly := Polygon(o.polygon, o.holes)).distance(here) <= reach]
        seen: dict[str, float] = {}
        if not near:
            self._seen_through = seen
            return
        surveyed = self._surveyed()
        off_survey = ~np.asarray(
            shapely.dwithin(surveyed, shapely.points(hits.points), 0.3), dtype=bool
        ) if len(hits) else np.zeros(0, dtype=bool)
        returns = hits.points[off_survey]
        for o, poly in near:
            pts = inside_points(poly)
            pts = pts[~np.asarray(shapely.contains_xy(surveyed, pts[:, 0], pts[:, 1]),
                                  dtype=bool)]
            if len(pts) == 0:
                continue
            if len(returns) and shapely.contains_xy(poly, returns[:, 0], returns[:, 1]).any():
                continue
            if float(self.free_space.covers(pts, t).mean()) < self.opts.clear_free_share:
                continue
            seen[o.id] = since = self._seen_through.get(o.id, t)
            if t - since >= self.opts.clear_after_s:
                self._clear(o.id, o.polygon)
        self._seen_through = seen

    def _clear(self, oid: str, outline: list[Coord]) -> None:
        """Report the discovered object ``oid`` gone (the coordinator takes it off the map)."""
        self._cleared[oid] = outline
        key = self.keys.obstacle_reports
        self._put(
            key,
            ObstacleReport(
                stamp_ns=self.clock.now_ns(), seq=self._next(key), robot_id=self.id,
                polygon=list(outline), x=self.robot.x, y=self.robot.y, clears=oid,
                map_version=self.map_msg.version,
            ),
        )
        self.event("obstacle_cleared", f"saw free space through obstacle {oid}",
                   obstacle=oid, polygon=[list(p) for p in outline])

    def _drop_gone(self) -> None:
        """Drop this robot's own reports that lie mostly in the outlines of discovered
        objects taken off the map (less what the map still holds)."""
        with self.lock:
            gone, self._gone = self._gone, []
        if not gone or not self.sensed:
            return
        area = shapely.union_all(gone).difference(self.map_geometry())
        keep = [p for p in self.sensed if p.intersection(area).area < 0.5 * p.area]
        if len(keep) != len(self.sensed):
            self.sensed = keep
            self._sensed_version += 1
            self._known_geom = None

    def _publish_scan(self, sweep: Sweep) -> None:
        us, ir = sweep.ultrasonic, sweep.infrared
        key = self.keys.scan(self.id)

        def ranges(a: Array) -> list[float | None]:
            return [float(v) if math.isfinite(v) else None for v in a]

        self._put(
            key,
            Scan(
                stamp_ns=self.clock.now_ns(), seq=self._next(key), robot_id=self.id,
                x=self.robot.x, y=self.robot.y, theta=self.robot.theta,
                ultrasonic_angles=[float(b) for b in us.bearings],
                ultrasonic_ranges=ranges(us.ranges_from_center),
                ultrasonic_half_angle=us.half_angle,
                ultrasonic_max_range=us.max_range + us.mount_radius,
                infrared_angles=[float(b) for b in ir.bearings],
                infrared_ranges=ranges(ir.ranges_from_center),
                infrared_max_range=ir.max_range + ir.mount_radius,
            ),
        )

    # -- the control tick (step B) ---------------------------------------------------

    def lookahead(self) -> float:
        v = math.hypot(self.robot.vx, self.robot.vy)
        return (
            stopping_distance(max(v, self.spec.max_speed), self.spec.max_accel)
            + 2 * self.radius
            + self.opts.clearance
            + 1.0
        )

    def blocking_object(self, objects: list[Polygon]) -> Polygon | None:
        """A sensed object (not on the plan's map) within reach of the path ahead."""
        if not objects:
            return None
        ahead = self.ahead(self.sensors.max_range + self.radius)
        if ahead is None:
            return None
        reach = self.radius + self.opts.clearance * 0.5
        for poly in objects:
            if ahead.distance(poly) < reach:
                return poly
        return None

    def robot_conflict(self) -> tuple[str, bool] | None:
        """The robot we must hold for, and whether it physically blocks our path ahead."""
        reach = self.lookahead()
        ahead = self.ahead(reach)
        if ahead is None:
            return None
        mine = self.my_priority()
        x, y = self.robot.x, self.robot.y
        for rid, o in self.live_others():
            gap = self.radius + o.pose.radius + self.opts.robot_margin
            # every point of ``ahead`` lies within ``reach`` of this robot: farther off,
            # neither the other robot nor (past its path's extent) its path can be near
            far = math.hypot(o.pose.x - x, o.pose.y - y)
            near = far <= reach + gap and far > 1e-9
            if near:
                closest = ahead.distance(Point(o.pose.x, o.pose.y))
                # within the gap already (the path ahead starts there), it blocks only
                # a path that leads closer to it: two robots that stood that close
                # each held for the other for good (a ring of 16, r2 and r4 1.3 m apart)
                if closest < gap and closest < far - 0.05:
                    return rid, True
            driving = o.pose.state == "moving" or (
                # holding short of a moving object's way, or dodging one, or braking
                # while it plans: still driving; standing while it plans, its path is
                # about to be replaced, and waiting for it jams a crowd (ring of 16
                # robots: robots held for the old paths of robots that stood planning
                # round them, and 4 of 16 never arrived)
                o.pose.state in ("yielding", "planning", "replanning")
                and math.hypot(o.pose.vx, o.pose.vy) > 0.2
            )
            if _priority_key(o.priority, rid) <= mine or not driving:
                continue
            theirs = self._their_path_ahead(rid, o, self.opts.horizon_s)
            if theirs is not None and far <= reach + theirs[1] + gap \
                    and ahead.distance(theirs[0]) < gap:
                return rid, False
        return None

    def in_the_way_of(self) -> tuple[str, BaseGeometry] | None:
        """A higher-priority robot whose path over the horizon passes through our disc."""
        x, y = self.robot.x, self.robot.y
        mine = self.my_priority()
        for rid, o in self.live_others():
            if _priority_key(o.priority, rid) <= mine or o.pose.state != "moving":
                continue
            theirs = self._their_path_ahead(rid, o, self.opts.horizon_s + 2.0)
            gap = self.radius + o.pose.radius + self.opts.robot_margin
            if theirs is None or math.hypot(o.pose.x - x, o.pose.y - y) > theirs[1] + gap:
                continue
            if theirs[0].distance(Point(x, y)) < gap:
                return rid, theirs[0].buffer(gap)
        return None

    def _their_path_ahead(self, rid: str, o: Other, horizon_s: float) -> _Ahead | None:
        """:func:`_path_ahead` of another robot, and how far from it the farthest vertex
        lies; kept until its next pose or path (asked for several times a tick)."""
        key = (rid, horizon_s)
        memo = self._ahead_memo.get(key)
        if memo is not None and memo[0] is o.pose and memo[1] is o.path:
            return memo[2]
        line = _path_ahead(o, o.pose, horizon_s)
        out = None
        if line is not None:
            xy = shapely.get_coordinates(line)
            out = (line, float(np.hypot(xy[:, 0] - o.pose.x, xy[:, 1] - o.pose.y).max()))
        self._ahead_memo[key] = (o.pose, o.path, out)
        return out

    def step_aside(self, corridor: BaseGeometry) -> bool:
        """Move to the nearest free spot outside ``corridor`` (a temporary path)."""
        world = world_from_map(self.map_msg, self.radius + self.opts.clearance * 0.3, self.sensed)
        p = self.position
        for r in (1.0, 2.0, 3.0, 4.0, 6.0):
            r = r * max(self.radius, 0.5) + self.radius
            ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
            cand = p + r * np.column_stack([np.cos(ang), np.sin(ang)])
            ok = world.points_free(cand) & world.segments_valid(np.repeat(p[None], 16, 0), cand)
            out = ~np.asarray(shapely.intersects_xy(corridor, cand[:, 0], cand[:, 1]))
            ok &= self._clear_of_robots(p, cand)
            good = np.flatnonzero(ok & out)
            if len(good):
                target = cand[good[0]]
                if self.mission is not None:
                    self.plan_no += 1
                    self.path = np.vstack([p, target])
                    self.follower = PathFollower(self.path)
                    self.state = "yielding"
                    self.event("yielding", "stepping aside for a higher-priority robot")
                    self.aside = True
                return True
        return False

    aside: bool = False
    # a plan on the move that failed, to make again once stopped: reason, trigger, failure
    _stopped_plan: tuple[str, int | None, str] | None = None

    def _clear_of_robots(self, p: Array, targets: Array) -> npt.NDArray[np.bool_]:
        """Which straight moves from ``p`` to ``targets`` keep clear of the other robots'
        discs where they are now (their radii, ours and a third of the margin)."""
        segs = shapely.linestrings(
            np.stack([np.repeat(p[None], len(targets), 0), targets], axis=1))
        ok = np.ones(len(targets), dtype=bool)
        for _, o in self.live_others():
            gap = self.radius + o.pose.radius + self.opts.robot_margin / 3
            ok &= ~np.asarray(shapely.dwithin(segs, Point(o.pose.x, o.pose.y), gap), dtype=bool)
        return ok

    def tick(self, dt: float) -> None:
        t = self.sim_s()
        self._take_missions()
        self._collect_plan()
        if t - self._last_sense >= 1.0 / self.opts.sense_hz:
            self._last_sense = t
            self._objects = self.sense(t)
        v_cmd = np.zeros(2)
        self._steer = None
        if self.mission is not None and self.path is not None:
            v_cmd = self._drive(t, dt, self._objects)
        self._move(dt, v_cmd)
        self.publish_pose()

    def _move(self, dt: float, v_cmd: Array) -> None:
        """Drive the robot ``dt`` seconds on ``v_cmd``. A tick later than 1.5 periods
        (``tick_dt`` allows one only while escaping) drives the escape's motion as it
        was rolled out: in steps of one period, steered afresh each step (towards the
        way out's target, or along the path); if the escape ended at this tick, only
        1.5 periods of it (measured in a replay of a busy machine: with one long step
        on the first command, robots whose ticks came late touched shelves;
        docs/benchmarks.md)."""
        period = 1.0 / self.opts.control_hz
        if dt <= LATE_TICK_PERIODS * period + 1e-9:
            self.robot.step(dt, v_cmd)
            return
        steer = self._steer
        if steer is None:
            self.robot.step(LATE_TICK_PERIODS * period, v_cmd)
            return
        n = math.ceil(dt / period - 1e-9)
        h = dt / n
        cmd = v_cmd
        for k in range(n):
            if k:
                cmd = steer(h)
            self.robot.step(h, cmd)

    def _drive(self, t: float, dt: float, objects: list[Polygon]) -> Array:
        assert self.mission is not None and self.path is not None
        goal = np.array(self.mission.goal)
        request = None
        if not self.holding_for_plan:  # else asked for once the plan running is adopted
            with self.lock:
                request, self.replan_requested = self.replan_requested, None
            if request and 0 < self.replan_map_version <= self._path_made_on.version:
                request = None  # the path was made on that map already (0: not said)
        if request and not self.aside:
            self.replan(request, lambda: self._fail("no path after the coordinator's replan "
                                                    "request"), self.replan_stamp)
            if self.mission is None:
                return np.zeros(2)
        elif not self.holding_for_plan and not self.aside:
            crossing = self._new_obstacle_on_path()
            if crossing is not None:
                self.replan(f"obstacle {crossing} came onto the path",
                            lambda: self._fail(f"no path round obstacle {crossing}"),
                            self.clock.now_ns())
                if self.mission is None:
                    return np.zeros(2)
        # arrived?
        if self.aside and np.linalg.norm(self.position - self.path[-1]) < self.opts.goal_tolerance:
            if self.in_the_way_of() is None:
                self.aside = False
                self.replan("resume after stepping aside",
                            lambda: self._fail("no path after stepping aside"))
            return self.brake()
        near_goal = np.linalg.norm(self.position - goal) < self.opts.goal_tolerance
        if near_goal and self.robot.speed < 0.05:
            self.event("arrived", "goal reached", replans=self.replans)
            self._end("arrived")
            return np.zeros(2)
        # moving objects: keep out of their way ahead (plan round it, or hold before
        # it), and out of their reach (hold, or get out of it)
        discs = self._mover_discs()
        self._keep_to_lane_crossings(t, discs)
        stop_at = self._keep_off_mover_ways(t, discs)
        at_lane = self._look_before_lanes(t)
        if at_lane is not None:
            stop_at = at_lane if stop_at is None else min(stop_at, at_lane)
        way_out = self.mover_keep_out(stop_at, discs)
        if way_out is not None:
            if self.state != "yielding":
                self.state = "yielding"
                self.event("yielding", "a moving object is near")
            if way_out.kind == "path":
                self._steer = lambda h: self._capped(self.follower.command(self.robot, h),
                                                     stop_at)
                return self._capped(self.follower.command(self.robot, dt), stop_at)
            target = way_out.target
            if target is not None:
                spec = self.spec
                self._steer = lambda h: toward(self.position, target, spec.max_speed,
                                               spec.max_accel)
            return way_out.command
        if self.holding_for_plan:
            return self.brake()
        if self._left_path:
            # out of a moving object's way, off the path
            self._left_path = False
            if not self._back_to_path("off the path after a moving object",
                                      "no path after getting out of a moving object's way"):
                return self.brake()
        if self._stopped_plan is not None:
            # a plan on the move found nothing within its short budget: stop, then plan
            # from where the robot stands with the full budget (before failing)
            if self.robot.speed >= 0.02:
                return self.brake()
            reason, trigger, failure = self._stopped_plan
            self._stopped_plan = None
            if not self.replan(reason, lambda: self._fail(failure), trigger):
                return self.brake()
        if (self.state == "yielding" and self.hold_since is None and not self._way_hold
                and self._lane_look_since is None):
            self.state = "moving"
        # B: a sensed object blocks the path ahead
        blocker = self.blocking_object(objects)
        if blocker is not None and self._trail_of_a_mover(blocker, discs):
            blocker = None
        if blocker is not None:
            grown = self._grow_sensed(blocker)
            if grown is not None:
                # more of an object already confirmed: no need to stop, replan on the move
                self._report(grown, stopped=False)
                seen = self.t0_ns + int(t * 1e9)
                reason = "more of a sensed object seen"
                stop_first = self._plan_once_stopped(
                    reason, seen, "goal unreachable: the sensed objects close every way")
                if not self.replan(reason, stop_first, seen, on_the_move=True):
                    return self.brake()
                return self.follower.command(self.robot, dt)
            if self.blocked_since is None:
                self.blocked_since = t
                self.state = "blocked"
            near_at = self._confirm_from(blocker, discs)
            if near_at is not None:
                self.still_since = None
                return self._capped(self.follower.command(self.robot, dt),
                                    near_at if stop_at is None else min(stop_at, near_at))
            if self.robot.speed >= 0.02:
                self.still_since = None
            elif self.still_since is None:
                self.still_since = t
            if self.still_since is not None and t - self.still_since >= self.opts.confirm_s:
                support = self._fresh_support(blocker)
                if support == "gone":
                    # nothing there any more: it was a moving object
                    self.estimator.forget(blocker)
                    self._objects = [o for o in self._objects if o is not blocker]
                    self.blocked_since = None
                    self.state = "moving"
                    return self.brake()
                if support == "moving" or self._on_a_mover(blocker, discs):
                    return self.brake()
                self._report(blocker)
                seen = self.t0_ns + int(self.blocked_since * 1e9)
                self.replan("blocked by a sensed object",
                            lambda: self._fail("goal unreachable: the sensed objects close "
                                               "every way"), seen)
            return self.brake()
        if self.blocked_since is not None:
            # it went away (a moving object): carry on, from the path (braking from speed,
            # the robot slid on along its heading, past a turn of the path maybe)
            self.blocked_since = None
            self.still_since = None
            self.state = "moving"
            if not self._back_to_path("off the path after braking",
                                      "no path after braking for an object"):
                return self.brake()
        # other robots
        if (
            self.aside and self.path is not None
            and not self._clear_of_robots(self.position, self.path[-1:])[0]
        ):
            return self.brake()  # stepping aside: never into another robot (it moved)
        if not self.aside:
            way = self.in_the_way_of()
            if (
                way is not None
                and self.robot.speed < 0.05
                and self.hold_since is not None
                and self.step_aside(way[1])
            ):
                return self.brake()
            conflict = self.robot_conflict()
            if conflict is not None:
                rid, _physical = conflict
                if self.hold_since is None:
                    self.hold_since = t
                    if self._held_from is None:
                        self._held_from = t
                    self.state = "yielding"
                    self.event("yielding", f"holding for robot {rid}", robot=rid)
                elif t - self.hold_since > self.opts.wait_limit_s and self.robot.speed < 0.05:
                    self.hold_since = None

                    limit = self.wait_detour_limit(rid, t)

                    def hold_on() -> None:  # nothing better: keep holding
                        self.hold_since = self.sim_s()
                        self.state = "yielding"
                        if self.too_long is not None:
                            self.event(
                                "yielding", f"holding on for robot {rid}: the plan round it "
                                f"is {self.too_long:.0f} m long, waiting so far is worth "
                                f"{limit:.0f} m", robot=rid)

                    self.replan(f"waited {self.opts.wait_limit_s:g} s for robot {rid}", hold_on,
                                max_length=limit)
                return self.brake()
            if self.hold_since is not None:
                self.hold_since = None
                self._held_from = None
                self.state = "moving"
        return self._capped(self.follower.command(self.robot, dt), stop_at)

    #: the length of the last plan found but not taken for its length (metres), if so
    too_long: float | None = None
    #: when the robot began holding for other robots (kept over the plans it tried
    #: meanwhile; None once it goes on)
    _held_from: float | None = None

    def _new_obstacle_on_path(self) -> str | None:
        """The id of an obstacle of the map, new or changed since the map the path was
        last checked against (at first the one it was made on), that the path ahead comes
        within the robot's radius of; each map version is checked once. The coordinator
        asks a robot whose published path an obstacle crosses to replan, but a plan made
        while the map changed is published after the coordinator looked (traced,
        warehouse6: r5's plan round pallet1, made on the map before r2's report of the
        pallet's corner and adopted after it, led into the corner; the robot's sensors
        take returns the map explains for known, so it did not stop)."""
        made_on = self._path_map
        if self.map_msg.version <= made_on.version:
            return None
        self._path_map = self.map_msg
        before = {o.id: (o.polygon, o.holes) for o in made_on.obstacles}
        changed = [o for o in self.map_msg.obstacles if before.get(o.id) != (o.polygon, o.holes)]
        if not changed:
            return None
        rest = self.ahead(math.inf)
        if rest is None:
            return None
        for o in changed:
            if rest.distance(Polygon(o.polygon, o.holes)) < self.radius - 1e-6:
                return o.id
        return None

    def wait_detour_limit(self, rid: str, t: float) -> float:
        """The longest plan the robot takes round robot ``rid`` it has held for, at time
        ``t``: the path ahead plus ``wait_detour`` of the driving at top speed it could
        have done since it began holding; no limit if ``rid`` has no mission (it will
        not move) or the rule is off. A detour costing no more than the wait so far is
        taken, a longer one waited for: a robot in the way mostly moves on (traced,
        warehouse6: r4 and r3 held for each other head-on in the west aisle; after the
        waiting limit r3's plan past r4 was short, r4's round r3 109 m longer, and both
        took theirs)."""
        other = self.others.get(rid)
        if (
            self.opts.wait_detour <= 0 or other is None or other.pose.mission_id is None
            or other.pose.state in ("idle", "arrived", "failed")
        ):
            return math.inf
        rest = self.ahead(math.inf)
        if rest is None:
            return math.inf
        held = t - (self._held_from if self._held_from is not None else t)
        return float(rest.length) + self.opts.wait_detour * self.spec.max_speed * held

    def _back_to_path(self, reason: str, failure: str) -> bool:
        """Go on along the path from where the robot is, after it left it (False: no
        path yet, brake). Near it, from its stretch nearest the robot; further off, a
        straight line back to it could cut a corner (warehouse6: a shelf's, by 0.42 m,
        after a brake from 5 m/s slid 6 m past a turn of the path), so plan from here."""
        if self.path is None:
            return True
        if LineString(self.path).distance(Point(self.robot.x, self.robot.y)) <= 0.3:
            self._rejoin_path()
            return True
        return self.replan(reason, self._plan_once_stopped(reason, None, failure),
                           on_the_move=True)

    def _plan_once_stopped(
        self, reason: str, trigger: int | None, failure: str
    ) -> Callable[[], None]:
        """What a plan on the move that found nothing does: the robot stops, then plans
        again from where it stands with the full budget, failing with ``failure`` only
        if that finds nothing either (``_stopped_plan``)."""
        def stop_first() -> None:
            self._stopped_plan = (reason, trigger, failure)

        return stop_first

    def _rejoin_path(self) -> None:
        """Follow the path on from its stretch nearest the robot. Out of a moving object's
        way the robot can stand back along its path, behind a vertex the follower had
        already turned at; heading for the stretch after that vertex, it would cut the
        corner there (warehouse6: the corner of a shelf, by 4 cm). (A path from the
        robot's position to the point nearest it instead made a sharp corner there,
        which the follower crawls round: the forklift caught two robots so, in process.)"""
        self.follower.rejoin(self.robot.x, self.robot.y)

    def path_speed_cap(self, stop_at: float | None) -> float:
        """The speed along the path: what the sonar sees ahead allows
        (``sight_speed``), and with a moving object's way ahead (``stop_at`` metres
        along the path), no faster than a stop short of it."""
        cap = self.sight_speed
        if stop_at is not None:
            cap = min(cap, math.sqrt(2.0 * self.spec.max_accel * 0.8 * max(stop_at - 0.05, 0.0)))
        return cap

    def _capped(self, cmd: Array, stop_at: float | None) -> Array:
        cap = self.path_speed_cap(stop_at)
        n = float(np.linalg.norm(cmd))
        return cmd * (cap / n) if n > cap else cmd

    def _confirm_from(self, blocker: Polygon, discs: list[Disc]) -> float | None:
        """How far along the path to drive on towards ``blocker`` before standing to
        confirm it (metres), or None to stand here: where the path first comes within the
        infrared sensors' reach of it (from the robot's rim), if that is more than 0.3 m
        on, the robot is on its path (within 0.3 m), the latest sweep shows the object
        steady, off the moving objects, and no other robot is to be held for. Far off,
        only the sonar sees it, a cone's return lies somewhere on an arc metres wide, and
        an object crossing that arc keeps its range: traced, crossing4, a robot stood
        13 m short of the cart crossing its line of sight and confirmed it as a standing
        object. Near, the narrow beams see it, the arcs are short, and what moves has
        moved on."""
        if not self.opts.confirm_near:
            return None
        reach = self.radius + self.sensors.infrared.options.max_range  # from the centre
        if blocker.distance(Point(self.robot.x, self.robot.y)) <= reach + 0.3:
            return None
        ahead = self.ahead(self.sensors.max_range + self.radius)
        if ahead is None or self.path is None:
            return None
        if LineString(self.path).distance(Point(self.robot.x, self.robot.y)) > 0.3:
            # off the path (braking from speed, it slid on): the way back to it is not
            # planned (traced, warehouse6 seed 13: a robot that slid 1.2 m past the
            # start of its new path drove back to it across a shelf's corner)
            return None
        at = _first_along(ahead, [blocker], within=reach)
        if at is None or at <= 0.3:
            return None
        if self._fresh_support(blocker) == "moving" or self._on_a_mover(blocker, discs):
            return None
        if self.robot_conflict() is not None:
            return None  # another robot ahead: stand, as for any blocking object
        return at

    def _fresh_support(self, poly: Polygon) -> str:
        """What the latest sweep says of ``poly``: "static", "moving" or "gone"."""
        if len(self.fresh) == 0:
            return "gone"
        near = np.asarray(
            shapely.dwithin(poly, shapely.points(self.fresh), 0.3), dtype=bool
        )
        if not near.any():
            return "gone"
        return "static" if self.fresh_steady[near].mean() >= 0.7 else "moving"

    def _track_movers(self, t: float) -> None:
        """Match this sweep's sightings of moving objects to the tracks (Kalman filters
        of position and velocity, robots/movers.py).

        A track not seen again is kept for ``mover_memory_s``, moved on by its velocity,
        so that an object lost for a sweep or two is still kept clear of.
        """
        self.tracks.update(t, self.movers)

    def _publish_movers(self, t: float) -> None:
        """Share the tracks whose velocity is known and that this sweep saw (an empty
        message once, when the last of them goes out of sight)."""
        if not self.opts.share_movers:
            return
        seen = [
            trk for trk in self.tracks.tracks if trk.known and t - trk.last_seen < 1e-6
        ]
        if not seen and not self._movers_published:
            return
        self._movers_published = bool(seen)
        key = self.keys.movers(self.id)
        self._put(key, MoversMsg(
            stamp_ns=self.clock.now_ns(), seq=self._next(key), robot_id=self.id,
            movers=[
                MoverTrack(
                    x=float(trk.state[0]), y=float(trk.state[1]),
                    vx=float(trk.state[2]), vy=float(trk.state[3]), radius=trk.radius,
                    cov=[float(c) for c in trk.cov.reshape(-1)],
                    seen_ns=self.t0_ns + round(trk.t * 1e9), hits=trk.hits,
                )
                for trk in seen
            ],
        ))

    def _shared_tracks(self, t: float) -> list[Track]:
        """The other robots' tracks still recent enough, less any that lies on a robot
        (this one included) and moves with it: a robot taken for a moving object."""
        with self.lock:
            msgs = list(self.shared.values())
        if not msgs:
            return []
        bodies = [(self.robot.x, self.robot.y, self.robot.vx, self.robot.vy, self.radius)]
        bodies += [(o.pose.x, o.pose.y, o.pose.vx, o.pose.vy, o.pose.radius)
                   for _, o in self.live_others()]
        out = []
        for msg in msgs:
            for m in msg.movers:
                ts = (m.seen_ns - self.t0_ns) / 1e9
                if t - ts > self.opts.shared_mover_memory_s or not all(
                    math.isfinite(v) for v in (m.x, m.y, m.vx, m.vy, *m.cov)
                ):
                    continue
                trk = Track(m.radius, np.array([m.x, m.y, m.vx, m.vy]),
                            np.array(m.cov, dtype=float).reshape(4, 4), ts, ts, m.hits)
                c = trk.at(t)
                if any(
                    math.hypot(c[0] - x, c[1] - y) < r + 0.5
                    and math.hypot(m.vx - vx, m.vy - vy) < 1.5
                    for x, y, vx, vy, r in bodies
                ):
                    continue
                out.append(trk)
        return out

    def _map_scene(self) -> Scene:
        key = (self.map_msg.version, self._sensed_version)
        if self._scene_cache is None or self._scene_cache[0] != key:
            geoms = [Polygon(o.polygon, o.holes) for o in self.map_msg.obstacles]
            geoms += self.sensed
            edges = [polygon_edges(g) for g in geoms]
            edges.append(polygon_edges(box(*self.map_msg.bounds)))
            self._scene_cache = (key, Scene(np.vstack(edges), np.zeros((0, 3))))
        return self._scene_cache[1]

    def _nearer_than_map(
        self, sweep: Sweep, expect: tuple[Array, Array]
    ) -> npt.NDArray[np.bool_]:
        """For each return of ``sweep`` (in ``sweep.hits()`` order): is it clearly nearer
        than the robot's own map (its obstacles, the walls, the other robots) would
        make that sensor read (``expect``: the ultrasonic and infrared readings against
        the map)? A sonar cone's arc reaching a shelf says nothing of an object in
        front of the shelf; its range does."""
        out = []
        for scan, expected in zip((sweep.ultrasonic, sweep.infrared), expect, strict=True):
            ok = np.isfinite(scan.ranges)
            r = scan.ranges[ok]
            tol = 0.3 + 3.0 * scan.noise_frac * r
            out.append(r < expected[ok] - tol)
        return np.concatenate(out)

    def _speed_within_sight(self, sweep: Sweep) -> float:
        """The cruising speed at which an object coming head-on at ``mover_speed``,
        first seen as far as the sonar sees ahead (the nearest return of the cones
        facing the way the robot goes), can still be got out of the way of: the
        time it takes to close that gap covers a sideways move of its extent, the
        robot's radius and the margin (at full acceleration, after two sweeps).
        Never under ``sight_speed_floor`` of the top speed, nor under 1 m/s."""
        o = self.opts
        us = sweep.ultrasonic
        r = self.robot
        heading = math.atan2(r.vy, r.vx) if r.speed > 0.2 else r.theta
        rel = np.angle(np.exp(1j * (r.theta + us.bearings - heading)))
        front = np.abs(rel) <= us.half_angle + 1e-9
        ranges = us.ranges_from_center[front]
        sight = float(np.min(ranges)) if len(ranges) else math.inf
        sight = min(sight, us.max_range + us.mount_radius)
        side = o.mover_extent + self.radius + o.robot_margin
        t_side = math.sqrt(2.0 * side / self.spec.max_accel) + 2.0 / o.sense_hz
        gap = sight - self.radius - o.mover_extent
        floor = max(o.sight_speed_floor * self.spec.max_speed, min(self.spec.max_speed, 1.0))
        return float(min(self.spec.max_speed, max(floor, gap / t_side - o.mover_speed)))

    def _mover_discs(self) -> list[Disc]:
        """The tracked moving objects as discs at the present time.

        A moving object is seen only by the face it turns to the sensors, and how far
        it reaches behind that face is the least sure part of its fitted disc, so its
        radius gets ``mover_extent`` more; while its velocity is not known yet it
        is taken to come straight at the robot at ``mover_speed`` at least, or, standing
        in a lane in a corridor, to drive along it (:meth:`_along_lane`). A known one
        driving within 45 degrees of such a lane drives along it. One that is known
        to stand still (under 0.5 m/s) is left to the blocking-object rule.

        Another robot's track of an object (``share_movers``) stands in for this
        robot's own tracks of the same object (centres within their radii and 1.5 m)
        whose velocity is less sure, and the other way round: of one object, the
        track with the surest velocity is kept.
        """
        t = self.sim_s()
        own = [(trk, False) for trk in self.tracks.tracks]
        shared = [(trk, True) for trk in self._shared_tracks(t)] if self.opts.share_movers else []
        tracks = own
        if shared:
            accel = self.tracks.accel_sigma

            def vel_sigma2(trk: Track) -> float:
                return float(np.linalg.eigvalsh(trk.predicted(t, accel)[1][2:, 2:])[-1])

            ranked = sorted(own + shared, key=lambda e: (not (e[1] or e[0].known),
                                                         vel_sigma2(e[0])))
            tracks = []
            for trk, from_other in ranked:
                c = trk.at(t)
                if not any(
                    (from_other or o) and float(np.linalg.norm(k.at(t) - c))
                    < k.radius + trk.radius + 1.5
                    for k, o in tracks
                ):
                    tracks.append((trk, from_other))
        out = []
        for trk, from_other in tracks:
            c = trk.at(t)
            vx, vy = float(trk.velocity[0]), float(trk.velocity[1])
            sure = False
            spread = 0.0
            also: tuple[tuple[float, float], ...] = ()
            if trk.known or from_other:
                speed = math.hypot(vx, vy)
                if speed < 0.5:
                    continue  # standing still: the blocking-object rule deals with it
                u = trk.velocity / speed
                sure = speed - 2.0 * math.sqrt(max(float(u @ trk.cov[2:, 2:] @ u), 0.0)) >= 0.5
                fv, fcv = trk.face_velocity()
                if (not sure and float(np.linalg.norm(fv)) < 0.5
                        and float(np.linalg.eigvalsh(fcv)[-1]) <= KNOWN_SIGMA**2):
                    # standing still by the face it turns to the sensors, whose range is
                    # surer than the centre, unless the centre surely moves all the same:
                    # across the line of sight a wide cone's return keeps to its axis,
                    # so the face of an object crossing it 8 m off seems to stand
                    continue
                grow, grow_s = 0.15, 1e9
                h = self._corridor_lane(c)
                along = 0.0 if h is None else float(h @ u)
                if h is not None and abs(along) >= math.sqrt(0.5):
                    # driving within 45 degrees of a lane in a corridor, where an object
                    # can drive only along it: along the lane at its speed, whatever
                    # the track's heading across it (its least sure part) says
                    w = h * math.copysign(speed, along)
                    vx, vy = float(w[0]), float(w[1])
                else:
                    across = np.array([-u[1], u[0]])
                    spread = math.sqrt(max(float(across @ trk.cov[2:, 2:] @ across), 0.0))
            else:
                # not known yet: assume it comes straight at the robot, unless its motion
                # along the line of sight (which the ranges pin down within a few sweeps,
                # long before the motion across it) already says it does not approach;
                # standing in a lane in a corridor, it drives along it (_along_lane)
                to_me = self.position - c
                n = float(np.linalg.norm(to_me))
                if n > 1e-9:
                    u = to_me / n
                    fv, fcv = trk.face_velocity()
                    toward = float(fv @ u)
                    sigma = math.sqrt(max(float(u @ fcv @ u), 0.0))
                    speed = math.hypot(vx, vy)
                    heading = trk.velocity / max(speed, 1e-9)
                    v_sigma = math.sqrt(max(float(heading @ trk.cov[2:, 2:] @ heading), 0.0))
                    # unless the centre is sure to move all the same (across the line
                    # of sight, where the face's range says nothing)
                    if toward + sigma < 0.5 and speed - 2.0 * v_sigma < 0.5:
                        continue
                    speed = max(self.opts.mover_speed, math.hypot(vx, vy))
                    vx, vy = float(u[0] * speed), float(u[1] * speed)
                    ways = self._along_lane(c, u, toward - sigma >= 0.5, speed)
                    if ways:
                        (vx, vy), *rest = ways
                        also = tuple(rest)
                grow, grow_s = 0.5, 1.0
            out.append(Disc(float(c[0]), float(c[1]), vx, vy,
                            trk.radius + self.opts.mover_extent, grow, grow_s, sure, spread,
                            self.opts.mover_extent, also,
                            assumed=not (trk.known or from_other)))
        return out

    def _along_lane(
        self, c: Array, to_me: Array, approaches: bool, speed: float
    ) -> list[tuple[float, float]]:
        """The velocities at ``speed`` of an object whose motion is not known yet, at
        ``c``, if that lies in a straight lane in a corridor (else none: in an open
        hall it may turn anywhere): along the lane, the way that comes nearer when
        ``approaches`` (its range falls, surely) and the line of sight ``to_me`` (a
        unit vector) runs within 60 degrees of the lane, else either way. Where moving
        objects were seen driving along an aisle, one seen there is taken to drive
        along it, not straight at the robot: traced in a process run of
        warehouse6, a robot in the main aisle, seeing the forklift 12 m off and taking
        it to come straight at it, fled across the aisle into the forklift's way, when
        its path into a cross-aisle just ahead kept clear."""
        h = self._corridor_lane(c)
        if h is None:
            return []
        along = float(h @ to_me)
        if approaches and abs(along) >= 0.5:
            w = h * (speed if along > 0 else -speed)
            return [(float(w[0]), float(w[1]))]
        return [(float(h[0] * speed), float(h[1] * speed)),
                (float(-h[0] * speed), float(-h[1] * speed))]

    def _corridor_lane(self, c: Array) -> Array | None:
        """The heading of a straight lane in a corridor holding ``c`` (Lanes.heading_at),
        or None."""
        if self.opts.lane_dash_m <= 0 or len(self.lanes) == 0:
            return None
        return self.lanes_on_map().heading_at(float(c[0]), float(c[1]))

    def cruise_speed(self) -> float:
        """The speed the robot drives at now (its top speed, capped by what its sonar
        sees ahead), half a metre a second at least, for times to get somewhere."""
        return max(min(self.spec.max_speed, self.sight_speed), 0.5)

    def mover_ways(
        self, discs: list[Disc] | None = None, standing_in: bool = False
    ) -> list[Polygon]:
        """The ways of the moving objects whose motion is sure: the strip each disc
        sweeps over the next ``mover_way_s`` seconds, and over the time this robot needs
        to cover the distance to it at its cruising speed (so that a path round the
        strip's far end is one the robot can drive before the object gets there). Of
        one whose motion is not sure yet, the part of the lane it stands in
        (:class:`Lanes`) within as far, either way, at ``mover_speed`` at least. A way
        the robot already stands in is left out (getting out of it is
        ``mover_keep_out``'s business) unless ``standing_in``."""
        o = self.opts
        if o.mover_way_s <= 0:
            return []
        p = Point(self.robot.x, self.robot.y)
        cruise = self.cruise_speed()
        out: list[Polygon] = []
        lanes: list[Polygon] | None = None
        for d in self._mover_discs() if discs is None else discs:
            far = math.hypot(d.x - p.x, d.y - p.y)
            span = min(o.mover_way_s + far / cruise, 5.0 * o.mover_way_s)
            if not d.sure:
                # its motion is not sure yet: nor is its way, unless it stands in a lane
                # where moving objects were seen driving; then it may drive either way
                # along the lane (a forklift coming round a shelf's end is seen for a
                # second or two before its motion is sure, and a robot that drove on
                # into the aisle meanwhile met it there)
                if lanes is None:
                    lanes = self.lanes_on_map().strips() if o.lane_dash_m > 0 else []
                c = Point(d.x, d.y)
                reach = max(math.hypot(d.vx, d.vy), o.mover_speed) * span
                for lane in lanes:
                    if not lane.contains(c):
                        continue
                    way = lane.intersection(c.buffer(reach, quad_segs=8))
                    if way.is_empty or (not standing_in and way.distance(p) < self.radius):
                        continue
                    out.extend(g for g in shapely.get_parts(way.buffer(0.2, quad_segs=4))
                               if isinstance(g, Polygon))
                continue
            line = LineString([(d.x, d.y), (d.x + d.vx * span, d.y + d.vy * span)])
            if not standing_in and line.distance(p) < d.radius + self.radius:
                continue
            out.append(line.buffer(d.radius + 0.2, quad_segs=4))
        return out

    def _keep_off_mover_ways(self, t: float, discs: list[Disc]) -> float | None:
        """How far along its path the robot may still go (metres), or None for no limit.

        When a moving object's way crosses the path ahead, the robot plans round it
        (tried at most once a second, ``plan(keep_out=...)``), taking the plan only if
        it is no more than ``way_detour_s`` of driving longer than the path ahead (a
        way far along an aisle is waited for sooner than driven round by the aisle's
        other end); while no such plan exists it goes on only to a stop short of the
        way (by its radius, ``robot_margin`` and half a metre), and holds there."""
        ways = self.mover_ways(discs)
        reach = self.spec.max_speed * self.opts.mover_horizon_s + self.lookahead()
        ahead = self.ahead(reach)
        if not ways or ahead is None:
            self._release_way_hold()
            return None
        crossing = [w for w in ways if w.intersects(ahead)]
        if not crossing:
            self._release_way_hold()
            return None
        if t - self._last_way_plan >= 1.0:
            # adopted at once (made inline) or at a later tick, it keeps out of the ways
            self._last_way_plan = t
            before = self.plan_no
            longest = math.inf
            if self.opts.way_detour_s > 0:
                rest = self.ahead(math.inf)
                if rest is not None:
                    longest = rest.length + self.cruise_speed() * self.opts.way_detour_s
            self.plan_later("a moving object's way crosses the path", keep_out=ways,
                            max_length=longest)
            if self.plan_no != before:
                self._release_way_hold()
                return None
        # how far along the path the first way begins
        first = _first_along(ahead, crossing)
        if first is None:
            self._release_way_hold()
            return None
        # short enough that, standing there, the object's disc passes ``robot_margin``
        # off (and the disc's growth over the escape horizon)
        stop_at = max(first - self.radius - self.opts.robot_margin - 0.5, 0.0)
        near = stop_at <= stopping_distance(self.robot.speed, self.spec.max_accel) + 1.0
        if near and not self._way_hold:
            self._way_hold = True
            self.state = "yielding"
            self.event("yielding", "holding before a moving object's way")
        return stop_at

    def lanes_on_map(self) -> Lanes:
        """The lanes, each straight one in a corridor going on along its heading up to
        the map's known obstacles or bounds (``lane_extend``, :meth:`Lanes.bound`)."""
        if self.opts.lane_extend:
            self.lanes.bound(("map", self.map_msg.version), self._surveyed())
        else:
            self.lanes.bound(None, None)
        return self.lanes

    def lane_gap_m(self) -> float:
        """Width of the gaps between a lane's dashes: room for this robot to cross,
        with the planned clearance each side and a metre to spare."""
        return 2.0 * (self.radius + self.opts.clearance) + 1.0

    def lane_keep_out(self) -> list[Polygon]:
        """The dashes of the lanes (``lane_dash_m``) less those this robot stands in or
        its goal lies in (a plan must start and end somewhere)."""
        if self.opts.lane_dash_m <= 0 or len(self.lanes) == 0:
            return []
        dashes = self.lanes_on_map().dash_array(self.opts.lane_dash_m, self.lane_gap_m())
        return list(dashes[self._lane_dashes_kept(dashes)])

    def _lane_dashes_kept(self, dashes: npt.NDArray[np.object_]) -> npt.NDArray[np.bool_]:
        ends = [Point(self.robot.x, self.robot.y)]
        if self.mission is not None:
            ends.append(Point(*self.mission.goal))
        room = self.radius + self.opts.clearance + 0.3
        keep = np.ones(len(dashes), dtype=bool)
        for e in ends:
            keep &= shapely.distance(dashes, e) >= room
        return keep

    def _keep_to_lane_crossings(self, t: float, discs: list[Disc]) -> None:
        """Remember where the moving objects whose motion is sure drive (their lanes);
        when the path ahead runs into a lane's dash, plan again to cross the lanes
        through their gaps (at most every 2 s; adopted only if such a path exists)."""
        if self.opts.lane_dash_m <= 0:
            return
        for d in discs:
            if d.sure:
                self.lanes.add(d.x, d.y, d.vx, d.vy, d.radius)
        if t - self._last_lane_plan < 2.0 or len(self.lanes) == 0:
            return
        dashes = self.lanes_on_map().dash_array(self.opts.lane_dash_m, self.lane_gap_m())
        if len(dashes) == 0:
            return
        ahead = self.ahead(self.spec.max_speed * self.opts.mover_horizon_s + self.lookahead())
        if ahead is None:
            return
        # the dashes it runs into, less those of lane_keep_out's exceptions
        hit = np.asarray(shapely.intersects(ahead, dashes), dtype=bool)
        hit &= self._lane_dashes_kept(dashes)
        if not hit.any():
            return
        into = dashes[hit]
        crossings = [(g, u) for g, u in self.lanes.crossings(ahead)
                     if shapely.intersects(g, into).any()]
        if self._back_where_lanes_turned_it(crossings):
            return
        self._last_lane_plan = t
        self.plan_later(LANE_PLAN_REASON, lanes_only=True, crossed=[g for g, _ in crossings])

    def _back_where_lanes_turned_it(self, crossings: list[tuple[Polygon, Array]]) -> bool:
        """Whether the robot is back where a plan to cross the lanes was adopted in this
        mission, another plan having sent it elsewhere since: within ``lane_loop_m`` of
        that place, or, its path ahead running into the same lane (``crossings``: the
        strips it runs into with their headings; one overlapping a strip that path ran
        into) from the same side and crossing it (what of the path ahead lies in the
        strip spans at most ``lane_dash_m`` along the lane's heading: strips are 4-9 m
        wide, and a slanting crossing runs as long in them).
        It then plans no more to cross the lanes there, and goes on along its path (the
        way rule and the look along the lane guard the crossing). Traced: in
        warehouse6 such a plan at the main aisle's west end sent a robot east along
        the south aisle, a plan round the forklift's way sent it back west, over and
        over: it arrived after 1058 s. And such loops where the plans were made 6-9 m
        apart, north of the main aisle in the open hall west of the shelves (254 s
        against 140 s)."""
        if self.mission is None or self.opts.lane_loop_m <= 0:
            return False
        p = self.position
        spots = [(at, crossed) for mid, at, no, crossed in self._lane_plan_spots
                 if mid == self.mission.id and self.plan_no > no]
        if any(float(np.linalg.norm(p - at)) <= self.opts.lane_loop_m for at, _ in spots):
            return True
        if not crossings or not spots:
            return False
        whole = self.ahead(math.inf)
        for strip, u in crossings:
            inside = None if whole is None else whole.intersection(strip)
            if inside is not None and _span_along(inside, u) > self.opts.lane_dash_m:
                continue  # along the lane, not across it
            if any(same_side(strip, u, at, p) and any(strip.intersects(g) for g in crossed)
                   for at, crossed in spots):
                return True
        return False

    def _look_before_lanes(self, t: float) -> float | None:
        """How far along its path the robot may go before a lane it is about to drive
        into (metres), or None for no limit.

        A lane (:class:`Lanes`, where moving objects were seen driving) often runs
        along a main aisle that a robot enters from a cross-aisle, where shelves hide
        what comes along it until the robot is nearly in it (warehouse6: a robot driving
        up a cross-aisle at 4 m/s first saw the forklift coming along the main aisle
        8 m off, too late to stop short of it). So the robot stops short of the lane
        (by its radius and 0.3 m) and stands there ``lane_look_s``, its sonar looking
        along the lane, before it drives in; the moving-object rules deal with what it
        sees. Within a lane already, it goes on."""
        o = self.opts
        if o.lane_look_s <= 0 or len(self.lanes) == 0:
            return None
        strips = self.lanes_on_map().strips()
        if not strips:
            return None
        near = self.radius + 0.3
        p = Point(self.robot.x, self.robot.y)
        if any(g.distance(p) <= near for g in strips):
            self._lane_cleared_until = t + 1.0
        if t <= self._lane_cleared_until:
            # in a lane, or looked along it: on until out of it
            self._lane_look_since = None
            return None
        ahead = self.ahead(stopping_distance(self.spec.max_speed, self.spec.max_accel) + 3.0)
        first = None if ahead is None else _first_along(ahead, strips, near)
        if first is None:
            self._lane_look_since = None
            return None
        if first <= 0.6 and self.robot.speed < 0.05:
            # standing at the lane's edge: look along it, then drive in
            if self._lane_look_since is None:
                self._lane_look_since = t
                self.state = "yielding"
                self.event("yielding", "looking along a moving object's lane before driving in")
            if t - self._lane_look_since >= o.lane_look_s:
                self._lane_look_since = None
                self._lane_cleared_until = t + 3.0
                return None
        else:
            self._lane_look_since = None
        return max(first - 0.25, 0.0)

    def _release_way_hold(self) -> None:
        if self._way_hold:
            self._way_hold = False
            if self.hold_since is None:
                self.state = "moving"

    def _free_world(self) -> tuple[World, FreeGrid]:
        """The free space on the map and the sensed objects, and a grid answering which
        points lie in it (the escape tests some 15,000 points a tick)."""
        key = (self.map_msg.version, self._sensed_version)
        if self._free_cache is None or self._free_cache[0] != key:
            world = world_from_map(self.map_msg, self.radius, self.sensed)
            self._free_cache = (key, world, FreeGrid(world.free_check, world.bounds))
        return self._free_cache[1], self._free_cache[2]

    def mover_keep_out(
        self, stop_at: float | None = None, discs: list[Disc] | None = None
    ) -> Escape | None:
        """What to do about the moving objects, or None when the path ahead keeps clear.

        The robot's motion along its path ahead (speeding up as the follower would)
        is predicted against each tracked object's motion over ``mover_horizon_s``;
        when the smallest gap falls under ``robot_margin`` (a little more while
        already getting out of the way) the robot picks the candidate motion
        (brake, stay on the path, drive to a point around it and stop there) that
        stays in free space and keeps the largest gap, other robots counted too.
        """
        if discs is None:
            discs = self._mover_discs()
        if not discs:
            self._left_path = self._left_path or self._escaping
            self._escape_ended()
            return None
        o = self.opts
        p = self.position
        v = np.array([self.robot.vx, self.robot.vy])
        horizon = o.mover_horizon_s + self.robot.speed / self.spec.max_accel
        reach = self.spec.max_speed * horizon + 1.0
        # short of a moving object's way, the robot goes no further than ``stop_at``
        # (and beyond the horizon by a stop from full speed: the follower slows down
        # before the end of the path it is given)
        reach += stopping_distance(self.spec.max_speed, self.spec.max_accel)
        ahead = self.ahead(reach if stop_at is None else min(reach, stop_at))
        pts = np.asarray(ahead.coords, dtype=float) if ahead is not None else None
        if stop_at is not None and stop_at < 0.1:
            pts = None
        path_cap = self.path_speed_cap(stop_at)
        # going on along the path, rolled out once over the escape's horizon too
        along = going_on(p, v, pts, self.spec.max_speed, self.spec.max_accel,
                         max(horizon, 4.0), cap=path_cap)
        steps = max(round(horizon / 0.1), 1)
        gap = float(min_gap(along[None, :steps], discs, self.radius, 0.1)[0])
        need = o.robot_margin + (0.4 if self._escaping else 0.0)
        if gap >= need:
            if self._escaping:
                self._left_path = True
            self._escape_ended()
            return None
        self._escaping = True
        self._brake_to = None
        robots = [
            Disc(ot.pose.x, ot.pose.y, ot.pose.vx, ot.pose.vy, ot.pose.radius + 0.2, 1.0, 2.0)
            for _, ot in self.live_others()
        ]
        _world, grid = self._free_world()
        # returns of the moving objects themselves close no way out: they move on, and
        # the gaps to their discs already count them
        hits = self._last_hits
        for d in discs:
            if len(hits):
                hits = hits[np.hypot(hits[:, 0] - d.x, hits[:, 1] - d.y) > d.radius]
        seen = cKDTree(hits) if len(hits) else None
        touch = self.radius + 0.05
        # the objects the sensors show off the map (not the moving ones: their discs
        # count them): a sweep's returns are sparse on a face, the estimate covers it
        objects = [g for g in self._objects
                   if not any(g.distance(Point(d.x, d.y)) <= d.radius for d in discs)]
        shown = self._shown_objects(objects)
        # tracks that stand still are objects to drive round, not to dodge (one the
        # robot already stands within is left to the other checks)
        t = self.sim_s()
        still = []
        for trk in self.tracks.tracks:
            if trk.known and float(np.linalg.norm(trk.velocity)) < 0.5:
                c, r = trk.at(t), trk.radius + o.mover_extent + self.radius
                if float(np.linalg.norm(c - p)) >= r:
                    still.append((c, r))

        def on_map(q: Array) -> npt.NDArray[np.bool_]:
            """Free on the map and clear of the tracked objects that stand still."""
            ok = grid.contains(q)
            for c, r in still:
                ok &= np.hypot(q[:, 0] - c[0], q[:, 1] - c[1]) >= r
            return ok

        def seen_free(q: Array) -> npt.NDArray[np.bool_]:
            """As ``on_map``, and clear of what the latest sweep saw off the map."""
            ok = on_map(q)
            if seen is not None:
                d, _ = seen.query(q, k=1, distance_upper_bound=touch)
                ok &= ~np.isfinite(d)
            return ok

        def free(q: Array) -> npt.NDArray[np.bool_]:
            """As ``seen_free``, and clear of the objects estimated off the map."""
            ok = seen_free(q)
            if shown is not None:
                ok &= ~np.asarray(shapely.contains_xy(shown, q[:, 0], q[:, 1]), dtype=bool)
            return ok

        room = self._room_off_estimates(objects)

        def roomy(q: Array) -> npt.NDArray[np.bool_]:
            """As ``free``, and a margin off every object whose outline is an estimate."""
            ok = free(q)
            if room is not None:
                ok &= ~np.asarray(shapely.contains_xy(room, q[:, 0], q[:, 1]), dtype=bool)
            return ok

        ways = self.mover_ways(discs, standing_in=True)

        def out_of_ways(q: Array) -> npt.NDArray[np.bool_]:
            """Out of every moving object's way (by the robot's radius)."""
            pts = shapely.points(q)
            inside = np.zeros(len(q), dtype=bool)
            for w in ways:
                inside |= np.asarray(shapely.dwithin(w, pts, self.radius), dtype=bool)
            return ~inside

        assumed = sum(d.assumed for d in discs)
        keep = self._escape_target
        if assumed < self._escape_assumed:
            # the way out was chosen while an object's motion was assumed (its track
            # not known yet: taken to come at the robot); now that it is measured (or
            # the track is gone), the way out is chosen afresh (traced in process,
            # warehouse6 seed 38: r4 kept fleeing south-west across the main aisle,
            # chosen while the forklift was taken to come north at it, after its track
            # showed it driving west along the aisle, and the forklift caught it there)
            keep = None

        def choose(free: Callable[[Array], npt.NDArray[np.bool_]]) -> Escape:
            return escape(
                p, v, pts, discs, free, self.radius,
                self.spec.max_speed, self.spec.max_accel, o.robot_margin + 0.4,
                horizon_s=max(horizon, 4.0), keep=keep, robots=robots,
                prefer_end=out_of_ways if ways else None, path_cap=path_cap,
                path_rollout=along,
            )

        out = choose(roomy if room is not None else free)
        if out.kind == "none" and room is not None:
            # no way out keeps the margin: the outlines as estimated still count
            out = choose(free)
        if out.kind == "none" and shown is not None:
            # every way out passes through an object estimated off the map (the trail
            # of a moving object's returns can be taken for some): what the sensors
            # show now still counts (traced in the replayed busy machine, seed 4: with
            # the main aisle full of such estimates, r4 fled the forklift past the
            # latest returns of a hidden pallet, into it)
            out = choose(seen_free)
        if out.kind == "none":
            # every way out, braking too, passes near a return the sweep saw off the map
            # (a wide cone's return can lie a metre off a shelf): standing still in front
            # of a moving object is worse than passing near such a return
            out = choose(on_map)
        self._escape_target = out.target
        self._escape_assumed = assumed
        self.last_escape = out
        return out

    _trigger_ns: int | None = None
    _shown: tuple[tuple[Polygon, ...], BaseGeometry | None] = ((), None)

    _room: tuple[object, tuple[Polygon, ...], BaseGeometry | None] = (None, (), None)
    _outlines: tuple[object, list[Polygon]] = (None, [])

    def _room_off_estimates(self, objects: list[Polygon]) -> BaseGeometry | None:
        """The objects whose outline is an estimate (those on the map that robots
        discovered, those this robot sensed, ``objects`` the sensors show off the map)
        grown by the robot's radius and ``escape_margin``, prepared; None without any.

        An estimated outline can fall short of the object, most at its corners (traced
        in a process run of warehouse6: a hidden pallet's outline lay 0.2 m inside its
        corner, a robot fleeing the forklift passed the outline at exactly its radius,
        and touched the pallet by 4 cm). Where the robot stands nearer than that, the
        margin is what it has less 5 cm (rounded down to 5 cm): never a rule it breaks
        by standing still."""
        m = self.opts.escape_margin
        if m <= 0:
            return None
        outlines = (self.map_msg.version, self._sensed_version)
        if self._outlines[0] != outlines:  # made once per map and sensed objects
            found = [Polygon(ob.polygon, ob.holes) for ob in self.map_msg.obstacles
                     if ob.source == "discovered"]
            self._outlines = (outlines, [*found, *self.sensed])
        geoms = [*self._outlines[1], *objects]
        if not geoms:
            return None
        here = Point(self.robot.x, self.robot.y)
        near = min(float(g.distance(here)) for g in geoms) - self.radius
        m = min(m, math.floor(max(near - 0.05, 0.0) / 0.05) * 0.05)
        if m <= 1e-9:
            return None
        key = (*outlines, round(m, 2))
        held = tuple(objects)  # held, so that the same objects are the same ones
        old_key, old_held, room = self._room
        if old_key != key or not _same_objects(held, old_held):
            room = shapely.union_all(geoms).buffer(self.radius + m)
            shapely.prepare(room)
            self._room = (key, held, room)
        return room

    def _shown_objects(self, objects: list[Polygon]) -> BaseGeometry | None:
        """``objects`` grown by the robot's radius, prepared; kept while they are the
        same (the estimator keeps its polygons between sweeps, the escape runs every tick)."""
        key = tuple(objects)  # held, so that the same objects are the same ones
        if not _same_objects(key, self._shown[0]):
            shown = shapely.union_all(objects).buffer(self.radius) if objects else None
            if shown is not None:
                shapely.prepare(shown)
            self._shown = (key, shown)
        return self._shown[1]

    def _trail_of_a_mover(self, poly: Polygon, discs: list[Disc]) -> bool:
        """``poly`` lies next to an object this robot reported, and may be a moving
        object's returns: a tracked object's disc touches it, or a third of its returns
        showed motion when they came, or the latest sweep shows nothing steady there.

        A moving object's returns over the estimator's window trail behind it; taken
        for more of the object they pass, they would stretch it along the mover's way.
        (Traced in recorded warehouse6 runs: pallet2's outline grew across the main
        aisle behind the forklift and round r1, whose plans then found no way out.)
        The robot neither stops for such returns nor merges them: the rules for moving
        objects deal with the mover."""
        if not any(known.distance(poly) <= 1.0 for known in self.sensed):
            return False
        if any(poly.distance(Point(d.x, d.y)) <= d.radius for d in discs):
            return True
        if self.estimator.moving_share(poly) >= 1.0 / 3.0:
            return True
        return self._fresh_support(poly) != "static"

    def _on_a_mover(self, poly: Polygon, discs: list[Disc]) -> bool:
        """A moving object's disc reaches ``poly``: its returns, however still they
        seem, and no static object to report. The disc of a tracked moving object
        where it is now (``discs``; those known to stand still are not among them,
        :meth:`_mover_discs`), or, in a lane (where moving objects were seen driving),
        that of any track, one standing still too: where the forklift turns back, its
        track slows through standing. Traced: a robot standing at the main aisle's
        edge, looking along it, took the forklift driving past 4.5 m off for a static
        object, its sonar cones' returns lying on their axes at a range that hardly
        changed as the forklift's side went by, though its own track of the forklift
        (sure, 3 m/s) lay over them; the object stayed on the map, across the aisle's
        west end, and sent robots round it. A static object under such a disc is
        reported once the mover has gone on (or its track ended)."""
        if any(poly.distance(Point(d.x, d.y)) <= d.radius for d in discs):
            return True
        if not self.tracks.tracks or not any(g.intersects(poly) for g in self.lanes.strips()):
            return False
        t = self.sim_s()
        return any(poly.distance(Point(*trk.at(t))) <= trk.radius + self.opts.mover_extent
                   for trk in self.tracks.tracks)

    def _grow_sensed(self, poly: Polygon) -> Polygon | None:
        """When ``poly`` touches an object this robot already reported, the two merged;
        not when the merged outline would reach the robot (where it stands is free:
        ``poly`` is then an object of its own)."""
        here = Point(self.robot.x, self.robot.y)
        for k, known in enumerate(self.sensed):
            if known.distance(poly) <= 1.0:
                merged = shapely.union_all([known, poly]).convex_hull
                assert isinstance(merged, Polygon)
                if merged.distance(here) < self.radius:
                    return None
                del self.sensed[k]
                self._sensed_version += 1
                self._known_geom = None
                return merged
        return None

    def _report(self, poly: Polygon, stopped: bool = True) -> None:
        self.sensed.append(poly)
        self._sensed_version += 1
        self._known_geom = None
        self.estimator.forget(poly)
        self.estimator.set_known([self.map_geometry(), *self.sensed])
        pts = [(float(x), float(y)) for x, y in poly.exterior.coords[:-1]]
        key = self.keys.obstacle_reports
        self._put(
            key,
            ObstacleReport(
                stamp_ns=self.clock.now_ns(), seq=self._next(key), robot_id=self.id,
                polygon=pts, points=0, x=self.robot.x, y=self.robot.y,
            ),
        )
        if stopped:
            self.event("blocked", "an object blocks the path", polygon=pts)
        self.event("obstacle_reported", "reported to the coordinator", polygon=pts)

    @property
    def escaping(self) -> bool:
        """Getting out of a moving object's way."""
        return self._escaping

    _brake_to: tuple[Array, float] | None = None

    def _escape_ended(self) -> None:
        """Out of the moving objects' way (or none left): the place the escape was
        heading for is where a brake right after it steers to, for a few seconds."""
        if self._escaping and self._escape_target is not None:
            self._brake_to = (self._escape_target, self.sim_s() + 3.0)
        self._escaping = False
        self._escape_target = None
        self._escape_assumed = 0

    def tick_dt(self, elapsed_s: float) -> float:
        """How far a tick ``elapsed_s`` after the last one moves the robot, seconds.

        A late tick (the machine busy, a plan) moves the robot one and a half periods
        at most: it never covers ground its sensors and rules did not check (it falls
        behind simulated time instead). While it gets out of a moving object's way, up
        to ``escape_late_tick_s``: the object does not fall behind, and the escape's
        motion was rolled out and checked when it was chosen (with 1.5 periods, and
        then with 4, robots whose ticks came late while escaping were caught by the
        forklift, moving at part of their acceleration; docs/benchmarks.md)."""
        cap = LATE_TICK_PERIODS / self.opts.control_hz
        if self._escaping:
            cap = max(self.opts.escape_late_tick_s, cap)
        return min(max(elapsed_s, 0.0), cap)

    def run(self, duration_s: float | None = None) -> None:
        """The control loop at ``control_hz`` of simulated time, until ``stop()``."""
        period = 1.0 / self.opts.control_hz
        last = self.sim_s()
        end = None if duration_s is None else last + duration_s
        while not self.stop_flag.is_set():
            now = self.sim_s()
            dt = self.tick_dt(now - last)
            last = now
            self.tick(dt)
            if end is not None and now >= end:
                break
            spent = self.sim_s() - now
            self.clock.sleep(max(0.0, period - spent))

    def brake(self) -> Array:
        """Full deceleration towards standstill; right after an escape, when braking
        along the robot's motion would leave the free space, a stop steered towards the
        place the escape was heading for (its motion there was checked in free space).
        Traced in the replayed busy machine: r3 headed for a place just off a shelf, its
        late ticks carried it across its line to it, and braking along its motion once
        the forklift had gone by slid it 4 cm into the shelf."""
        if self._brake_to is None:
            return np.zeros(2)
        target, until = self._brake_to
        speed = self.robot.speed
        if speed < 0.05 or self.sim_s() > until:
            self._brake_to = None
            return np.zeros(2)
        p = self.position
        v = np.array([self.robot.vx, self.robot.vy])
        stop = stopping_distance(speed, self.spec.max_accel)
        line = p + np.linspace(0.0, 1.0, 8)[1:, None] * (v / speed * (stop + 0.05))[None, :]
        if bool(self._free_world()[1].contains(line).all()):
            return np.zeros(2)
        d = target - p
        dist = float(np.linalg.norm(d))
        if dist < 1e-6:
            return np.zeros(2)
        # aimed a stopping distance on towards that place (no further than it): the
        # command is slower than the robot, which brakes while it turns towards it
        aim = p + d / dist * min(dist, stop)
        return toward(p, aim, self.spec.max_speed, self.spec.max_accel)


def _same_objects(a: tuple[Polygon, ...], b: tuple[Polygon, ...]) -> bool:
    """The same objects (not equal ones: the very same), in the same order."""
    return len(a) == len(b) and all(x is y for x, y in zip(a, b, strict=True))


def _clusters(
    points: Array, link_m: float, moving: npt.NDArray[np.bool_], min_moving: float,
    covs: Array, lateral: Array, viewer: Array | None = None, shape_frac: float = 0.3,
    refine: Callable[[npt.NDArray[np.bool_], Array], tuple[Array, Array, float] | None]
    | None = None,
) -> list[Sighting]:
    """Single-linkage groups of ``points`` of which at least ``min_moving`` are ``moving``,
    as sightings. Two returns are linked within ``link_m`` plus the larger of their
    ``lateral`` spreads (a sonar cone's arc at range is metres wide, so one object
    seen by neighbouring cones gives returns that far apart). The centre is the
    returns' mean weighted by their information (``covs``): a narrow infrared beam
    counts far more than a sonar cone across its line of sight. Across the line of
    sight from ``viewer`` (each way without one) the centre's variance is at least
    ``(shape_frac · half-width)²``, since which part of a wide object's face the
    returns come from changes from sweep to sweep; the range to the face does not.
    Where ``refine`` (given a group's mask and that centre) fits the group's object,
    its centre, covariance and radius stand instead (:func:`movers.fit_disc`)."""
    if len(points) == 0 or not moving.any():
        return []
    reach = link_m + float(lateral.max(initial=0.0))
    pairs = cKDTree(points).query_pairs(reach, output_type="ndarray")
    if len(pairs):
        d = np.linalg.norm(points[pairs[:, 0]] - points[pairs[:, 1]], axis=1)
        pairs = pairs[d <= link_m + np.maximum(lateral[pairs[:, 0]], lateral[pairs[:, 1]])]
    labels = linked_groups(len(points), pairs)
    info = np.linalg.inv(covs)
    out = []
    for lab in np.unique(labels):
        mask = labels == lab
        if moving[mask].mean() < min_moving:
            continue
        g = points[mask]
        w = info[mask].sum(axis=0)
        c = np.linalg.solve(w, np.einsum("kij,kj->i", info[mask], g))
        cov = np.linalg.inv(w / len(g))
        spread = np.linalg.norm(g - c, axis=1) - 0.5 * lateral[mask]
        r = max(float(spread.max()), 0.3) + 0.3
        los = np.zeros(2) if viewer is None else c - viewer
        dist = float(np.linalg.norm(los))
        # the returns come from whichever part of the object's face the sensors
        # caught, which shifts from sweep to sweep: across the line of sight its
        # centre is no surer than a fraction of its half-width, however precise
        # each return is
        floor = (shape_frac * (r - 0.3)) ** 2
        fitted = None if refine is None or dist <= 1e-6 else refine(mask, c)
        if fitted is not None:
            fc, fcov, fr = fitted
            out.append(Sighting(float(fc[0]), float(fc[1]), fr + 0.3, fcov, face=c,
                                face_cov=_with_floor(cov, los, dist, floor)))
            continue
        out.append(Sighting(float(c[0]), float(c[1]), r, _with_floor(cov, los, dist, floor)))
    return out


def _first_along(
    line: LineString, geoms: list[Polygon], within: float = 0.0, step: float = 0.25
) -> float | None:
    """How far along ``line`` (metres, to ``step``) it first comes within ``within`` of
    one of ``geoms`` (touches one, at 0); None if it never does."""
    n = max(int(line.length / step), 1)
    pts = shapely.line_interpolate_point(line, np.linspace(0.0, line.length, n + 1))
    hit = np.zeros(len(pts), dtype=bool)
    for g in geoms:
        hit |= np.asarray(
            shapely.dwithin(g, pts, within) if within > 0 else shapely.intersects(g, pts),
            dtype=bool,
        )
    return float(np.argmax(hit)) * float(line.length) / n if hit.any() else None


def _with_floor(cov: Array, los: Array, dist: float, floor: float) -> Array:
    """``cov`` with at least ``floor`` of variance across the line of sight ``los``."""
    if dist > 1e-6:
        across = np.array([-los[1], los[0]]) / dist
        return np.asarray(cov + floor * np.outer(across, across))
    return np.asarray(cov + floor * np.eye(2))


def _path_ahead(o: Other, pose: Pose, horizon_s: float) -> LineString | None:
    """Another robot's path from where it is, over the next ``horizon_s`` at its top speed."""
    if len(o.path) < 2:
        return None
    at = locate(o.path, pose.x, pose.y)
    speed = max(math.hypot(pose.vx, pose.vy), 0.5)
    part = cut(o.path, at, at + speed * horizon_s + 2 * pose.radius)
    if part is None:
        return None
    return LineString([(pose.x, pose.y), *part])
