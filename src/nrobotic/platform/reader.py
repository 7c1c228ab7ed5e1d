"""Reading a recording back: any MCAP file, complete or cut short, and the run in it.

:func:`read_recording` reads the file front to back, record by record, so a
file whose writer was killed (no summary, no footer, a last chunk cut off)
gives everything up to the last complete chunk, and says what it could not
read. It never needs the summary section. A file that is missing, empty or
not MCAP raises :class:`~nrobotic.errors.NotARecording`; anything else
(another program's channels, unknown schemas, a corrupt chunk) is read as far
as it goes and described in ``Recording.problems``.

:func:`decode_run` turns the ``nrobotic.*`` messages into a
:class:`~nrobotic.platform.rundata.RunData` and the recording's scenario.
Times are integer nanoseconds; durations in seconds of recorded (simulated) time.
"""

from __future__ import annotations

import json
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import EndOfFile
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from pydantic import BaseModel, ValidationError

from nrobotic.errors import NotARecording, ScenarioError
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
)
from nrobotic.planner.scenario import Scenario, parse_scenario
from nrobotic.platform.recorder import META_RUN, META_SCENARIO
from nrobotic.platform.rundata import RunData

MAGIC = b"\x89MCAP0\r\n"
#: Models of the ``nrobotic.<Model>`` schemas this version reads.
MODELS: dict[str, type[BaseModel]] = {
    f"nrobotic.{m.__name__}": m
    for m in (Pose, PathMsg, Scan, Event, MapMsg, FleetMsg, Mission, MissionRequestLog,
              ObstacleReport, ReplanRequest, Liveliness, MoversMsg)
}


@dataclass
class ChannelInfo:
    id: int
    topic: str
    schema: str
    schema_encoding: str
    message_encoding: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None


@dataclass(frozen=True)
class RecordedMessage:
    channel: ChannelInfo
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


@dataclass
class Recording:
    """What a file holds, as far as it could be read."""

    path: Path
    size: int
    library: str = ""
    profile: str = ""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    messages: list[RecordedMessage] = field(default_factory=list)
    chunks: Counter[str] = field(default_factory=Counter)
    compressed_bytes: Counter[str] = field(default_factory=Counter)
    uncompressed_bytes: Counter[str] = field(default_factory=Counter)
    complete: bool = False
    read_bytes: int = 0
    problems: list[str] = field(default_factory=list)
    orphans: int = 0
    pending: list[Message] = field(default_factory=list, repr=False)
    #: the files read (several for a split or restarted recording)
    parts: list[Path] = field(default_factory=list)

    @property
    def start_ns(self) -> int | None:
        return min((c.first_ns for c in self.channels.values() if c.first_ns is not None),
                   default=None)

    @property
    def end_ns(self) -> int | None:
        return max((c.last_ns for c in self.channels.values() if c.last_ns is not None),
                   default=None)

    @property
    def duration_s(self) -> float:
        s, e = self.start_ns, self.end_ns
        return (e - s) / 1e9 if s is not None and e is not None else 0.0

    @property
    def message_count(self) -> int:
        return sum(c.count for c in self.channels.values())

    @property
    def time_scale(self) -> float:
        try:
            scale = float(self.metadata.get(META_RUN, {}).get("time_scale", "1"))
        except ValueError:
            return 1.0
        return scale if scale > 0 else 1.0

    def lost(self) -> str:
        """One line on what could not be read, ``""`` for a complete file."""
        if self.complete and not self.problems:
            return ""
        end = (self.end_ns - self.start_ns) / 1e9 if self.start_ns and self.end_ns else 0.0
        text = "; ".join(self.problems) or "the file has no footer"
        return (f"{self.path}: {text}; recovered {self.message_count} messages "
                f"(up to {end:.1f} s), lost {self.size - self.read_bytes} bytes at the end")


def _check_file(path: Path) -> int:
    if not path.exists():
        raise NotARecording(str(path), "no such file")
    if path.is_dir():
        raise NotARecording(str(path), "is a directory, not an MCAP file")
    size = path.stat().st_size
    if size == 0:
        raise NotARecording(str(path), "empty file, not an MCAP recording")
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
    if head != MAGIC:
        raise NotARecording(str(path), "not an MCAP file (it does not start with the MCAP "
                                       "magic bytes)")
    return size


def read_recording(path: Path, keep_messages: bool = True) -> Recording:
    """Read ``path`` as far as it goes (see the module's docstring)."""
    path = Path(path)
    size = _check_file(path)
    rec = Recording(path, size)
    with open(path, "rb") as f:
        reader = StreamReader(f, emit_chunks=True, record_size_limit=size)
        try:
            for record in reader.records:
                _take(rec, record, keep_messages)
                rec.read_bytes = f.tell()
        except (EndOfFile, struct.error):  # a record, or the closing magic, cut short
            rec.problems.append("truncated: the file ends inside a record (its writer "
                                    "did not close it)")
        except Exception as err:  # a damaged record: keep what came before it
            rec.problems.append(f"unreadable record at byte {rec.read_bytes} "
                                f"({type(err).__name__}: {err})")
    if not rec.complete and not rec.problems:
        rec.problems.append("truncated: no footer (its writer did not close it)")
    pending, rec.pending = rec.pending, []
    for msg in pending:  # channels lost with a damaged chunk may be repeated in the summary
        if msg.channel_id in rec.channels:
            _take(rec, msg, keep_messages)
        else:
            rec.orphans += 1
    if pending:
        rec.messages.sort(key=lambda m: m.log_time)
    if rec.orphans:
        rec.problems.append(f"{rec.orphans} messages on channels that were never declared")
    return rec


def _take(rec: Recording, record: object, keep: bool) -> None:
    if isinstance(record, Chunk):
        try:
            inner = breakup_chunk(record, validate_crc=True)
        except Exception as err:  # a corrupt chunk: skip it, keep reading
            rec.problems.append(f"a damaged chunk was skipped ({type(err).__name__}: {err})")
            return
        name = record.compression or "none"
        rec.chunks[name] += 1
        rec.compressed_bytes[name] += len(record.data)
        rec.uncompressed_bytes[name] += record.uncompressed_size
        for r in inner:
            _take(rec, r, keep)
    elif isinstance(record, Message):
        ch = rec.channels.get(record.channel_id)
        if ch is None:
            rec.pending.append(record)
            return
        ch.count += 1
        if ch.first_ns is None or record.log_time < ch.first_ns:
            ch.first_ns = record.log_time
        if ch.last_ns is None or record.log_time > ch.last_ns:
            ch.last_ns = record.log_time
        if keep:
            rec.messages.append(RecordedMessage(ch, record.log_time, record.publish_time,
                                                record.sequence, record.data))
    elif isinstance(record, Schema):
        rec.schemas.setdefault(record.id, record)
    elif isinstance(record, Channel):
        if record.id not in rec.channels:
            schema = rec.schemas.get(record.schema_id)
            rec.channels[record.id] = ChannelInfo(
                record.id, record.topic, schema.name if schema else "",
                schema.encoding if schema else "", record.message_encoding)
    elif isinstance(record, Metadata):
        rec.metadata.setdefault(record.name, dict(record.metadata))
    elif isinstance(record, Header):
        rec.library, rec.profile = record.library, record.profile
    elif isinstance(record, Footer):
        rec.complete = True


# -- the run in a recording --------------------------------------------------------------


@dataclass
class Run:
    """The ``nrobotic.*`` content of a recording."""

    data: RunData = field(default_factory=RunData)
    scenario: Scenario | None = None
    epoch_ns: int | None = None
    fleet: str = ""
    maps: list[MapMsg] = field(default_factory=list)
    requests: list[MissionRequestLog] = field(default_factory=list)
    liveliness: list[Liveliness] = field(default_factory=list)
    replans: list[ReplanRequest] = field(default_factory=list)
    reports: list[ObstacleReport] = field(default_factory=list)
    nrobotic_messages: int = 0
    undecodable: Counter[str] = field(default_factory=Counter)
    unknown_schemas: set[str] = field(default_factory=set)
    notes: list[str] = field(default_factory=list)

    def mission_ids(self) -> list[str]:
        """The run's missions: those the coordinator accepted, else every one seen."""
        ids = [r.reply.mission.id for r in self.requests if r.reply.ok and r.reply.mission]
        ids = list(dict.fromkeys(ids))
        seen = sorted(self.data.missions.values(), key=lambda m: (m.created_ns, m.id))
        return ids + [m.id for m in seen if m.id not in ids]


def decode_run(rec: Recording) -> Run:
    """The run of a recording read with its messages."""
    run = Run()
    meta = rec.metadata.get(META_RUN, {})
    run.fleet = meta.get("fleet", "")
    try:
        run.epoch_ns = int(meta["epoch_ns"]) if "epoch_ns" in meta else None
    except ValueError:
        run.notes.append("the recording's epoch_ns is not a number")
    scn = rec.metadata.get(META_SCENARIO)
    if scn and "json" in scn:
        try:
            run.scenario = parse_scenario(json.loads(scn["json"]), f"{rec.path} (metadata)")
        except (ValueError, ScenarioError) as err:
            run.notes.append(f"the recorded scenario cannot be read: {err}")
    d = run.data
    for m in rec.messages:
        name = m.channel.schema
        if not name.startswith("nrobotic."):
            continue
        model = MODELS.get(name)
        if model is None:
            run.unknown_schemas.add(name)
            continue
        try:
            msg = model.model_validate_json(m.data)
        except ValidationError:
            run.undecodable[m.channel.topic] += 1
            continue
        run.nrobotic_messages += 1
        if isinstance(msg, Pose):
            d.add_pose(msg)
        elif isinstance(msg, PathMsg):
            d.add_path(msg)
        elif isinstance(msg, Event):
            d.add_event(msg)
        elif isinstance(msg, Mission):
            d.add_mission(msg)
        elif isinstance(msg, MapMsg):
            d.add_map(msg)
            run.maps.append(msg)
        elif isinstance(msg, MissionRequestLog):
            run.requests.append(msg)
        elif isinstance(msg, Liveliness):
            run.liveliness.append(msg)
        elif isinstance(msg, ReplanRequest):
            run.replans.append(msg)
        elif isinstance(msg, ObstacleReport):
            run.reports.append(msg)
    if run.unknown_schemas:
        run.notes.append("schemas this version does not know were left out: "
                         + ", ".join(sorted(run.unknown_schemas)))
    if run.undecodable:
        run.notes.append(f"{sum(run.undecodable.values())} messages did not decode as their "
                         "schema and were left out")
    return run
