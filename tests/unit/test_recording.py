"""Recording to MCAP without processes: the writer, schemas, types, Foxglove views, reading back."""

from __future__ import annotations

import json
import math
from importlib.resources import files
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from nrobotic.bus import MemoryBus
from nrobotic.cli import main
from nrobotic.config import ManualClock
from nrobotic.errors import NotARecording, TypeChanged
from nrobotic.keys import Keys
from nrobotic.messages import (
    Event,
    FleetMsg,
    Liveliness,
    MapMsg,
    MapObstacle,
    Mission,
    MissionError,
    MissionReply,
    MissionRequestLog,
    MoversMsg,
    MoverTrack,
    ObstacleReport,
    PathMsg,
    Pose,
    ReplanRequest,
    Scan,
    encode,
)
from nrobotic.planner.scenario import parse_scenario
from nrobotic.platform.foxglove import FOXGLOVE_TYPES, FoxgloveViews, schema_data
from nrobotic.platform.inspect import inspect_report
from nrobotic.platform.reader import decode_run, read_recording
from nrobotic.platform.recorder import (
    Recorder,
    RecordingWriter,
    model_for_key,
    model_schema,
    part_path,
    run_metadata,
)
from nrobotic.platform.render import render_gif, render_png
from nrobotic.platform.replay import ReplayOptions, select

K = Keys("t")
T0 = 1_800_000_000_000_000_000
SCENARIO = parse_scenario({
    "name": "rec",
    "bounds": [0, 0, 40, 30],
    "obstacles": [
        {"id": "box", "polygon": [[10, 10], [20, 10], [20, 20], [10, 20]]},
        {"id": "ring", "polygon": [[25, 2], [35, 2], [35, 8], [25, 8]],
         "holes": [[[27, 4], [33, 4], [33, 6], [27, 6]]]},
    ],
    "hidden_obstacles": [{"polygon": [[30, 20], [34, 20], [34, 24], [30, 24]]}],
    "robots": [{"id": "a", "start": [2, 2], "radius": 0.5},
               {"id": "b", "start": [38, 28], "radius": 0.5}],
    "missions": [{"robot": "a", "goal": [38, 15], "id": "m1"},
                 {"robot": "b", "goal": [2, 28], "id": "m2"}],
})


def _map(version: int, t: int, discovered: bool = False) -> MapMsg:
    obs = [MapObstacle(id="box", polygon=[(10, 10), (20, 10), (20, 20), (10, 20)]),
           MapObstacle(id="ring", polygon=[(25, 2), (35, 2), (35, 8), (25, 8)],
                       holes=[[(27, 4), (33, 4), (33, 6), (27, 6)]])]
    if discovered:
        obs.append(MapObstacle(id="d1", polygon=[(30, 20), (34, 20), (34, 24), (30, 24)],
                               source="discovered", reported_by=["a"]))
    return MapMsg(stamp_ns=t, version=version, bounds=(0, 0, 40, 30), obstacles=obs)


def _traffic(clock: ManualClock) -> list[tuple[str, bytes]]:
    """One small run of every message type, as (key, payload), 0.1 s apart."""
    out: list[tuple[str, bytes]] = []

    def put(key: str, msg: object) -> None:
        out.append((key, encode(msg)))  # type: ignore[arg-type]

    t = clock.now_ns()
    put(K.map, _map(1, t))
    accepted = MissionReply(ok=True, mission=Mission(stamp_ns=t, id="m1", robot="a",
                                                     goal=(38, 15), state="queued"))
    put(K.mission_requests, MissionRequestLog(stamp_ns=t, request='{"goal":[38,15]}',
                                              reply=accepted))
    rejected = MissionReply(ok=False, error=MissionError(code="bad_goal", message="in obstacle"))
    put(K.mission_requests, MissionRequestLog(stamp_ns=t, seq=1, request="{}", reply=rejected))
    for i in range(40):
        s = t + i * 100_000_000
        for rid, (x0, y0), sign in (("a", (2, 2), 1), ("b", (38, 28), -1)):
            x, y = x0 + sign * 0.8 * i, y0 + sign * 0.2 * i
            put(K.pose(rid), Pose(stamp_ns=s, seq=i, robot_id=rid, x=x, y=y, theta=0.3 * sign,
                                  radius=0.5, state="moving", mission_id="m1"))
        if i % 10 == 0:
            put(K.scan("a"), Scan(stamp_ns=s, seq=i, robot_id="a", x=2 + 0.8 * i, y=2, theta=0,
                                  ultrasonic_angles=[k * math.pi / 6 for k in range(12)],
                                  ultrasonic_ranges=[1.5 if k % 3 else None for k in range(12)],
                                  ultrasonic_half_angle=0.26, ultrasonic_max_range=5.5,
                                  infrared_angles=[-1.0, -0.5, 0.0, 0.5, 1.0],
                                  infrared_ranges=[None, 2.0, 1.0, 2.0, None],
                                  infrared_max_range=2.7))
        if i == 0:
            for rid in ("a", "b"):
                put(K.path(rid), PathMsg(stamp_ns=s, robot_id=rid, points=[(2, 2), (20, 25),
                                                                         (38, 15)],
                                         planner="gsa", length=40.0, plan_no=1))
                put(K.mission(f"m{1 if rid == 'a' else 2}"),
                    Mission(stamp_ns=s, id=f"m{1 if rid == 'a' else 2}", robot=rid,
                            goal=(38, 15) if rid == "a" else (2, 28), state="moving",
                            created_ns=t))
        if i == 20:
            put(K.events("a"), Event(stamp_ns=s, robot_id="a", kind="blocked", reason="object"))
            put(K.obstacle_reports, ObstacleReport(stamp_ns=s, robot_id="a", points=9,
                                                   polygon=[(30, 20), (34, 20), (34, 24)]))
            put(K.map, _map(2, s, discovered=True))
            put(K.replan("b"), ReplanRequest(stamp_ns=s, robot_id="b", reason="new object"))
            put(K.events("a"), Event(stamp_ns=s, robot_id="a", kind="replanning"))
            put(K.movers("b"), MoversMsg(stamp_ns=s, robot_id="b", movers=[MoverTrack(
                x=20, y=18, vx=-2.5, vy=0.5, radius=1.2, cov=[0.1] * 16, seen_ns=s, hits=9)]))
            put(K.path("a"), PathMsg(stamp_ns=s, seq=1, robot_id="a", points=[(18, 6),
                                                                            (38, 15)],
                                     planner="gsa", length=22.0, plan_no=2, reason="blocked"))
    s = t + 40 * 100_000_000
    put(K.events("a"), Event(stamp_ns=s, robot_id="a", kind="arrived"))
    put(K.events("b"), Event(stamp_ns=s, robot_id="b", kind="failed", reason="no path"))
    put(K.mission("m1"), Mission(stamp_ns=s, seq=5, id="m1", robot="a", goal=(38, 15),
                                 state="succeeded", created_ns=t))
    put(K.mission("m2"), Mission(stamp_ns=s, seq=5, id="m2", robot="b", goal=(2, 28),
                                 state="failed", reason="no path", created_ns=t))
    put(K.fleet, FleetMsg(stamp_ns=s, robots=[]))
    return out


def record_run(path: Path, scenario: object = SCENARIO, **writer_kw: object) -> Recorder:
    """Record :func:`_traffic` through the recorder on an in-memory bus; the file is closed."""
    clock = ManualClock(epoch_ns=T0)
    bus = MemoryBus()
    meta = run_metadata("t", "nrobotic/**", clock, scenario)  # type: ignore[arg-type]
    writer = RecordingWriter(path, meta, **writer_kw)  # type: ignore[arg-type]
    rec = Recorder(bus, writer, clock, views=FoxgloveViews())  # type: ignore[arg-type]
    rec.start()
    token = bus.token(K.alive("a"))
    for key, payload in _traffic(clock):
        bus.put(key, payload)
        clock.advance(0.05)
        rec.pump()
    token.undeclare()
    rec.stop()
    writer.close()
    return rec


# -- keys, schemas, types ----------------------------------------------------------------


def test_model_for_key_follows_the_key_table() -> None:
    expect = {
        K.pose("r1"): Pose, K.path("r1"): PathMsg, K.scan("r1"): Scan, K.events("r1"): Event,
        K.replan("r1"): ReplanRequest, K.alive("r1"): Liveliness, K.map: MapMsg,
        K.fleet: FleetMsg, K.mission("m-7"): Mission, K.mission_requests: MissionRequestLog,
        K.obstacle_reports: ObstacleReport,
    }
    for key, model in expect.items():
        assert model_for_key(key) is model, key
    for key in (K.mission_submit, K.mission_cancel, K.mission_list, "nrobotic/t/other",
                "nrobotic/t/robots/r1/unknown", "elsewhere/t/map", "nrobotic", "",
                "nrobotic/t/robots/r1/pose/extra"):
        assert model_for_key(key) is None, key


def test_every_message_type_the_recorder_writes_is_read_back() -> None:
    from nrobotic.platform.reader import MODELS
    from nrobotic.platform.recorder import _FLEET_LEAVES, _ROBOT_LEAVES

    written = {*_ROBOT_LEAVES.values(), *_FLEET_LEAVES.values(), Mission}
    assert {f"nrobotic.{m.__name__}" for m in written} <= set(MODELS)


def test_writer_channels_schemas_and_times_read_back_with_the_mcap_reader(
        tmp_path: Path) -> None:
    out = tmp_path / "w.mcap"
    pose = Pose(stamp_ns=5, seq=3, robot_id="a", x=1, y=2, theta=0)
    with RecordingWriter(out, {"nrobotic": {"fleet": "t"}}, compression="lz4") as w:
        w.write(K.pose("a"), model_schema(Pose), encode(pose), 100, 5, 3)
        w.write(K.pose("a"), model_schema(Pose), encode(pose), 200, 6, 4)
        w.write("nrobotic/t/custom", None, b'{"a":1}', 300, 300)
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 3
        got = [(ch.topic, sc.name if sc else None, sc.encoding if sc else None,
                ch.message_encoding, m.log_time, m.publish_time, m.sequence, m.data)
               for sc, ch, m in reader.iter_messages()]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert got[0] == (K.pose("a"), "nrobotic.Pose", "jsonschema", "json", 100, 5, 3,
                      encode(pose))
    assert got[1][4:7] == (200, 6, 4)
    assert got[2][:4] == ("nrobotic/t/custom", None, None, "json")
    assert meta["nrobotic"]["fleet"] == "t"
    rec = read_recording(out)
    assert rec.chunks["lz4"] >= 1 and rec.complete
    schema = next(s for s in rec.schemas.values() if s.name == "nrobotic.Pose")
    assert json.loads(schema.data) == Pose.model_json_schema()


def test_a_key_whose_type_changes_is_refused(tmp_path: Path) -> None:
    with RecordingWriter(tmp_path / "c.mcap") as w:
        w.write("nrobotic/t/x", model_schema(Pose), b"{}", 1, 1)
        with pytest.raises(TypeChanged, match=r"nrobotic/t/x.*nrobotic\.Pose.*nrobotic\.PathMsg"):
            w.write("nrobotic/t/x", model_schema(PathMsg), b"{}", 2, 2)
        with pytest.raises(TypeChanged, match="schema-less JSON"):
            w.write("nrobotic/t/x", None, b"{}", 3, 3)
    rec = read_recording(tmp_path / "c.mcap")
    assert rec.message_count == 1


def test_the_recorder_refuses_foreign_payloads_and_keeps_unknown_keys(tmp_path: Path) -> None:
    clock = ManualClock(epoch_ns=T0)
    bus = MemoryBus()
    errors: list[str] = []
    w = RecordingWriter(tmp_path / "r.mcap")
    rec = Recorder(bus, w, clock, on_refused=errors.append)  # type: ignore[arg-type]
    rec.start()
    pose = Pose(stamp_ns=T0 + 7, seq=1, robot_id="a", x=0, y=0, theta=0)
    scan = Scan(stamp_ns=T0, robot_id="a", x=0, y=0, theta=0, ultrasonic_angles=[],
                ultrasonic_ranges=[], ultrasonic_half_angle=0, ultrasonic_max_range=1,
                infrared_angles=[], infrared_ranges=[], infrared_max_range=1)
    bus.put(K.pose("a"), encode(pose))
    bus.put(K.pose("a"), encode(scan))  # a Scan has every Pose field: still not a Pose
    bus.put(K.pose("a"), b'{"not": "a pose"}')
    bus.put(K.pose("a"), encode(pose))
    bus.put("nrobotic/t/custom/thing", b'{"stamp_ns": 42, "v": [1, 2]}')
    bus.put("nrobotic/t/custom/raw", b"\x00\x01 not json")
    rec.stop()
    w.close()
    assert rec.refused == {K.pose("a"): 2, "nrobotic/t/custom/raw": 1}
    assert len(errors) == 2  # one line per key, the rest counted
    assert "not a valid nrobotic.Pose" in errors[0] and K.pose("a") in errors[0]
    assert "not JSON" in errors[1]
    r = read_recording(tmp_path / "r.mcap")
    by_topic = {c.topic: c for c in r.channels.values()}
    assert by_topic[K.pose("a")].count == 2
    custom = by_topic["nrobotic/t/custom/thing"]
    assert custom.schema == "" and custom.message_encoding == "json"
    m = next(m for m in r.messages if m.channel is custom)
    assert m.publish_time == 42 and m.data == b'{"stamp_ns": 42, "v": [1, 2]}'
    with open(tmp_path / "r.mcap", "rb") as f:  # schema id 0 in the file itself
        assert any(ch.schema_id == 0 and ch.topic == custom.topic
                   for ch in make_reader(f).get_summary().channels.values())  # type: ignore[union-attr]


def test_samples_keep_their_bytes_stamps_and_liveliness(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    record_run(out)
    sent = _traffic(ManualClock(epoch_ns=T0))
    rec = read_recording(out)
    assert rec.complete and not rec.problems
    got = [(m.channel.topic, m.data) for m in rec.messages
           if m.channel.topic.startswith("nrobotic/") and not m.channel.topic.endswith("/alive")]
    assert got == sent
    pose = next(m for m in rec.messages if m.channel.topic == K.pose("b"))
    assert pose.publish_time == json.loads(pose.data)["stamp_ns"]
    alive = [m for m in rec.messages if m.channel.topic == K.alive("a")]
    assert [json.loads(m.data)["alive"] for m in alive] == [True, False]
    assert alive[0].channel.schema == "nrobotic.Liveliness"
    assert {"nrobotic", "nrobotic.scenario"} <= set(rec.metadata)
    meta = rec.metadata["nrobotic"]
    assert meta["fleet"] == "t" and meta["scenario"] == "rec"
    assert meta["nrobotic_version"] and meta["zenoh_version"] not in ("", "unknown")
    assert rec.chunks["zstd"] >= 1


# -- Foxglove ----------------------------------------------------------------------------


def test_every_foxglove_message_of_a_recorded_run_matches_the_official_schema(
        tmp_path: Path) -> None:
    out = tmp_path / "fox.mcap"
    record_run(out)
    rec = read_recording(out)
    seen: dict[str, int] = {}
    validators: dict[str, jsonschema.protocols.Validator] = {}
    for m in rec.messages:
        name = m.channel.schema
        if not name.startswith("foxglove."):
            continue
        assert m.channel.topic.startswith("/foxglove/t/")
        schema = next(s for s in rec.schemas.values() if s.name == name)
        assert schema.encoding == "jsonschema" and m.channel.message_encoding == "json"
        assert schema.data == schema_data(name)  # the shipped official file, unchanged
        if name not in validators:
            doc = json.loads(schema.data)
            jsonschema.Draft202012Validator.check_schema(doc)
            validators[name] = jsonschema.Draft202012Validator(doc)
        validators[name].validate(json.loads(m.data))
        seen[name] = seen.get(name, 0) + 1
    assert set(seen) == {f"foxglove.{t}" for t in FOXGLOVE_TYPES}
    topics = {m.channel.topic for m in rec.messages}
    for topic in ("/foxglove/t/map", "/foxglove/t/tf", "/foxglove/t/robots/a/pose",
                  "/foxglove/t/robots/a/path", "/foxglove/t/robots/a/scan/ultrasonic",
                  "/foxglove/t/robots/a/scan/infrared", "/foxglove/t/log",
                  "/foxglove/t/obstacles/reports", "/foxglove/t/missions",
                  "/foxglove/t/robots", "/foxglove/t/robots/b/movers"):
        assert topic in topics, topic
    logs = [json.loads(m.data) for m in rec.messages if m.channel.topic == "/foxglove/t/log"]
    assert any(lg["level"] == 4 and "failed" in lg["message"] for lg in logs)
    assert any("rejected" in lg["message"] for lg in logs)
    assert any("appeared" in lg["message"] for lg in logs)


def test_foxglove_scan_and_map_content() -> None:
    views = FoxgloveViews()
    scan = Scan(stamp_ns=3_000_000_001, robot_id="a", x=1, y=2, theta=0.5,
                ultrasonic_angles=[0.0, 1.0, 2.0], ultrasonic_ranges=[1.0, None, 3.0],
                ultrasonic_half_angle=0.2, ultrasonic_max_range=5.0, infrared_angles=[],
                infrared_ranges=[], infrared_max_range=2.0)
    (us,) = views.views(K.scan("a"), scan)
    assert us.schema == "foxglove.LaserScan"
    assert us.message["ranges"] == [1.0, 5.0, 3.0] and us.message["intensities"] == [1, 0, 1]
    assert us.message["timestamp"] == {"sec": 3, "nsec": 1}
    assert (us.message["start_angle"], us.message["end_angle"]) == (0.0, 2.0)
    (scene,) = views.views(K.map, _map(2, 10, discovered=True))
    ent = scene.message["entities"][0]
    colours = {(round(t["color"]["r"], 2), len(t["points"]) % 3) for t in ent["triangles"]}
    assert len(ent["triangles"]) == 3 and {c[1] for c in colours} == {0}
    assert len(ent["lines"]) == 1 + 3 + 1  # bounds, three outlines, one hole
    # pose views are rate-limited by the sender's stamps, the first always passes
    p = Pose(stamp_ns=0, robot_id="a", x=0, y=0, theta=math.pi, radius=0.5)
    first = views.views(K.pose("a"), p)
    assert [v.schema for v in first] == ["foxglove.FrameTransform", "foxglove.PoseInFrame",
                                         "foxglove.SceneUpdate"]
    assert math.isclose(first[0].message["rotation"]["z"], 1.0)
    assert views.views(K.pose("a"), p.model_copy(update={"stamp_ns": 1_000_000})) == []
    assert len(views.views(K.pose("a"), p.model_copy(update={"stamp_ns": 30_000_000}))) == 2


def test_the_shipped_foxglove_schemas_carry_their_licence() -> None:
    folder = files("nrobotic").joinpath("data", "foxglove-schemas")
    assert "MIT License" in folder.joinpath("LICENSE").read_text()
    for t in FOXGLOVE_TYPES:
        assert json.loads(folder.joinpath(f"{t}.json").read_text())["title"] == f"foxglove.{t}"


# -- reading back: truncated and bad files -----------------------------------------------


def test_a_truncated_file_gives_every_complete_chunk(tmp_path: Path) -> None:
    out = tmp_path / "full.mcap"
    payloads = [encode(Pose(stamp_ns=i, seq=i, robot_id="a", x=i, y=0, theta=0))
                for i in range(300)]
    with RecordingWriter(out, {"nrobotic": {"fleet": "t"}}) as w:
        for i, p in enumerate(payloads):
            w.write(K.pose("a"), model_schema(Pose), p, T0 + i, i, i)
            if i % 50 == 49:
                w.flush()  # one chunk per 50 messages, as the recorder's timed flushes do
    data = out.read_bytes()
    full = read_recording(out)
    assert full.complete and full.message_count == 300
    recovered = []
    for cut in (len(data) - 1, len(data) * 3 // 4, len(data) // 2, 200, 20):
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(data[:cut])
        rec = read_recording(part)
        assert rec.problems and (cut == len(data) - 1 or not rec.complete)
        assert rec.lost().startswith(str(part)) and "\n" not in rec.lost()
        assert "truncated" in rec.lost()
        got = [m.data for m in rec.messages]
        assert got == payloads[: len(got)]  # a prefix, in order
        assert len(got) % 50 == 0
        recovered.append(len(got))
        if cut >= 200:  # metadata is written first, before any chunk
            assert rec.metadata["nrobotic"]["fleet"] == "t"
    assert recovered[0] == 300 and recovered == sorted(recovered, reverse=True)
    assert recovered[-1] == 0


def test_a_damaged_chunk_is_skipped_and_reading_goes_on(tmp_path: Path) -> None:
    out = tmp_path / "d.mcap"
    with RecordingWriter(out, compression="none") as w:
        for i in range(100):
            w.write(K.pose("a"), model_schema(Pose),
                    encode(Pose(stamp_ns=i, robot_id="a", x=i, y=0, theta=0)), i, i)
            if i == 49:
                w.flush()
    data = bytearray(out.read_bytes())
    k = data.index(b'"x":10.0')
    data[k + 5] = ord("9")  # the chunk's CRC no longer matches
    out.write_bytes(bytes(data))
    rec = read_recording(out)
    assert rec.message_count == 50 and any("damaged chunk" in p for p in rec.problems)


@pytest.mark.parametrize(
    ("content", "reason"),
    [(b"", "empty file"), (b"hello, this is text\n", "not an MCAP file"),
     (b"\x89MC", "not an MCAP file")],
)
def test_files_that_are_not_recordings(tmp_path: Path, content: bytes, reason: str,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    with pytest.raises(NotARecording, match=reason):
        read_recording(bad)
    for argv in (["inspect", str(bad)], ["render", str(bad), "-o", str(tmp_path / "x.png")],
                 ["replay", str(bad), "--wait", "0"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and reason in err and err.count("\n") == 1
        assert "Traceback" not in err


def test_missing_file_and_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(tmp_path / "nope.mcap")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["inspect", str(tmp_path)]) == 2
    assert "directory" in capsys.readouterr().err


def _foreign(path: Path) -> None:
    """An MCAP file of another program: ROS 2 topics, CDR messages, and an unknown schema."""
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="some-other-recorder")
        sid = w.register_schema("geometry_msgs/msg/Twist", "ros2msg", b"float64 x")
        cid = w.register_channel("/cmd_vel", "cdr", sid)
        fut = w.register_schema("nrobotic.FutureThing", "jsonschema", b"{}")
        cid2 = w.register_channel("nrobotic/t/future", "json", fut)
        for i in range(10):
            w.add_message(cid, T0 + i * 10**8, b"\x00\x01\x00\x00" + bytes(8), T0 + i * 10**8)
        w.add_message(cid2, T0, b'{"stamp_ns": 1}', T0)
        w.finish()


def test_another_programs_file_is_inspected_and_left_out_of_replay(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "ros.mcap"
    _foreign(path)
    assert main(["inspect", str(path), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["complete"] and rep["library"] == "some-other-recorder"
    chans = {c["topic"]: c for c in rep["channels"]}
    assert chans["/cmd_vel"]["messages"] == 10 and chans["/cmd_vel"]["schema"] == (
        "geometry_msgs/msg/Twist")
    assert rep["run"] is None
    assert main(["inspect", str(path)]) == 0
    text = capsys.readouterr().out
    assert "/cmd_vel" in text and "no nrobotic messages" in text
    sel = select(read_recording(path), ReplayOptions())
    assert sel.skipped == {"/cmd_vel": "not a Zenoh key"}
    assert sel.topics == ["nrobotic/t/future"]  # unknown schema, still a Zenoh sample
    run = decode_run(read_recording(path))
    assert run.unknown_schemas == {"nrobotic.FutureThing"}
    assert main(["render", str(path), "-o", str(tmp_path / "x.png")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error:") and "nothing to render" in err and err.count("\n") == 1


# -- inspect, render, replay selection, split --------------------------------------------


def test_inspect_summarizes_the_run_with_the_recorded_scenario(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.mcap"
    record_run(out)
    rep = inspect_report(read_recording(out))
    run = rep["run"]
    assert run["scenario"] == "rec" and run["ok"] is False
    robots = {r["id"]: r for r in run["robots"]}
    assert robots["a"]["outcome"] == "succeeded" and robots["b"]["outcome"] == "failed"
    assert robots["a"]["replans"] == 1 and robots["a"]["plans"] == 2
    assert robots["a"]["plan_lengths"] == [40.0, 22.0]
    assert math.isclose(robots["a"]["distance"], 39 * 0.8 * math.hypot(1, 0.25), rel_tol=1e-6)
    assert robots["a"]["optimum"] is not None
    assert robots["a"]["min_robot_clearance"] is not None
    assert run["mission_requests"]["accepted"] == 1 and run["mission_requests"]["rejected"] == 1
    assert [a["alive"] for a in run["liveliness"]] == [True, False]
    assert run["map_version"] == 2 and run["discovered_obstacles"] == 1
    assert {m["id"]: m["state"] for m in run["missions"]} == {"m1": "succeeded", "m2": "failed"}
    assert rep["metadata"]["nrobotic.scenario"]["json"].startswith("<")
    pose = next(c for c in rep["channels"] if c["topic"] == K.pose("a"))
    assert pose["messages"] == 40 and pose["schema"] == "nrobotic.Pose"
    assert rep["compression"]["zstd"]["chunks"] >= 1
    # the recorded poses of a run through the ring obstacle: one contact, as deep as the
    # smallest clearance says
    (c,) = run["contacts"]
    assert (c["robot"], c["kind"], c["other"]) == ("a", "static", "ring")
    assert c["depth"] == pytest.approx(-robots["a"]["min_static_clearance"], abs=1e-3)
    assert c["before"] == "replanning"
    assert main(["inspect", str(out)]) == 0
    assert "contact: a touched a static object ring by 0.500 m" in capsys.readouterr().out


def test_inspect_without_scenario_measures_clearance_against_the_map(tmp_path: Path) -> None:
    out = tmp_path / "bare.mcap"
    record_run(out, scenario=None)
    run = inspect_report(read_recording(out))["run"]
    assert run["scenario"] is None and run["ok"] is None
    assert run["contacts"] is None  # no scenario: no real objects to measure against
    a = next(r for r in run["robots"] if r["id"] == "a")
    assert a["outcome"] == "succeeded" and a["optimum"] is None
    assert a["min_obstacle_clearance"] is not None


def test_inspect_of_a_truncated_run_shows_what_was_recovered(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.mcap"
    record_run(out)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(out.read_bytes()[: out.stat().st_size - 100])
    assert main(["inspect", str(cut), "--json"]) == 0
    captured = capsys.readouterr()
    rep = json.loads(captured.out)
    assert not rep["complete"] and rep["run"]["robots"]
    assert captured.err.startswith("warning: ") and "truncated" in captured.err


def test_render_png_and_gif(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.mcap"
    record_run(out)
    run = decode_run(read_recording(out))
    png = render_png(run, tmp_path / "run.png", "run")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ticks: list[int] = []
    gif = render_gif(run, tmp_path / "run.gif", "run", frames=4, fps=2,
                     progress=lambda i, n: ticks.append(i))
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a") and ticks == [0, 1, 2, 3]
    bare = tmp_path / "bare.mcap"
    record_run(bare, scenario=None)  # the recorded map stands in for the scenario
    assert main(["render", str(bare), "-o", str(tmp_path / "bare.png")]) == 0
    assert (tmp_path / "bare.png").stat().st_size > 0
    assert main(["render", str(out), "-o", str(tmp_path / "run.jpg")]) == 2
    assert ".png or a .gif" in capsys.readouterr().err


def test_replay_selection_by_keys_and_start(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    record_run(out)
    rec = read_recording(out)
    everything = select(rec, ReplayOptions())
    assert all(not t.startswith("/") for t in everything.topics)
    assert all(why == "a derived Foxglove view" for why in everything.skipped.values())
    poses = select(rec, ReplayOptions(keyexpr="nrobotic/t/robots/*/pose"))
    assert set(poses.topics) == {K.pose("a"), K.pose("b")} and len(poses.messages) == 80
    later = select(rec, ReplayOptions(keyexpr="nrobotic/t/robots/a/pose", start_s=1.0))
    t0 = min(m.log_time for m in poses.messages if m.channel.topic == K.pose("a"))
    assert later.messages and all(m.log_time >= t0 + 10**9 for m in later.messages)
    assert len(later.messages) < 40


def test_split_files_are_each_complete(tmp_path: Path) -> None:
    out = tmp_path / "split.mcap"
    record_run(out, split_bytes=20_000, chunk_size=4_000)
    parts = sorted(tmp_path.glob("split_*.mcap"))
    assert len(parts) >= 2 and parts[0] == part_path(out, 0) and not out.exists()
    total = 0
    for k, p in enumerate(parts):
        rec = read_recording(p)
        assert rec.complete and rec.metadata["nrobotic"]["part"] == str(k)
        topics = [m.channel.topic for m in rec.messages]
        assert K.map in topics  # the latest map opens every part
        total += sum(1 for m in rec.messages if m.channel.topic == K.pose("a"))
    assert total == 40


def test_memory_bus_queue_subscription() -> None:
    bus = MemoryBus()
    q = bus.subscribe_queue("nrobotic/t/**")
    bus.put("nrobotic/t/a", b"1")
    bus.put("other/a", b"2")
    bus.put("nrobotic/t/b/c", b"3")
    assert q.drain(1) == [("nrobotic/t/a", b"1")]
    assert q.drain(10) == [("nrobotic/t/b/c", b"3")] and q.drain(10) == []
    q.undeclare()
    bus.put("nrobotic/t/a", b"4")
    assert q.drain(10) == []
