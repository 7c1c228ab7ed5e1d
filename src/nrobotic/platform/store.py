"""The coordinator's durable state: an embedded SQLite database (stdlib ``sqlite3``).

What is kept: every mission with its current state and the request it came
from (so a retried submission under the same client id is still recognised),
the map with its version (known and discovered obstacles), and the robot
registry (each robot's last pose). The coordinator writes a mission before it
replies "accepted" or publishes a state change, and the map before it
publishes a new version; poses are written in batches (at most once a second).

Journal: WAL, so that a reader never blocks the writer and a crash mid-write
leaves the last committed state. ``synchronous=FULL``: every commit is
flushed to disk before it returns, so an accepted mission survives a power
loss or a kernel crash too, not only a killed process (``NORMAL`` would
survive a SIGKILL of the coordinator but could lose the last commits on a
power loss). Commits are rare (a submission, a state change, a map change, a
pose batch a second), so the flush costs little; ``docs/reliability.md`` has
the figures. ``":memory:"`` keeps everything in memory (no durability).
"""

from __future__ import annotations

import json
import sqlite3
import threading
from dataclasses import dataclass, field
from pathlib import Path

from pydantic import ValidationError
from shapely.geometry import Polygon

from nrobotic.messages import MapObstacle, Mission, Pose
from nrobotic.platform.mapservice import GlobalMap

#: Version of the tables below; a file of another version is refused.
SCHEMA_VERSION = 1
MEMORY = ":memory:"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS missions (
    id TEXT PRIMARY KEY,
    state TEXT NOT NULL,
    created_ns INTEGER NOT NULL,
    mission TEXT NOT NULL,
    request TEXT
);
CREATE TABLE IF NOT EXISTS map (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    version INTEGER NOT NULL,
    next_id INTEGER NOT NULL,
    obstacles TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS robots (
    id TEXT PRIMARY KEY,
    stamp_ns INTEGER NOT NULL,
    pose TEXT NOT NULL
);
"""


class StateError(RuntimeError):
    """A state file that cannot be used (another scenario, not a database, another schema)."""


@dataclass
class MapState:
    version: int
    next_id: int
    obstacles: list[MapObstacle]


@dataclass
class Snapshot:
    """Everything a restarted coordinator reloads."""

    missions: list[Mission] = field(default_factory=list)
    #: mission id -> canonical request JSON (the client ids and what they asked)
    requests: dict[str, str] = field(default_factory=dict)
    map: MapState | None = None
    poses: dict[str, Pose] = field(default_factory=dict)


def default_state_file(fleet: str) -> Path:
    """The default state file: ``nrobotic-<fleet>.db`` in the current directory."""
    return Path(f"nrobotic-{fleet}.db")


class Store:
    """The coordinator's state in one SQLite file; thread-safe (one connection, one lock)."""

    def __init__(self, path: str | Path, scenario: str) -> None:
        self.path = str(path)
        self._lock = threading.Lock()
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        except sqlite3.Error as err:
            raise StateError(f"state file {self.path}: cannot open ({err})") from err
        try:
            self._setup(scenario)
        except sqlite3.DatabaseError as err:
            self._db.close()
            raise StateError(f"state file {self.path}: not a usable SQLite database "
                             f"({err})") from err
        except StateError:
            self._db.close()
            raise

    def _setup(self, scenario: str) -> None:
        db = self._db
        if self.path != MEMORY:
            mode = db.execute("PRAGMA journal_mode=WAL").fetchone()[0]
            if str(mode).lower() != "wal":
                raise StateError(f"state file {self.path}: WAL journal refused ({mode})")
        db.execute("PRAGMA synchronous=FULL")
        db.execute("PRAGMA busy_timeout=5000")
        db.executescript(_SCHEMA)
        meta = dict(db.execute("SELECT key, value FROM meta").fetchall())
        if not meta:
            with self._tx():
                db.executemany(
                    "INSERT INTO meta (key, value) VALUES (?, ?)",
                    [("schema", str(SCHEMA_VERSION)), ("scenario", scenario)],
                )
            return
        if meta.get("schema") != str(SCHEMA_VERSION):
            raise StateError(f"state file {self.path}: schema {meta.get('schema')!r}, "
                             f"this version reads {SCHEMA_VERSION}")
        if meta.get("scenario") != scenario:
            raise StateError(
                f"state file {self.path} belongs to scenario {meta.get('scenario')!r}, "
                f"not {scenario!r}: give another --state file or remove this one"
            )

    def _tx(self) -> _Transaction:
        return _Transaction(self._db)

    # -- writes ----------------------------------------------------------------------

    def save_mission(self, mission: Mission, request: str | None) -> None:
        """Write (insert or replace) one mission; returns once it is committed."""
        with self._lock, self._tx():
            self._db.execute(
                "INSERT INTO missions (id, state, created_ns, mission, request) "
                "VALUES (?, ?, ?, ?, ?) ON CONFLICT(id) DO UPDATE SET state=excluded.state, "
                "mission=excluded.mission, request=COALESCE(excluded.request, missions.request)",
                (mission.id, mission.state, mission.created_ns, mission.model_dump_json(),
                 request),
            )

    def save_map(self, gmap: GlobalMap) -> None:
        obstacles = json.dumps([o.model_dump(mode="json") for o in gmap.obstacles.values()])
        with self._lock, self._tx():
            self._db.execute(
                "INSERT INTO map (id, version, next_id, obstacles) VALUES (1, ?, ?, ?) "
                "ON CONFLICT(id) DO UPDATE SET version=excluded.version, "
                "next_id=excluded.next_id, obstacles=excluded.obstacles",
                (gmap.version, gmap._next, obstacles),
            )

    def save_poses(self, poses: list[Pose]) -> None:
        if not poses:
            return
        with self._lock, self._tx():
            self._db.executemany(
                "INSERT INTO robots (id, stamp_ns, pose) VALUES (?, ?, ?) "
                "ON CONFLICT(id) DO UPDATE SET stamp_ns=excluded.stamp_ns, pose=excluded.pose",
                [(p.robot_id, p.stamp_ns, p.model_dump_json()) for p in poses],
            )

    # -- reads -----------------------------------------------------------------------

    def load(self) -> Snapshot:
        snap = Snapshot()
        with self._lock:
            rows = self._db.execute(
                "SELECT id, mission, request FROM missions ORDER BY created_ns, id"
            ).fetchall()
            map_row = self._db.execute(
                "SELECT version, next_id, obstacles FROM map WHERE id = 1"
            ).fetchone()
            pose_rows = self._db.execute("SELECT id, pose FROM robots").fetchall()
        try:
            for mid, mission, request in rows:
                snap.missions.append(Mission.model_validate_json(mission))
                if request is not None:
                    snap.requests[mid] = request
            if map_row is not None:
                version, next_id, obstacles = map_row
                snap.map = MapState(
                    int(version), int(next_id),
                    [MapObstacle.model_validate(o) for o in json.loads(obstacles)],
                )
            for rid, pose in pose_rows:
                snap.poses[rid] = Pose.model_validate_json(pose)
        except (ValidationError, ValueError) as err:
            raise StateError(f"state file {self.path}: a stored record is unreadable "
                             f"({err})") from err
        return snap

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT`` (``ROLLBACK`` on an error)."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self._db = db

    def __enter__(self) -> None:
        self._db.execute("BEGIN IMMEDIATE")

    def __exit__(self, exc_type: object, *rest: object) -> None:
        self._db.execute("ROLLBACK" if exc_type is not None else "COMMIT")


def restore_map(gmap: GlobalMap, state: MapState) -> None:
    """Put a stored map (obstacles, version, next discovered id) into ``gmap``."""
    gmap.obstacles = {o.id: o for o in state.obstacles}
    gmap._geoms = {o.id: Polygon(o.polygon, o.holes) for o in state.obstacles}
    gmap.version = state.version
    gmap._next = state.next_id
    # when each got its outline is not stored: a robot must know this version to clear one
    gmap._since = {o.id: state.version for o in state.obstacles}
