"""``nrobotic record``: every sample under a key expression, written to MCAP.

One channel per key, one schema per message type: the pydantic model's JSON
Schema (schema name ``nrobotic.<Model>``, encoding ``jsonschema``, messages
``json``), found from the key by :func:`model_for_key`. A key outside the
known ones is kept on a schema-less JSON channel (schema id 0). The bytes
written are the bytes received. Times are integer nanoseconds of simulated
time (:class:`~nrobotic.config.SimClock`): ``log_time`` when the recorder
took the sample, ``publish_time`` the sender's ``stamp_ns``.

A key carries one type for the whole recording: a payload that is not a
valid message of its key's model (unknown fields included) is refused with
an error line, never written under the wrong schema; :class:`RecordingWriter`
refuses a key whose schema changes (:class:`~nrobotic.errors.TypeChanged`).

Liveliness tokens appearing and disappearing are written as
:class:`~nrobotic.messages.Liveliness` messages on the token's key
(``.../robots/<id>/alive``). Beside every message go its Foxglove views
(:mod:`nrobotic.platform.foxglove`).

Chunks are compressed (zstd by default) and written at least every
:data:`FLUSH_INTERVAL_S`, so a recorder killed with SIGKILL loses at most the
last second; SIGINT and SIGTERM close the file with its summary and index.
With ``split_bytes`` or ``split_ns`` the recording is a series of complete
files ``<stem>_000.mcap``, ``<stem>_001.mcap``, ..., each with the schemas,
channels and metadata it uses and the latest map repeated at its start.
A recorder started on an output that exists (a restart after a crash) does not
overwrite it: it writes the next free part, ``<stem>_NNN.mcap`` after the
highest one there; the reader takes the folder, or the parts, as one run.
"""

from __future__ import annotations

import json
import re
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import IO, Protocol

from mcap.writer import CompressionType, Writer
from pydantic import BaseModel, ValidationError

from nrobotic import __version__
from nrobotic.bus import Endpoints, Handle, SampleQueue, ZenohBus
from nrobotic.config import SimClock
from nrobotic.errors import MessageRefused, RecordingError, TypeChanged
from nrobotic.keys import ROOT
from nrobotic.messages import (
    Event,
    FleetMsg,
    Liveliness,
    MapMsg,
    Mission,
    MissionRequestLog,
    MoversMsg,
    ObstacleReport,
    PathMsg,
    Pose,
    ReplanRequest,
    Scan,
    encode,
)
from nrobotic.planner.scenario import Scenario
from nrobotic.platform.foxglove import FoxgloveViews, View, schema_data

#: Chunks are written at least this often (wall seconds): the most a SIGKILL loses.
FLUSH_INTERVAL_S = 0.5
#: How long the recording loop waits when nothing came (wall s): ``log_time`` is
#: taken when a sample leaves the queue, so at most this much after it arrived
#: (unless the recorder is behind).
IDLE_WAIT_S = 0.002
#: Samples taken from the subscription per pass of the recording loop.
BATCH = 2000
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}
#: Metadata record names of a recording.
META_RUN = "nrobotic"
META_SCENARIO = "nrobotic.scenario"
META_REFUSED = "nrobotic.refused"

_ROBOT_LEAVES: dict[str, type[BaseModel]] = {
    "pose": Pose, "path": PathMsg, "scan": Scan, "events": Event, "replan": ReplanRequest,
    "alive": Liveliness, "movers": MoversMsg,
}
_FLEET_LEAVES: dict[str, type[BaseModel]] = {
    "map": MapMsg, "fleet": FleetMsg, "mission_requests": MissionRequestLog,
}
_NOT_MISSIONS = frozenset({"submit", "cancel", "list", "requests"})


def model_for_key(key: str) -> type[BaseModel] | None:
    """The message model of a key of DESIGN.md's table, or ``None`` for another key."""
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        return None
    rest = parts[2:]
    if len(rest) == 1:
        return _FLEET_LEAVES.get(rest[0])
    if len(rest) == 3 and rest[0] == "robots":
        return _ROBOT_LEAVES.get(rest[2])
    if len(rest) == 2 and rest[0] == "missions" and rest[1] not in _NOT_MISSIONS:
        return Mission
    if rest == ["obstacles", "reports"]:
        return ObstacleReport
    return None


@dataclass(frozen=True)
class SchemaRef:
    """An MCAP schema: name, encoding and data."""

    name: str
    encoding: str
    data: bytes


@cache
def model_schema(model: type[BaseModel]) -> SchemaRef:
    """``nrobotic.<Model>``: the model's JSON Schema."""
    data = json.dumps(model.model_json_schema(), separators=(",", ":")).encode()
    return SchemaRef(f"nrobotic.{model.__name__}", "jsonschema", data)


@cache
def foxglove_schema(name: str) -> SchemaRef:
    return SchemaRef(name, "jsonschema", schema_data(name))


def package_version(dist: str) -> str:
    try:
        return version(dist)
    except PackageNotFoundError:
        return "unknown"


def run_metadata(fleet: str, keyexpr: str, clock: SimClock,
                 scenario: Scenario | None) -> dict[str, dict[str, str]]:
    """The metadata records of a recording: versions, fleet, clock, and the scenario."""
    run = {
        "nrobotic_version": __version__,
        "zenoh_version": package_version("eclipse-zenoh"),
        "mcap_version": package_version("mcap"),
        "fleet": fleet,
        "keys": keyexpr,
        "time_scale": repr(clock.scale),
        "epoch_ns": str(clock.epoch_ns),
        "started_ns": str(clock.now_ns()),
        "scenario": scenario.name if scenario is not None else "",
    }
    out = {META_RUN: run}
    if scenario is not None:
        out[META_SCENARIO] = {"name": scenario.name,
                              "json": scenario.model_dump_json(exclude_none=True)}
    return out


def part_path(path: Path, k: int) -> Path:
    """The ``k``-th file of a split recording: ``<stem>_<k:03d><suffix>``."""
    return path.with_name(f"{path.stem}_{k:03d}{path.suffix or '.mcap'}")


def existing_parts(path: Path) -> list[tuple[int, Path]]:
    """The ``<stem>_NNN<suffix>`` files next to ``path``, by number."""
    suffix = path.suffix or ".mcap"
    pattern = re.compile(re.escape(path.stem) + r"_(\d{3,})" + re.escape(suffix))
    if not path.parent.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in path.parent.iterdir()
             if (m := pattern.fullmatch(p.name)) and p.is_file()]
    return sorted(found)


def first_free_part(path: Path) -> int | None:
    """Where a new recording to ``path`` starts without overwriting one.

    ``None`` when neither ``path`` nor any of its parts exists (write ``path``
    itself); else the number after the highest existing ``<stem>_NNN`` part, so
    that a restarted recorder continues the series instead of truncating it.
    """
    parts = existing_parts(path)
    if parts:
        return parts[-1][0] + 1
    return 0 if path.exists() else None


# -- writing MCAP ------------------------------------------------------------------------


def latched_topic(topic: str) -> bool:
    """Topics whose latest message opens each part of a split recording: the maps, the bodies."""
    return topic.endswith("/map") or topic.endswith("/robots")


@dataclass
class _Part:
    path: Path
    file: IO[bytes]
    writer: Writer
    schemas: dict[str, int] = field(default_factory=dict)
    channels: dict[str, int] = field(default_factory=dict)
    first_log: int | None = None
    started: bool = False


class RecordingWriter:
    """MCAP files of one recording: channels registered at first sight, types held fixed.

    The file is created at once and its header written by ``start`` (or the
    first ``write``): the recorder subscribes in between, so that a file with
    content means a subscribed recorder. ``write`` raises :class:`TypeChanged`
    when a topic's schema differs from the one it was first written with.
    ``close`` finishes the file (summary, index); use as a context manager.
    """

    def __init__(
        self,
        path: Path,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        *,
        compression: str = "zstd",
        chunk_size: int = 1 << 20,
        split_bytes: int | None = None,
        split_ns: int | None = None,
        latched: Callable[[str], bool] | None = None,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise RecordingError(f"unknown compression {compression!r} "
                                 f"(known: {', '.join(COMPRESSIONS)})")
        self.path = path
        self.metadata = {k: dict(v) for k, v in (metadata or {}).items()}
        self.compression = COMPRESSIONS[compression]
        self.chunk_size = chunk_size
        self.split_bytes = split_bytes
        self.split_ns = split_ns
        self.split = split_bytes is not None or split_ns is not None
        self.latched = latched or latched_topic
        self.types: dict[str, str] = {}
        self.counts: Counter[str] = Counter()
        self.paths: list[Path] = []
        self._latest: dict[str, tuple[SchemaRef | None, bytes, int, int, int]] = {}
        self._part: _Part | None = None
        free = first_free_part(path)
        #: number of the first part written (``None``: one file at ``path``)
        self.first_part: int | None = free if free is not None else (0 if self.split else None)
        self._open_part(None)

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def _open_part(self, now: int | None) -> None:
        first = self.first_part
        path = part_path(self.path, first + len(self.paths)) if first is not None else self.path
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            f = open(path, "wb")  # noqa: SIM115 - closed in _close_part
        except OSError as err:
            raise RecordingError(f"cannot write {path}: {err.strerror or err}") from err
        w = Writer(f, chunk_size=self.chunk_size, compression=self.compression)
        self._part = _Part(path, f, w)
        self.paths.append(path)
        if now is not None:
            self.start(now)

    def start(self, now: int | None = None) -> None:
        """Write the file's header and metadata (the first ``write`` does it if need be)."""
        part = self._part
        if part is None or part.started:
            return
        part.started = True
        part.writer.start(profile="", library=f"nrobotic {__version__}")
        number = str((self.first_part or 0) + len(self.paths) - 1)
        for name, values in self.metadata.items():
            part.writer.add_metadata(name, {**values, "part": number})
        part.file.flush()
        for topic, (schema, data, log, pub, seq) in list(self._latest.items()):
            self._add(topic, schema, data, now if now is not None else log, pub, seq)

    def _close_part(self, extra: Mapping[str, Mapping[str, str]] | None = None) -> None:
        part, self._part = self._part, None
        if part is None:
            return
        self.start()
        for name, values in (extra or {}).items():
            part.writer.add_metadata(name, dict(values))
        part.writer.finish()  # type: ignore[no-untyped-call]
        part.file.close()

    def _add(self, topic: str, schema: SchemaRef | None, data: bytes, log_time: int,
             publish_time: int, sequence: int) -> None:
        part = self._part
        assert part is not None
        cid = part.channels.get(topic)
        if cid is None:
            sid = 0
            if schema is not None:
                sid = part.schemas.get(schema.name, 0)
                if sid == 0:
                    sid = part.writer.register_schema(schema.name, schema.encoding, schema.data)
                    part.schemas[schema.name] = sid
            cid = part.writer.register_channel(topic, "json", sid)
            part.channels[topic] = cid
        part.writer.add_message(cid, log_time, data, publish_time, sequence & 0xFFFFFFFF)

    def write(self, topic: str, schema: SchemaRef | None, data: bytes, log_time: int,
              publish_time: int, sequence: int = 0) -> None:
        """Write one message (``schema`` ``None``: schema-less JSON); times in ns."""
        name = schema.name if schema is not None else ""
        old = self.types.setdefault(topic, name)
        if old != name:
            raise TypeChanged(topic, old, name)
        part = self._part
        if part is None:
            raise RecordingError(f"{self.path}: the recording is closed")
        if not part.started:
            self.start()
        if self.split and part.first_log is not None and (
            (self.split_bytes is not None and part.file.tell() >= self.split_bytes)
            or (self.split_ns is not None and log_time - part.first_log >= self.split_ns)
        ):
            self._close_part()
            self._open_part(log_time)
            part = self._part
            assert part is not None
        self._add(topic, schema, data, log_time, publish_time, sequence)
        if part.first_log is None:
            part.first_log = log_time
        self.counts[topic] += 1
        if self.latched(topic):
            self._latest[topic] = (schema, data, log_time, publish_time, sequence)

    def write_view(self, view: View, log_time: int, publish_time: int) -> None:
        self.write(view.topic, foxglove_schema(view.schema), view.data(), log_time, publish_time)

    def flush(self) -> None:
        """Write the chunk in progress to the file (the OS has it; no fsync)."""
        if self._part is not None:
            self._part.writer.flush()  # type: ignore[no-untyped-call]

    def close(self, extra: Mapping[str, Mapping[str, str]] | None = None) -> None:
        """Finish the file: last chunk, summary, index, footer (``extra`` metadata first)."""
        self._close_part(extra)


# -- the recorder ------------------------------------------------------------------------


class RecordingBus(Protocol):
    def subscribe_queue(self, keyexpr: str, capacity: int = ...) -> SampleQueue: ...

    def watch_alive(self, keyexpr: str, callback: Callable[[str, bool], None]) -> Handle: ...


class Recorder:
    """Takes samples and liveliness changes off the bus and writes them (one thread: ``pump``)."""

    def __init__(
        self,
        bus: RecordingBus,
        writer: RecordingWriter,
        clock: SimClock,
        keyexpr: str = f"{ROOT}/**",
        views: FoxgloveViews | None = None,
        on_refused: Callable[[str], None] | None = None,
        flush_interval_s: float = FLUSH_INTERVAL_S,
    ) -> None:
        self.bus = bus
        self.writer = writer
        self.clock = clock
        self.keyexpr = keyexpr
        self.views = views
        self.on_refused = on_refused or (lambda text: None)
        self.flush_interval_s = flush_interval_s
        self.refused: Counter[str] = Counter()
        self.view_errors = 0
        self._models: dict[str, type[BaseModel] | None] = {}
        self._alive: deque[tuple[str, bool, int]] = deque()
        self._alive_seq = 0
        self._queue: SampleQueue | None = None
        self._handles: list[Handle] = []
        self._next_flush = time.monotonic() + flush_interval_s
        self.first_ns: int | None = None
        self.last_ns: int | None = None

    def start(self) -> None:
        self._queue = self.bus.subscribe_queue(self.keyexpr)
        self._handles.append(self.bus.watch_alive(
            self.keyexpr, lambda key, alive: self._alive.append((key, alive, self.clock.now_ns()))
        ))

    def pump(self, limit: int = BATCH) -> int:
        """Write what waits (up to ``limit`` samples); flush when due. Returns samples taken."""
        batch = self._queue.drain(limit) if self._queue is not None else []
        for key, payload in batch:
            self.record(key, payload, self.clock.now_ns())
        while self._alive:
            key, alive, t = self._alive.popleft()
            self.record_alive(key, alive, t)
        if time.monotonic() >= self._next_flush:
            self.writer.flush()
            self._next_flush = time.monotonic() + self.flush_interval_s
        return len(batch)

    def stop(self) -> None:
        """Stop receiving and write everything still waiting."""
        for h in self._handles:
            h.undeclare()
        self._handles.clear()
        if self._queue is not None:
            self._queue.undeclare()
            while self.pump():
                pass
            self._queue = None
        self.pump()

    def _model(self, key: str) -> type[BaseModel] | None:
        try:
            return self._models[key]
        except KeyError:
            model = self._models[key] = model_for_key(key)
            return model

    def record(self, key: str, payload: bytes, log_time: int) -> None:
        """Write one sample received at ``log_time`` (ns), or refuse it (counted, reported)."""
        try:
            model = self._model(key)
            if model is None:
                self._write_untyped(key, payload, log_time)
                return
            try:
                msg = model.model_validate_json(payload, extra="forbid")
            except ValidationError as err:
                first = err.errors(include_url=False)[0]
                where = ".".join(str(p) for p in first["loc"]) or "message"
                raise MessageRefused(key, f"not a valid {model_schema(model).name} "
                                          f"({where}: {first['msg']})") from None
            stamp = int(getattr(msg, "stamp_ns", log_time))
            self.writer.write(key, model_schema(model), payload, log_time, stamp,
                              int(getattr(msg, "seq", 0)))
        except (MessageRefused, TypeChanged) as err:
            self._refuse(key, err)
            return
        self._seen(log_time)
        if self.views is not None:
            for view in self.views.views(key, msg):
                try:
                    self.writer.write_view(view, log_time, stamp)
                except (ValueError, TypeChanged):  # NaN in a message, or a clashing topic
                    self.view_errors += 1

    def _write_untyped(self, key: str, payload: bytes, log_time: int) -> None:
        try:
            value = json.loads(payload)
        except ValueError:
            raise MessageRefused(key, "payload is not JSON") from None
        stamp = value.get("stamp_ns") if isinstance(value, dict) else None
        publish = stamp if isinstance(stamp, int) and stamp >= 0 else log_time
        self.writer.write(key, None, payload, log_time, publish)
        self._seen(log_time)

    def record_alive(self, key: str, alive: bool, log_time: int) -> None:
        parts = key.split("/")
        robot = parts[-2] if len(parts) >= 2 and parts[-1] == "alive" and "robots" in parts else ""
        self._alive_seq += 1
        msg = Liveliness(stamp_ns=log_time, seq=self._alive_seq, robot_id=robot, alive=alive)
        try:
            self.writer.write(key, model_schema(Liveliness), encode(msg), log_time, log_time,
                              msg.seq)
        except TypeChanged as err:
            self._refuse(key, err)
            return
        self._seen(log_time)
        if self.views is not None:
            for view in self.views.views(key, msg):
                self.writer.write_view(view, log_time, log_time)

    def _seen(self, log_time: int) -> None:
        if self.first_ns is None:
            self.first_ns = log_time
        self.last_ns = log_time

    def _refuse(self, key: str, err: Exception) -> None:
        self.refused[key] += 1
        if self.refused[key] == 1:
            self.on_refused(f"{err} (further refusals on this key are counted, not shown)")


@dataclass(frozen=True)
class RecordOptions:
    keyexpr: str = f"{ROOT}/**"
    compression: str = "zstd"
    split_mb: float | None = None
    split_s: float | None = None
    foxglove: bool = True
    flush_interval_s: float = FLUSH_INTERVAL_S


@dataclass
class RecordResult:
    paths: list[Path]
    messages: int
    channels: int
    refused: dict[str, int]
    duration_s: float


def run_recorder(
    path: Path,
    endpoints: Endpoints,
    fleet: str,
    clock: SimClock,
    opts: RecordOptions,
    scenario: Scenario | None = None,
    stop: threading.Event | None = None,
    log: Callable[[str], None] | None = None,
) -> RecordResult:
    """Record until ``stop`` (SIGINT/SIGTERM by default); the files are complete on return."""
    from nrobotic.platform.runner import stop_on_signals

    say = log or (lambda text: print(text, file=sys.stderr, flush=True))
    stop = stop or stop_on_signals()
    meta = run_metadata(fleet, opts.keyexpr, clock, scenario)
    split_bytes = int(opts.split_mb * 1e6) if opts.split_mb else None
    split_ns = int(opts.split_s * 1e9) if opts.split_s else None
    with ZenohBus(endpoints) as bus:
        writer = RecordingWriter(path, meta, compression=opts.compression,
                                 split_bytes=split_bytes, split_ns=split_ns)
        rec = Recorder(bus, writer, clock, opts.keyexpr,
                       FoxgloveViews() if opts.foxglove else None,
                       on_refused=lambda text: say(f"error: {text}"),
                       flush_interval_s=opts.flush_interval_s)
        try:
            try:
                rec.start()
                writer.start()
                say(f"recording {opts.keyexpr} to {writer.paths[0]}")
                while not stop.is_set():
                    if rec.pump() == 0:
                        stop.wait(IDLE_WAIT_S)
            finally:  # on any exit, Ctrl-C included: the file is closed complete
                rec.stop()
                refused = {k: str(n) for k, n in rec.refused.items()}
                writer.close({META_REFUSED: refused} if refused else None)
        except OSError as err:  # the disk is full, the file was removed...
            raise RecordingError(f"cannot write {writer.paths[-1]}: "
                                 f"{err.strerror or err}") from err
    duration = ((rec.last_ns or 0) - (rec.first_ns or 0)) / 1e9
    return RecordResult(writer.paths, writer.message_count, len(writer.types),
                        dict(rec.refused), duration)


def describe(result: RecordResult) -> str:
    files = ", ".join(str(p) for p in result.paths)
    text = (f"recorded {result.messages} messages on {result.channels} channels "
            f"({result.duration_s:.1f} s) to {files}")
    if result.refused:
        text += f"; refused {sum(result.refused.values())} on {len(result.refused)} keys"
    return text
