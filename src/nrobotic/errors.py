"""Typed errors of nrobotic.

Every failure that leaves a component is one of these; they become error
codes or exit statuses only at a boundary (a CLI command, a message reply).

    NroboticError
    ├── ScenarioError        a scenario file or model is invalid (field, value, reason)
    └── PlanningError        a planner could not produce a valid path
        ├── StartInvalid     the start lies outside the free space
        ├── GoalInvalid      the goal lies outside the free space
        └── UnknownPlanner   no planner of that name
    └── RecordingError       an MCAP recording cannot be written or read
        ├── NotARecording    the file is missing, empty or not MCAP
        ├── TypeChanged      a key already recorded with one message type got another
        └── MessageRefused   a payload is not the message its key carries
"""

from __future__ import annotations


class NroboticError(Exception):
    """Base class of every nrobotic error."""


class ScenarioError(NroboticError):
    """An invalid scenario: ``field`` names where, ``reason`` says why."""

    def __init__(self, source: str, field: str, reason: str) -> None:
        self.source = source
        self.field = field
        self.reason = reason
        where = f"{source}: " if source else ""
        super().__init__(_one_line(f"{where}{field}: {reason}"))


class PlanningError(NroboticError):
    """A planning problem that cannot be attempted."""


class StartInvalid(PlanningError):
    """The start point is not in the free space."""


class GoalInvalid(PlanningError):
    """The goal point is not in the free space."""


class UnknownPlanner(PlanningError):
    """No planner is registered under that name."""


class RecordingError(NroboticError):
    """A recording cannot be written or read."""


class NotARecording(RecordingError):
    """The file is missing, empty, or not an MCAP file."""

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


class TypeChanged(RecordingError):
    """A key first recorded with schema ``old`` got a message of schema ``new``."""

    def __init__(self, key: str, old: str, new: str) -> None:
        self.key = key
        self.old = old
        self.new = new
        super().__init__(
            f"key {key} is recorded as {old or 'schema-less JSON'}; "
            f"refused a message of type {new or 'schema-less JSON'}"
        )


class MessageRefused(RecordingError):
    """A payload on ``key`` is not a valid message of the key's type (``reason`` says why)."""

    def __init__(self, key: str, reason: str) -> None:
        self.key = key
        self.reason = reason
        super().__init__(f"key {key}: {reason}")


def _one_line(text: str) -> str:
    """``text`` with every control character (a newline in a user's key or id) escaped."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode() for c in text)
