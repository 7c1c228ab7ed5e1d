"""Recording, killing and replaying as real processes over real Zenoh on loopback.

The test's own session listens on a free port (multicast scouting off); the
recorder or the replayer connects to it. Every wait polls against a deadline;
the recorder's progress is watched by reading its file while it writes
(the reader takes a file cut anywhere).
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from mcap.reader import make_reader

from nrobotic.bus import Endpoints, ZenohBus
from nrobotic.keys import Keys
from nrobotic.messages import Event, Liveliness, MapMsg, Pose, encode
from nrobotic.platform.reader import read_recording
from nrobotic.platform.recorder import RecordingWriter, model_schema

from .conftest import Procs, free_port, nrobotic, run_launch, short_scenario, wait_for

pytestmark = [pytest.mark.integration]

K = Keys("rec")
#: Replay timing tolerance: each message's offset from the first, against the recorded one.
TIMING_TOLERANCE_S = 0.1


def _listen() -> tuple[ZenohBus, str]:
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    return ZenohBus(Endpoints(listen=[ep])), ep


def _count(path: Path, topic_prefix: str = "nrobotic/") -> int:
    if not path.exists() or path.stat().st_size == 0:
        return 0
    try:
        rec = read_recording(path, keep_messages=False)
    except Exception:  # the header is still being written
        return 0
    return sum(c.count for c in rec.channels.values() if c.topic.startswith(topic_prefix))


def _start_recorder(procs: Procs, bus: ZenohBus, ep: str, out: Path) -> Any:
    p = procs.start("recorder", nrobotic("record", "-o", str(out), "--connect", ep,
                                         "--fleet", "rec"))
    wait_for(lambda: out.exists() and out.stat().st_size > 0, 30, "the recorder's file")
    probe = bus.session.declare_publisher(K.pose("probe"))
    wait_for(lambda: bool(getattr(probe.matching_status, "matching", probe.matching_status)),
             10, "the recorder's subscription")
    probe.undeclare()
    return p


def _pose(rid: str, i: int) -> bytes:
    return encode(Pose(stamp_ns=time.time_ns(), seq=i, robot_id=rid, x=i * 0.1, y=1.0,
                       theta=0.0, state="moving"))


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_or_sigint_closes_a_complete_file(procs: Procs, tmp_path: Path,
                                                   signum: int) -> None:
    out = tmp_path / "term.mcap"
    bus, ep = _listen()
    try:
        p = _start_recorder(procs, bus, ep, out)
        sent = []
        token = bus.token(K.alive("a"))
        for i in range(300):
            key = K.pose("a" if i % 2 else "b")
            sent.append((key, _pose(key.split("/")[-2], i)))
            bus.put(*sent[-1])
        bus.put(K.pose("a"), b'{"stamp_ns": 1, "robot_id": "a"}')  # not a Pose: refused
        sent.append(("nrobotic/rec/custom", b'{"hello": "world"}'))
        bus.put(*sent[-1])
        token.undeclare()
        wait_for(lambda: _count(out) >= len(sent) + 2, 20, "every message in the file")
        os.killpg(p.pid, signum)
        assert p.wait(timeout=20) == 0
    finally:
        bus.close()
    log = procs.log("recorder")
    assert "not a valid nrobotic.Pose" in log and "Traceback" not in log
    with open(out, "rb") as f:
        reader = make_reader(f)  # the seeking reader: it needs the summary and the index
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.chunk_indexes
        msgs = [(ch.topic, sc.name if sc else "", m.data) for sc, ch, m in reader.iter_messages()]
    assert summary.statistics.message_count == len(msgs)
    got = [(t, d) for t, _, d in msgs if t.startswith("nrobotic/") and not t.endswith("/alive")]
    assert got == sent
    alive = [json.loads(d)["alive"] for t, s, d in msgs if t == K.alive("a")]
    assert alive == [True, False]
    validators: dict[str, Any] = {}
    for sc_data in read_recording(out).schemas.values():
        if sc_data.name.startswith("foxglove."):
            validators[sc_data.name] = jsonschema.Draft202012Validator(json.loads(sc_data.data))
    for _, name, data in msgs:
        if name.startswith("foxglove."):
            validators[name].validate(json.loads(data))


def test_sigkill_loses_at_most_the_last_second(procs: Procs, tmp_path: Path) -> None:
    out = tmp_path / "kill.mcap"
    bus, ep = _listen()
    sent_at: list[float] = []
    stop = threading.Event()
    try:
        p = _start_recorder(procs, bus, ep, out)

        def publish() -> None:
            i = 0
            while not stop.is_set():
                bus.put(K.pose("a"), _pose("a", i))
                sent_at.append(time.monotonic())
                i += 1
                stop.wait(0.005)

        th = threading.Thread(target=publish, daemon=True)
        th.start()
        wait_for(lambda: len(sent_at) > 0 and time.monotonic() - sent_at[0] > 3.0, 20,
                 "3 s of publishing")
        killed_at = time.monotonic()
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
        wait_for(lambda: time.monotonic() - killed_at > 0.3, 5, "a little more publishing")
        stop.set()
        th.join(timeout=5)
    finally:
        stop.set()
        bus.close()
    rec = read_recording(out)
    assert not rec.complete and "truncated" in rec.lost()
    seqs = [json.loads(m.data)["seq"] for m in rec.messages if m.channel.topic == K.pose("a")]
    assert seqs == list(range(len(seqs)))  # a prefix of what was sent, in order
    before = sum(1 for t in sent_at if t <= killed_at - 1.0)
    assert before > 100
    assert len(seqs) >= before, (len(seqs), before)


def _recording(path: Path, time_scale: float) -> list[tuple[str, bytes, int]]:
    """A recording with known times (ns after the first): poses, events, map, liveliness."""
    t0 = 1_800_000_000_000_000_000
    expected: list[tuple[str, bytes, int]] = []
    meta = {"nrobotic": {"fleet": "rec", "time_scale": repr(time_scale)}}
    with RecordingWriter(path, meta) as w:
        alive = Liveliness(stamp_ns=t0, robot_id="a", alive=True)
        w.write(K.alive("a"), model_schema(Liveliness), encode(alive), t0, t0)
        m = MapMsg(stamp_ns=t0, version=1, bounds=(0, 0, 10, 10), obstacles=[])
        w.write(K.map, model_schema(MapMsg), encode(m), t0, t0)
        expected.append((K.map, encode(m), 0))
        w.write("/foxglove/rec/log", None, b"{}", t0, t0)  # a derived view: never replayed
        for i in range(60):
            dt = int(i * 0.05e9) + (int(0.3e9) if i >= 30 else 0)  # a 0.3 s gap halfway
            for rid in ("a", "b"):
                data = encode(Pose(stamp_ns=t0 + dt, seq=i, robot_id=rid, x=i, y=0, theta=0))
                w.write(K.pose(rid), model_schema(Pose), data, t0 + dt, t0 + dt, i)
                expected.append((K.pose(rid), data, dt))
            if i % 20 == 0:
                e = encode(Event(stamp_ns=t0 + dt, robot_id="a", kind="planned"))
                w.write(K.events("a"), model_schema(Event), e, t0 + dt, t0 + dt)
                expected.append((K.events("a"), e, dt))
            if i % 10 == 9:
                w.flush()
        end = t0 + expected[-1][2]
        gone = Liveliness(stamp_ns=end, robot_id="a", alive=False)
        w.write(K.alive("a"), model_schema(Liveliness), encode(gone), end, end)
    return expected


def _subscribe(bus: ZenohBus) -> tuple[list[tuple[str, bytes, float]], list[tuple[str, bool]]]:
    got: list[tuple[str, bytes, float]] = []
    alive: list[tuple[str, bool]] = []
    bus.subscribe("nrobotic/**", lambda k, p: got.append((k, p, time.monotonic())))
    bus.watch_alive("nrobotic/**", lambda k, a: alive.append((k, a)))
    return got, alive


def test_replay_into_a_fresh_subscriber(procs: Procs, tmp_path: Path) -> None:
    path = tmp_path / "play.mcap"
    expected = _recording(path, time_scale=2.0)
    bus, ep = _listen()
    try:
        got, alive = _subscribe(bus)
        p = procs.start("replay", nrobotic("replay", str(path), "--connect", ep))
        assert p.wait(timeout=30) == 0, procs.log("replay")
        wait_for(lambda: len(got) >= len(expected), 5, "every replayed message")
        wait_for(lambda: len(alive) >= 2, 5, "the liveliness token to come and go")
    finally:
        bus.close()
    assert [(k, d) for k, d, _ in got] == [(k, d) for k, d, _ in expected]
    # timing: recorded offsets / time scale 2, at rate 1
    t_first = got[0][2]
    errors = [abs((t - t_first) - dt / 2.0 / 1e9) for (_, _, t), (_, _, dt) in
              zip(got, expected, strict=True)]
    assert max(errors) <= TIMING_TOLERANCE_S, max(errors)
    assert alive == [(K.alive("a"), True), (K.alive("a"), False)]
    assert "replayed" in procs.log("replay")


def test_replay_of_a_truncated_file_plays_what_was_recovered(procs: Procs,
                                                             tmp_path: Path) -> None:
    full = tmp_path / "full.mcap"
    total = len(_recording(full, time_scale=10.0))
    cut = tmp_path / "cut.mcap"
    data = full.read_bytes()
    for frac in (0.6, 0.5, 0.4, 0.3):  # a cut inside the data, past the first chunks
        cut.write_bytes(data[: int(len(data) * frac)])
        recovered = [m for m in read_recording(cut).messages
                     if m.channel.topic.startswith("nrobotic/")
                     and not m.channel.topic.endswith("/alive")]
        if 0 < len(recovered) < total:
            break
    assert 0 < len(recovered) < total
    bus, ep = _listen()
    try:
        got, _ = _subscribe(bus)
        p = procs.start("replay", nrobotic("replay", str(cut), "--connect", ep, "--rate", "4"))
        assert p.wait(timeout=30) == 0, procs.log("replay")
        wait_for(lambda: len(got) >= len(recovered), 5, "the recovered messages")
    finally:
        bus.close()
    assert [d for _, d, _ in got] == [m.data for m in recovered]
    log = procs.log("replay")
    assert "warning:" in log and "truncated" in log and "recovered" in log


def test_launch_records_by_default(tmp_path: Path) -> None:
    code, summary, out = run_launch(tmp_path, short_scenario(tmp_path), 10, 120)
    assert code == 0, out
    (recording,) = (tmp_path / "runs").glob("short_trip-*/short_trip-*.mcap")
    rec = read_recording(recording)
    assert rec.complete and not rec.problems
    assert rec.metadata["nrobotic.scenario"]["name"] == "short_trip"
    topics = {c.topic for c in rec.channels.values()}
    assert {"nrobotic/default/map", "nrobotic/default/robots/r1/pose",
            "nrobotic/default/robots/r1/alive", "nrobotic/default/mission_requests"} <= topics
    alive = [json.loads(m.data)["alive"] for m in rec.messages
             if m.channel.topic == "nrobotic/default/robots/r1/alive"]
    assert alive[0] is True and alive[-1] is False  # the recorder stopped last
    from nrobotic.platform.inspect import inspect_report

    rep = inspect_report(rec)
    robots = summary["robots"]
    assert isinstance(robots, list)
    (mine,) = rep["run"]["robots"]
    assert mine["outcome"] == robots[0]["outcome"] == "succeeded"
    assert abs(mine["distance"] - robots[0]["distance"]) < 1e-6 + 0.01 * robots[0]["distance"]
