"""Key expressions, built in one place (DESIGN.md's table).

All keys live under ``nrobotic/<fleet>/``; none starts with ``/``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ROOT = "nrobotic"
ID_PATTERN = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")
#: Names under ``missions/`` that are not mission ids.
RESERVED_MISSION_NAMES = frozenset({"submit", "cancel", "list", "requests"})


def valid_id(name: str) -> bool:
    """A robot, fleet or mission id: 1-64 of ``A-Z a-z 0-9 _ -`` (one key chunk, no wildcards)."""
    return bool(ID_PATTERN.match(name))


@dataclass(frozen=True)
class Keys:
    fleet_name: str = "default"

    def __post_init__(self) -> None:
        if not valid_id(self.fleet_name):
            raise ValueError(f"fleet name {self.fleet_name!r} must match {ID_PATTERN.pattern}")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.fleet_name}"

    @property
    def all(self) -> str:
        return f"{self.prefix}/**"

    @property
    def map(self) -> str:
        return f"{self.prefix}/map"

    @property
    def fleet(self) -> str:
        return f"{self.prefix}/fleet"

    def robot(self, robot_id: str, leaf: str) -> str:
        return f"{self.prefix}/robots/{robot_id}/{leaf}"

    def pose(self, robot_id: str) -> str:
        return self.robot(robot_id, "pose")

    def path(self, robot_id: str) -> str:
        return self.robot(robot_id, "path")

    def scan(self, robot_id: str) -> str:
        return self.robot(robot_id, "scan")

    def movers(self, robot_id: str) -> str:
        """Robot -> robots: the moving objects it tracks (shared so that a robot learns
        of one before its own sensors see it)."""
        return self.robot(robot_id, "movers")

    @property
    def all_movers(self) -> str:
        return f"{self.prefix}/robots/*/movers"

    def events(self, robot_id: str) -> str:
        return self.robot(robot_id, "events")

    def alive(self, robot_id: str) -> str:
        return self.robot(robot_id, "alive")

    def replan(self, robot_id: str) -> str:
        """Coordinator -> robot: replan now (an obstacle appeared on the robot's path)."""
        return self.robot(robot_id, "replan")

    def last_pose(self, robot_id: str) -> str:
        """Coordinator queryable: the last pose it has of a robot (for a restarted robot)."""
        return self.robot(robot_id, "last_pose")

    @property
    def all_last_poses(self) -> str:
        return f"{self.prefix}/robots/*/last_pose"

    @property
    def all_poses(self) -> str:
        return f"{self.prefix}/robots/*/pose"

    @property
    def all_paths(self) -> str:
        return f"{self.prefix}/robots/*/path"

    @property
    def all_events(self) -> str:
        return f"{self.prefix}/robots/*/events"

    @property
    def all_alive(self) -> str:
        return f"{self.prefix}/robots/*/alive"

    @property
    def obstacle_reports(self) -> str:
        return f"{self.prefix}/obstacles/reports"

    @property
    def mission_submit(self) -> str:
        return f"{self.prefix}/missions/submit"

    @property
    def mission_cancel(self) -> str:
        return f"{self.prefix}/missions/cancel"

    @property
    def mission_list(self) -> str:
        return f"{self.prefix}/missions/list"

    @property
    def mission_requests(self) -> str:
        """Every submission the coordinator answered, accepted or rejected (for recordings)."""
        return f"{self.prefix}/mission_requests"

    def mission(self, mission_id: str) -> str:
        return f"{self.prefix}/missions/{mission_id}"

    @property
    def all_missions(self) -> str:
        return f"{self.prefix}/missions/*"

    def robot_id_of(self, key: str) -> str | None:
        """The ``<id>`` of a ``.../robots/<id>/...`` key."""
        parts = key.split("/")
        try:
            i = parts.index("robots")
        except ValueError:
            return None
        return parts[i + 1] if i + 1 < len(parts) else None
