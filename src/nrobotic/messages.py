"""Every wire message, as pydantic models sent as JSON (``application/json``).

The bytes the bus sends are the bytes MCAP stores; the model's JSON Schema is
the MCAP schema (``nrobotic.<Model>``). Each message carries ``stamp_ns``
(integer nanoseconds of simulated time) and a sequence or version number.
Coordinates are metres, angles radians.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field

Coord = Annotated[tuple[float, float], Field(description="x, y in metres")]

RobotState = Literal[
    "idle", "planning", "moving", "blocked", "replanning", "yielding", "arrived", "failed"
]
MissionState = Literal[
    "queued", "assigned", "planning", "moving", "replanning", "succeeded", "failed", "cancelled"
]
TERMINAL_MISSION_STATES: frozenset[str] = frozenset({"succeeded", "failed", "cancelled"})
EventKind = Literal[
    "started",
    "planned",
    "blocked",
    "replanning",
    "yielding",
    "arrived",
    "failed",
    "cancelled",
    "obstacle_reported",
    "obstacle_cleared",
]


class Message(BaseModel):
    model_config = ConfigDict(frozen=True, extra="ignore")

    stamp_ns: int = Field(description="simulated time of the sender, integer nanoseconds")
    seq: int = Field(default=0, description="sender's sequence number for this key")


class Pose(Message):
    robot_id: str
    x: float
    y: float
    theta: float = Field(description="heading, radians")
    vx: float = 0.0
    vy: float = 0.0
    radius: float = Field(default=0.0, description="robot radius, metres")
    state: RobotState = "idle"
    mission_id: str | None = None
    plan_no: int = 0


class PathMsg(Message):
    robot_id: str
    points: list[Coord]
    planner: str
    length: float = Field(description="metres")
    compute_ms: float = Field(default=0.0, description="planning time, wall-clock milliseconds")
    plan_no: int = Field(default=0, description="1 for the first plan of a mission, then +1")
    mission_id: str | None = None
    map_version: int = 0
    reason: str = Field(default="initial", description="why this plan was made")
    trigger_ns: int | None = Field(
        default=None,
        description="when what caused this plan was first seen (the sensor sweep that showed "
        "a blocking object, the replan request, the mission), simulated ns",
    )


class Scan(Message):
    robot_id: str
    x: float
    y: float
    theta: float
    ultrasonic_angles: list[float] = Field(description="beam directions in the robot frame, rad")
    ultrasonic_ranges: list[float | None] = Field(description="metres; null: no return")
    ultrasonic_half_angle: float = Field(description="cone half-angle, rad")
    ultrasonic_max_range: float
    infrared_angles: list[float]
    infrared_ranges: list[float | None]
    infrared_max_range: float


class Event(Message):
    robot_id: str
    kind: EventKind
    reason: str = ""
    mission_id: str | None = None
    x: float = 0.0
    y: float = 0.0
    detail: dict[str, Any] = Field(default_factory=dict)


class ObstacleReport(Message):
    robot_id: str
    polygon: list[Coord] = Field(description="estimated outline, metres")
    points: int = Field(default=0, description="sensor returns behind the estimate")
    x: float = Field(default=0.0, description="where the robot stood")
    y: float = 0.0
    clears: str = Field(
        default="",
        description="the id of a discovered obstacle to take off the map: the robot's "
        "sensors saw free space through it (``polygon`` is its outline as the robot knew "
        "it); empty: an object the robot discovered",
    )
    map_version: int = Field(
        default=0, description="the map version the robot knew the obstacle from (clears)"
    )


class MoverTrack(BaseModel):
    """One moving object as the sending robot tracks it (a constant-velocity Kalman
    filter): the state at ``seen_ns`` (its last sighting) and its covariance."""

    model_config = ConfigDict(frozen=True, extra="ignore")

    x: float
    y: float
    vx: float = Field(description="m/s")
    vy: float = Field(description="m/s")
    radius: float = Field(ge=0, description="radius of the face seen, metres")
    cov: list[float] = Field(
        min_length=16, max_length=16,
        description="covariance of (x, y, vx, vy), row-major 4x4, m² / m²s⁻² ",
    )
    seen_ns: int = Field(description="simulated time of the state (the last sighting)")
    hits: int = Field(default=0, ge=0, description="sightings behind the track")


class MoversMsg(Message):
    """The moving objects a robot tracks well enough to share (velocity known)."""

    robot_id: str
    movers: list[MoverTrack] = Field(default_factory=list)


class MapObstacle(BaseModel):
    model_config = ConfigDict(frozen=True, extra="ignore")

    id: str
    polygon: list[Coord]
    holes: list[list[Coord]] = Field(default_factory=list)
    source: Literal["known", "discovered"] = "known"
    reported_by: list[str] = Field(default_factory=list)


class MapMsg(Message):
    version: int
    bounds: tuple[float, float, float, float]
    obstacles: list[MapObstacle]


class RobotStatus(BaseModel):
    model_config = ConfigDict(frozen=True, extra="ignore")

    robot_id: str
    x: float
    y: float
    theta: float
    state: str
    mission_id: str | None = None
    alive: bool = True
    age_s: float = Field(description="age of the last pose, seconds of simulated time")
    radius: float = 0.0


class FleetMsg(Message):
    robots: list[RobotStatus]


class MissionRequest(BaseModel):
    """What a client submits; strict: unknown fields and wrong types are errors."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)

    goal: tuple[float, float]
    robot: str | None = None
    priority: int = 0
    id: str | None = None
    requeue_on_loss: bool = False


class Mission(Message):
    id: str
    robot: str | None
    goal: Coord
    priority: int = 0
    state: MissionState
    reason: str = ""
    created_ns: int = 0
    requeue_on_loss: bool = Field(
        default=False,
        description="when its robot is lost, queue the mission again instead of failing it",
    )


class MissionError(BaseModel):
    model_config = ConfigDict(frozen=True)

    code: str
    message: str
    field: str | None = None


class MissionReply(BaseModel):
    model_config = ConfigDict(frozen=True)

    ok: bool
    mission: Mission | None = None
    error: MissionError | None = None


class MissionCancel(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", strict=True)

    id: str


class MissionList(Message):
    missions: list[Mission]


class MissionRequestLog(Message):
    """The coordinator's record of one submission and its reply (queries are not pub/sub)."""

    request: str = Field(description="the request payload as received")
    reply: MissionReply


class Liveliness(Message):
    """A liveliness token appearing (``alive``) or disappearing, as the recorder saw it."""

    robot_id: str = Field(description="the robot of a robots/<id>/alive token, else empty")
    alive: bool


class ReplanRequest(Message):
    robot_id: str
    reason: str
    obstacle_id: str | None = None
    map_version: int = 0


M = TypeVar("M", bound=BaseModel)


def encode(msg: BaseModel) -> bytes:
    return msg.model_dump_json().encode()


def decode(model: type[M], payload: bytes) -> M:
    return model.model_validate_json(payload)
