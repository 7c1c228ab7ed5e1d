"""The coordinator's durable state (SQLite), and a coordinator reloaded from it."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest

from nrobotic.bus import MemoryBus
from nrobotic.config import ManualClock
from nrobotic.keys import Keys
from nrobotic.messages import (
    Event,
    Mission,
    MissionReply,
    ObstacleReport,
    Pose,
    decode,
    encode,
)
from nrobotic.planner.scenario import parse_scenario
from nrobotic.platform.coordinator import Coordinator
from nrobotic.platform.mapservice import GlobalMap, ReportRejected
from nrobotic.platform.store import MEMORY, StateError, Store, restore_map
from nrobotic.robots.agent import RobotAgent

KEYS = Keys()
SCENARIO = {
    "name": "store",
    "bounds": [0, 0, 50, 50],
    "obstacles": [{"id": "box", "polygon": [[20, 20], [30, 20], [30, 30], [20, 30]]}],
    "robots": [
        {"id": "a", "start": [2, 2], "radius": 0.5},
        {"id": "b", "start": [48, 48], "radius": 0.5},
    ],
}


def mission(mid: str, state: str = "queued", seq: int = 1) -> Mission:
    return Mission(stamp_ns=5, seq=seq, id=mid, robot="a", goal=(3.0, 4.0),
                   state=state, created_ns=5)  # type: ignore[arg-type]


def pose(rid: str, x: float, y: float, stamp_ns: int, **kw: object) -> bytes:
    return encode(Pose(stamp_ns=stamp_ns, robot_id=rid, x=x, y=y, theta=0, radius=0.5,
                       **kw))  # type: ignore[arg-type]


def test_missions_map_and_poses_survive_a_reopen(tmp_path: Path) -> None:
    db = tmp_path / "state.db"
    with Store(db, "store") as st:
        st.save_mission(mission("m1"), '{"goal": [3, 4]}')
        st.save_mission(mission("m1", "moving", 3), None)  # the request is kept
        st.save_mission(mission("m2", "succeeded"), "{}")
        gm = GlobalMap.from_scenario(parse_scenario(SCENARIO))
        gm.merge(ObstacleReport(stamp_ns=1, robot_id="a",
                                polygon=[(5, 5), (8, 5), (8, 8), (5, 8)]))
        st.save_map(gm)
        st.save_poses([decode(Pose, pose("a", 1, 2, 9))])
    with Store(db, "store") as st:
        snap = st.load()
    assert [(m.id, m.state, m.seq) for m in snap.missions] == [("m1", "moving", 3),
                                                                ("m2", "succeeded", 1)]
    assert snap.requests == {"m1": '{"goal": [3, 4]}', "m2": "{}"}
    assert snap.map is not None and snap.map.version == 2 and snap.map.next_id == 2
    again = GlobalMap.from_scenario(parse_scenario(SCENARIO))
    restore_map(again, snap.map)
    assert again.message(0) == gm.message(0)
    # a robot that knew the restored version can clear what it held; one before cannot
    gone = ObstacleReport(stamp_ns=2, robot_id="a", polygon=[(5, 5), (8, 5), (8, 8)],
                          clears="D1", map_version=1)
    with pytest.raises(ReportRejected, match="changed at map version 2"):
        again.clear(gone)
    assert again.clear(gone.model_copy(update={"map_version": 2})).cleared
    assert "D1" not in again.obstacles and again.version == 3
    assert (snap.poses["a"].x, snap.poses["a"].y) == (1, 2)
    con = sqlite3.connect(db)
    try:
        assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    finally:
        con.close()


def test_unusable_state_files_are_refused_with_a_clear_message(tmp_path: Path) -> None:
    db = tmp_path / "state.db"
    Store(db, "store").close()
    with pytest.raises(StateError, match="belongs to scenario 'store', not 'other'"):
        Store(db, "other")
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"this is not SQLite" * 100)
    with pytest.raises(StateError, match="not a usable SQLite database"):
        Store(junk, "store")


def test_memory_store_keeps_nothing_between_opens() -> None:
    with Store(MEMORY, "store") as st:
        st.save_mission(mission("m1"), None)
        assert len(st.load().missions) == 1
    with Store(MEMORY, "store") as st:
        assert st.load().missions == []


# -- a coordinator reloaded from its store ----------------------------------------------


class Run:
    """A coordinator on the in-memory bus with robots ``a`` and ``b`` alive."""

    def __init__(self, db: Path, clock: ManualClock, bus: MemoryBus | None = None,
                 announce: tuple[str, ...] = ("a", "b")) -> None:
        self.bus = bus or MemoryBus()
        self.store = Store(db, "store")
        self.coord = Coordinator(self.bus, parse_scenario(SCENARIO), KEYS, clock,
                                 store=self.store, lost_grace_s=3.0)
        self.coord.start()
        self.tokens = {rid: self.bus.token(KEYS.alive(rid)) for rid in announce}

    def submit(self, body: dict[str, object]) -> MissionReply:
        (raw,) = self.bus.query(KEYS.mission_submit, json.dumps(body).encode())
        return decode(MissionReply, raw)

    def kill(self) -> None:
        """The coordinator dies: nothing of it but its state file is left."""
        self.coord.stop()
        self.store.close()


def test_reloaded_coordinator_keeps_missions_client_ids_map_and_poses(tmp_path: Path) -> None:
    clock = ManualClock()
    db = tmp_path / "c.db"
    run = Run(db, clock)
    run.bus.put(KEYS.pose("a"), pose("a", 2, 2, clock.now_ns()))
    run.bus.put(KEYS.pose("b"), pose("b", 48, 48, clock.now_ns()))
    assert run.submit({"goal": [10, 10], "robot": "a", "id": "go-a"}).ok
    assert run.submit({"goal": [40, 45], "id": "go-any"}).ok  # nearest idle: b
    clock.advance(1)
    run.bus.put(KEYS.events("a"), encode(Event(stamp_ns=clock.now_ns(), robot_id="a",
                                               kind="planned", mission_id="go-a")))
    run.bus.put(KEYS.obstacle_reports, encode(ObstacleReport(
        stamp_ns=clock.now_ns(), robot_id="a", polygon=[(5, 5), (8, 5), (8, 8), (5, 8)])))
    run.bus.put(KEYS.pose("a"), pose("a", 4, 3, clock.now_ns(), state="moving",
                                     mission_id="go-a"))
    run.coord._save_poses(every_s=0)
    before = {m.id: (m.state, m.robot, m.seq) for m in run.coord.missions.values()}
    assert before["go-a"][0] == "moving" and before["go-any"][0] == "assigned"
    run.kill()

    bus = MemoryBus()
    heard: list[Mission] = []
    bus.subscribe(KEYS.all_missions, lambda _k, p: heard.append(decode(Mission, p)))
    again = Run(db, clock, bus)
    after = {m.id: (m.state, m.robot, m.seq) for m in again.coord.missions.values()}
    assert after == before
    # the open missions were announced again (robots pick theirs up)
    assert {m.id for m in heard} == {"go-a", "go-any"}
    assert again.coord.map.version == 2
    assert again.coord.robots["a"].mission_id == "go-a"
    # a retried submission under the same client id is the same mission, not a new one
    retry = again.submit({"goal": [10, 10], "robot": "a", "id": "go-a"})
    assert retry.ok and retry.mission is not None and retry.mission.state == "moving"
    conflict = again.submit({"goal": [11, 10], "robot": "a", "id": "go-a"})
    assert conflict.error is not None and conflict.error.code == "id_conflict"
    # the last recorded pose is served to a restarted robot
    (raw,) = bus.query(KEYS.last_pose("a"), b"")
    assert (decode(Pose, raw).x, decode(Pose, raw).y) == (4, 3)
    assert bus.query(KEYS.last_pose("ghost"), b"") == [b"null"]
    # the robot's later events move the reloaded mission on
    bus.put(KEYS.events("a"), encode(Event(stamp_ns=clock.now_ns(), robot_id="a",
                                           kind="arrived", mission_id="go-a")))
    assert again.coord.missions["go-a"].state == "succeeded"
    again.kill()


def test_what_robots_did_unheard_is_caught_up_and_absent_robots_are_lost(
    tmp_path: Path,
) -> None:
    clock = ManualClock()
    db = tmp_path / "c.db"
    run = Run(db, clock)
    for rid, x in (("a", 2.0), ("b", 48.0)):
        run.bus.put(KEYS.pose(rid), pose(rid, x, x, clock.now_ns()))
    assert run.submit({"goal": [10, 10], "robot": "a", "id": "ma"}).ok
    assert run.submit({"goal": [40, 40], "robot": "b", "id": "mb"}).ok
    for rid in ("a", "b"):
        run.bus.put(KEYS.events(rid), encode(Event(
            stamp_ns=clock.now_ns(), robot_id=rid, kind="planned", mission_id=f"m{rid}")))
    run.kill()
    clock.advance(5)
    # a arrived while nobody listened; b's process is gone and never comes back
    again = Run(db, clock, announce=("a",))
    again.bus.put(KEYS.pose("a"), pose("a", 10, 10, clock.now_ns(), state="arrived"))
    assert again.coord.missions["ma"].state == "succeeded"
    assert again.coord.missions["mb"].state == "moving"
    again.coord._check_restored(now=again.coord._restored_at or 0.0)  # within the grace
    assert again.coord.missions["mb"].state == "moving"
    again.coord._check_restored(now=(again.coord._restored_at or 0.0) + 3.1)
    m = again.coord.missions["mb"]
    assert (m.state, m.reason) == ("failed", "robot_lost")
    again.kill()


def test_a_lost_robots_requeue_mission_goes_to_another_idle_robot(tmp_path: Path) -> None:
    clock = ManualClock()
    run = Run(tmp_path / "c.db", clock)
    for rid, x in (("a", 2.0), ("b", 48.0)):
        run.bus.put(KEYS.pose(rid), pose(rid, x, x, clock.now_ns()))
    assert run.submit({"goal": [5, 5], "id": "any", "requeue_on_loss": True}).ok
    assert run.submit({"goal": [6, 6], "id": "plain"}).ok
    assert run.submit({"goal": [45, 45], "robot": "b", "id": "named",
                       "requeue_on_loss": True}).ok
    assert run.coord.missions["any"].robot == "a"
    assert run.coord.missions["plain"].robot == "b"
    assert run.coord.missions["named"].state == "queued"  # b is busy
    run.tokens["a"].undeclare()  # a is lost: "any" is queued again, b takes it when idle
    m = run.coord.missions["any"]
    assert m.state == "queued" and m.robot is None and m.reason.startswith("robot_lost")
    run.tokens["b"].undeclare()  # b is lost too: "plain" fails, "named" waits for b
    m = run.coord.missions["plain"]
    assert (m.state, m.reason) == ("failed", "robot_lost")
    m = run.coord.missions["named"]
    assert (m.state, m.robot) == ("queued", "b")
    clock.advance(1)
    run.tokens["b"] = run.bus.token(KEYS.alive("b"))  # b is back, idle: takes the oldest
    m = run.coord.missions["any"]
    assert (m.state, m.robot) == ("assigned", "b")
    assert run.coord.missions["named"].state == "queued"  # b is busy
    run.bus.put(KEYS.events("b"), encode(Event(stamp_ns=clock.now_ns(), robot_id="b",
                                               kind="arrived", mission_id="any")))
    assert run.coord.missions["any"].state == "succeeded"
    m = run.coord.missions["named"]
    assert (m.state, m.robot) == ("assigned", "b")
    run.tokens["b"].undeclare()  # lost with a named mission: it waits for that robot
    m = run.coord.missions["named"]
    assert (m.state, m.robot) == ("queued", "b")
    run.kill()


def test_agent_keeps_a_silent_robot_as_a_still_disc_until_it_is_lost() -> None:
    bus, clock = MemoryBus(), ManualClock()
    scenario = parse_scenario(SCENARIO)
    agent = RobotAgent(bus, scenario, scenario.fleet()[0], KEYS, clock)
    agent.start()
    token = bus.token(KEYS.alive("b"))
    bus.put(KEYS.pose("b"), pose("b", 9, 9, clock.now_ns(), vx=1.0, state="moving"))
    ((rid, o),) = agent.live_others()
    assert (rid, o.pose.vx, o.pose.state) == ("b", 1.0, "moving")
    clock.advance(agent.opts.pose_timeout_s + 1)  # b went silent: a still disc where it was
    ((rid, o),) = agent.live_others()
    assert (o.pose.x, o.pose.y, o.pose.vx, o.pose.state, o.path) == (9, 9, 0.0, "idle", [])
    token.undeclare()  # known lost: dropped, and a late pose does not bring it back
    assert agent.live_others() == []
    bus.put(KEYS.pose("b"), pose("b", 9, 9, clock.now_ns()))
    assert agent.live_others() == []
    bus.token(KEYS.alive("b"))  # back again
    bus.put(KEYS.pose("b"), pose("b", 9, 9, clock.now_ns()))
    assert [r for r, _ in agent.live_others()] == ["b"]
    agent.stop()
