"""Authentication and access control, enforced by a real ``nrobotic router`` process.

The router runs with the configuration ``nrobotic security init`` wrote; every
session in these tests is a client of it. Zenoh drops a denied message
without telling the sender, so each check looks at the receiving side, with a
message that is allowed as a control (sent after the forged ones on the same
session, so that once it arrived the forged ones would have arrived too).
"""

from __future__ import annotations

import json
import subprocess
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from nrobotic.bus import Endpoints, ZenohBus
from nrobotic.keys import Keys
from nrobotic.platform import client
from nrobotic.platform.security import credentials_extra
from tests.integration.conftest import (
    Procs,
    free_port,
    nrobotic,
    run_launch,
    short_scenario,
    wait_for,
)

pytestmark = pytest.mark.integration

KEYS = Keys("default")


@dataclass
class Secured:
    dir: Path
    endpoint: str
    router: subprocess.Popen[bytes]

    def session(self, user: str | None, password: str | None = None,
                timeout_ms: int = 3000) -> ZenohBus:
        extra = credentials_extra(self.dir / f"{user}.json") if user else {}
        if password is not None:
            extra["transport/auth/usrpwd/password"] = json.dumps(password)
        return ZenohBus(Endpoints(connect=[self.endpoint], mode="client", extra=extra,
                                  connect_timeout_ms=timeout_ms))


@pytest.fixture
def secured(tmp_path: Path, procs: Procs) -> Iterator[Secured]:
    sec = tmp_path / "security"
    out = subprocess.run(nrobotic("security", "init", "--out", str(sec), "--robots", "r1,r2",
                                  "--operators", "op1"),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = procs.start("router", nrobotic("router", "--config", str(sec / "router.json5"),
                                            "--listen", endpoint))
    s = Secured(sec, endpoint, router)
    # the router is up (and took its configuration) once a valid credential gets in
    bus = s.session("operator-op1", timeout_ms=20000)
    bus.close()
    assert router.poll() is None, procs.log("router")
    yield s


class Collector:
    def __init__(self) -> None:
        self.keys: list[str] = []
        self.lock = threading.Lock()

    def __call__(self, key: str, payload: bytes) -> None:
        with self.lock:
            self.keys.append(key)

    def has(self, key: str) -> bool:
        with self.lock:
            return key in self.keys


def test_sessions_without_or_with_wrong_credentials_are_refused(secured: Secured) -> None:
    with pytest.raises(Exception, match="Unable to connect"):
        secured.session(None, timeout_ms=2000)
    with pytest.raises(Exception, match="Unable to connect"):
        secured.session("robot-r1", password="not-the-password", timeout_ms=2000)
    secured.session("robot-r1").close()  # the right password gets in
    assert secured.router.poll() is None


def test_a_robot_cannot_put_another_robots_pose_or_the_map(secured: Secured) -> None:
    watcher = secured.session("recorder")  # the recorder may hear everything
    r1 = secured.session("robot-r1")
    coord = secured.session("coordinator")
    got = Collector()
    try:
        watcher.subscribe("nrobotic/**", got)
        own = KEYS.pose("r1")
        wait_for(lambda: (r1.put(own, b"{}"), got.has(own))[1], 10, "r1's own pose")
        for forged in (KEYS.pose("r2"), KEYS.map, KEYS.fleet, KEYS.mission("m1")):
            r1.put(forged, b"{}")
        sentinel = KEYS.events("r1")
        r1.put(sentinel, b"{}")
        wait_for(lambda: got.has(sentinel), 10, "r1's event after the forged puts")
        # the coordinator may put the map: the watcher hears it
        wait_for(lambda: (coord.put(KEYS.map, b"{}"), got.has(KEYS.map))[1], 10,
                 "the coordinator's map")
        with got.lock:
            from_r1 = [k for k in got.keys if k != KEYS.map]
        assert set(from_r1) == {own, sentinel}
    finally:
        for b in (r1, coord, watcher):
            b.close()


def test_operators_submit_missions_and_robots_cannot(
    secured: Secured, procs: Procs, tmp_path: Path
) -> None:
    sec = secured.dir
    coord = procs.start("coordinator", nrobotic(
        "coordinator", "--scenario", "paper_simple", "--mode", "client",
        "--connect", secured.endpoint, "--credentials", str(sec / "coordinator.json")))
    robot = secured.session("robot-r1")
    try:
        # a robot may ask for the map: the coordinator is up and reachable
        wait_for(lambda: bool(robot.query(KEYS.map, b"", timeout_s=0.5)), 30,
                 f"the coordinator's map; log: {procs.log('coordinator')[-500:]}")
        # ... and where it was last seen, but not where another robot was
        assert len(robot.query(KEYS.last_pose("r1"), b"", timeout_s=2.0)) == 1
        assert robot.query(KEYS.last_pose("r2"), b"", timeout_s=1.0) == []
        body = json.dumps({"goal": [90, 90], "id": "forged"}).encode()
        assert robot.query(KEYS.mission_submit, body, timeout_s=2.0) == []
        assert robot.query(KEYS.mission_list, b"{}", timeout_s=1.0) == []
    finally:
        robot.close()
    out = subprocess.run(nrobotic(
        "mission", "submit", "--goal", "90,90", "--id", "by-operator", "--mode", "client",
        "--connect", secured.endpoint, "--credentials", str(sec / "operator-op1.json")),
        capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "by-operator"
    op = secured.session("operator-op1")
    try:
        missions = client.list_missions(op, KEYS)
    finally:
        op.close()
    assert [m.id for m in missions] == ["by-operator"]  # the robot's never got in
    assert coord.poll() is None, procs.log("coordinator")


def test_mutual_tls_router_admits_only_clients_with_a_certificate_of_their_own(
    tmp_path: Path, procs: Procs
) -> None:
    pytest.importorskip("cryptography", reason="TLS needs the 'security' extra")
    sec = tmp_path / "tls"
    endpoint = f"tls/127.0.0.1:{free_port()}"
    out = subprocess.run(nrobotic("security", "init", "--out", str(sec), "--robots", "r1,r2",
                                  "--operators", "op1", "--tls", "--listen", endpoint),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    router = procs.start("router", nrobotic("router", "--config", str(sec / "router.json5")))

    def session(user: str, cert_of: str | None = None, timeout_ms: int = 3000) -> ZenohBus:
        extra = credentials_extra(sec / f"{user}.json")
        for k in ("connect_certificate", "connect_private_key"):
            key = f"transport/link/tls/{k}"
            if cert_of is None:
                continue
            if cert_of == "":
                del extra[key]
            else:
                extra[key] = credentials_extra(sec / f"{cert_of}.json")[key]
        return ZenohBus(Endpoints(connect=[endpoint], mode="client", extra=extra,
                                  connect_timeout_ms=timeout_ms))

    watcher = session("recorder", timeout_ms=20000)  # the router is up
    got = Collector()
    r1 = session("robot-r1")
    # user robot-r1 with robot-r2's certificate: no subject has both, nothing is allowed
    mixed = session("robot-r1", cert_of="robot-r2")
    try:
        assert router.poll() is None, procs.log("router")
        with pytest.raises(Exception, match="Unable to connect"):
            session("robot-r2", cert_of="", timeout_ms=2000)  # no client certificate
        watcher.subscribe("nrobotic/**", got)
        own = KEYS.pose("r1")
        wait_for(lambda: (r1.put(own, b"{}"), got.has(own))[1], 10, "r1's pose over TLS")
        mixed.put(KEYS.events("r1"), b"{}")
        r1.put(KEYS.map, b"{}")
        sentinel = KEYS.path("r1")
        r1.put(sentinel, b"{}")
        wait_for(lambda: got.has(sentinel), 10, "r1's path after the others")
        with got.lock:
            assert set(got.keys) == {own, sentinel}
    finally:
        for b in (mixed, r1, watcher):
            b.close()


def test_launch_with_security_runs_every_process_under_the_list(tmp_path: Path) -> None:
    sec = tmp_path / "security"
    out = subprocess.run(nrobotic("security", "init", "--out", str(sec), "--robots", "r1",
                                  "--operators", "op1"),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    code, summary, log = run_launch(tmp_path, short_scenario(tmp_path), 10, 90,
                                    extra=["--security", str(sec)])
    assert code == 0, log[-2000:]
    assert [r["outcome"] for r in summary["robots"]] == ["succeeded"]  # type: ignore[index]
    rec = subprocess.run(nrobotic("inspect", str(summary["recording"]), "--json"),
                         capture_output=True, text=True, timeout=60)
    assert rec.returncode == 0, rec.stderr
    topics = {c["topic"] for c in json.loads(rec.stdout)["channels"]}
    # the recorder, under its own credential, heard the robot and the coordinator
    assert {KEYS.pose("r1"), KEYS.map, KEYS.fleet} <= topics
