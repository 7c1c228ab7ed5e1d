"""The runtime commands: coordinator, robot, router, mission, fleet, launch.

Every process command takes ``--connect``/``--listen`` Zenoh endpoints and
``--mode``; with none given, a process listens on a free loopback port... no:
it joins as a peer with multicast scouting off, so give the coordinator a
``--listen`` and the others a ``--connect`` (``nrobotic launch`` does it).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from nrobotic.bus import Endpoints, ZenohBus
from nrobotic.config import DEFAULT_EPOCH_NS, SimClock
from nrobotic.errors import NroboticError
from nrobotic.keys import Keys

ConnectOpt = Annotated[
    list[str] | None,
    typer.Option("--connect", "-e", help="Zenoh endpoint to connect to (repeatable), "
                 "e.g. tcp/127.0.0.1:7447."),
]
ListenOpt = Annotated[
    list[str] | None,
    typer.Option("--listen", "-l", help="Zenoh endpoint to listen on (repeatable)."),
]
ModeOpt = Annotated[str, typer.Option("--mode", help="Zenoh mode: peer, client or router.")]
FleetOpt = Annotated[str, typer.Option("--fleet", help="Fleet name: keys live under "
                                       "nrobotic/<fleet>/.")]
ScaleOpt = Annotated[float, typer.Option("--time-scale", help="Simulated time runs K times "
                                         "faster than the wall clock.")]
EpochOpt = Annotated[int, typer.Option("--epoch-ns", help="Epoch of simulated time, ns "
                                       "(the launcher passes its own).")]
ScenarioOpt = Annotated[str, typer.Option("--scenario", "-s", help="Scenario file, or a "
                                          "bundled scenario's name.")]
CredentialsOpt = Annotated[
    Path | None,
    typer.Option("--credentials", help="Credential file from `nrobotic security init`: "
                 "authenticate to the router with its user and password."),
]

mission_app = typer.Typer(help="Submit, list and cancel missions.", no_args_is_help=True)


def _endpoints(connect: list[str] | None, listen: list[str] | None, mode: str,
               credentials: Path | None = None) -> Endpoints:
    from nrobotic.cli import fail

    if mode not in ("peer", "client", "router"):
        fail(f"--mode: must be peer, client or router, got {mode!r}")
    if mode == "client" and not connect:
        fail("--mode client needs at least one --connect endpoint")
    extra: dict[str, str] = {}
    if credentials is not None:
        from nrobotic.platform.security import SecurityError, credentials_extra

        try:
            extra = credentials_extra(credentials)
        except SecurityError as err:
            fail(f"--credentials: {err}")
    return Endpoints(connect=tuple(connect or ()), listen=tuple(listen or ()), mode=mode,
                     extra=extra)


def _keys(fleet: str) -> Keys:
    from nrobotic.cli import fail

    try:
        return Keys(fleet)
    except ValueError as err:
        fail(f"--fleet: {err}")


def _clock(scale: float, epoch_ns: int) -> SimClock:
    from nrobotic.cli import fail

    if not (math.isfinite(scale) and scale > 0):
        fail(f"--time-scale: must be a positive number, got {scale}")
    return SimClock(scale, epoch_ns)


def _open(endpoints: Endpoints) -> ZenohBus:
    from nrobotic.cli import fail

    try:
        return ZenohBus(endpoints)
    except Exception as err:  # zenoh raises its own ZError for bad endpoints
        fail(f"cannot open a Zenoh session: {err}")


def register(app: typer.Typer) -> None:
    from nrobotic.cli import fail, resolve_scenario

    @app.command()
    def coordinator(
        scenario: ScenarioOpt,
        connect: ConnectOpt = None,
        listen: ListenOpt = None,
        mode: ModeOpt = "peer",
        fleet: FleetOpt = "default",
        time_scale: ScaleOpt = 1.0,
        epoch_ns: EpochOpt = DEFAULT_EPOCH_NS,
        fleet_rate: Annotated[float, typer.Option(help="Fleet snapshots per second.")] = 5.0,
        credentials: CredentialsOpt = None,
        state: Annotated[str | None, typer.Option(
            "--state", help="SQLite file of the coordinator's state (missions, map, robots), "
            "reloaded on restart; default nrobotic-<fleet>.db here; :memory: for none.",
        )] = None,
    ) -> None:
        """Run the coordinator: global map, fleet registry, missions."""
        from nrobotic.platform.runner import run_coordinator
        from nrobotic.platform.store import StateError

        try:
            scn = resolve_scenario(scenario)
        except NroboticError as err:
            fail(str(err))
        try:
            run_coordinator(scn, _endpoints(connect, listen, mode, credentials), _keys(fleet),
                            _clock(time_scale, epoch_ns), fleet_rate, state=state)
        except StateError as err:
            fail(str(err))

    @app.command()
    def robot(
        id: Annotated[str, typer.Option("--id", help="The robot's id in the scenario.")],
        scenario: ScenarioOpt,
        connect: ConnectOpt = None,
        listen: ListenOpt = None,
        mode: ModeOpt = "peer",
        fleet: FleetOpt = "default",
        time_scale: ScaleOpt = 1.0,
        epoch_ns: EpochOpt = DEFAULT_EPOCH_NS,
        seed: Annotated[int, typer.Option(help="Seed of the planner and sensor noise.")] = 1,
        start: Annotated[str | None, typer.Option(help="Start pose X,Y instead of the "
                                                  "scenario's.")] = None,
        credentials: CredentialsOpt = None,
    ) -> None:
        """Run one robot agent (simulated robot, sensors, on-line planning)."""
        from nrobotic.platform.runner import run_robot

        try:
            scn = resolve_scenario(scenario)
            pos = _xy(start, "--start") if start else None
            run_robot(scn, id, _endpoints(connect, listen, mode, credentials), _keys(fleet),
                      _clock(time_scale, epoch_ns), pos, seed)
        except NroboticError as err:
            fail(str(err))

    @app.command()
    def router(
        connect: ConnectOpt = None,
        listen: ListenOpt = None,
        config: Annotated[Path | None, typer.Option(
            "--config", help="Router configuration from `nrobotic security init` "
            "(authentication, access control, endpoints); --listen/--connect "
            "override its endpoints.")] = None,
    ) -> None:
        """Run a Zenoh router (for several hosts): processes connect to it as clients."""
        from nrobotic.platform.runner import run_router

        extra: dict[str, str] = {}
        if config is not None:
            from nrobotic.platform.security import SecurityError, router_extra

            try:
                extra, file_listen, file_connect = router_extra(config)
            except SecurityError as err:
                fail(f"--config: {err}")
            listen = listen or file_listen
            connect = connect or file_connect
        ep = Endpoints(connect=tuple(connect or ()),
                       listen=tuple(listen or ["tcp/127.0.0.1:7447"]), mode="router",
                       extra=extra)
        try:
            run_router(ep)
        except Exception as err:  # zenoh.ZError: a configuration or endpoint it refuses
            if type(err).__name__ != "ZError":
                raise
            fail(f"cannot start the router: {err}")

    @app.command()
    def launch(
        scenario: Annotated[str, typer.Argument(help="Scenario file or bundled name.")],
        record: Annotated[Path | None, typer.Option(help="Record every message to this "
                                                    "MCAP file (default: one in the run "
                                                    "folder).")] = None,
        summary: Annotated[Path | None, typer.Option(help="Write the run summary JSON "
                                                     "here.")] = None,
        plot: Annotated[Path | None, typer.Option(help="PNG of the run (default: in the "
                                                  "run folder).")] = None,
        time_scale: ScaleOpt = 1.0,
        timeout: Annotated[float, typer.Option(help="Give up after this many wall "
                                               "seconds.")] = 600.0,
        fleet: FleetOpt = "default",
        runs_dir: Annotated[Path, typer.Option(help="Where run folders go.")] = Path("runs"),
        security: Annotated[Path | None, typer.Option(
            help="Folder from `nrobotic security init`: the router enforces its access "
            "control, every process authenticates with its own credential.")] = None,
    ) -> None:
        """Run a scenario: coordinator and one process per robot, its missions, a summary."""
        from nrobotic.platform.launch import LaunchError, LaunchOptions
        from nrobotic.platform.launch import launch as do_launch

        try:
            scn = resolve_scenario(scenario)
        except NroboticError as err:
            fail(str(err))
        _clock(time_scale, DEFAULT_EPOCH_NS)
        _keys(fleet)
        path = _scenario_path(scenario, scn)
        opts = LaunchOptions(time_scale=time_scale, timeout_s=timeout, fleet=fleet,
                             summary=summary, plot=plot, record=record, run_dir=runs_dir,
                             security=security)
        try:
            result = do_launch(path, scn, opts)
        except LaunchError as err:
            fail(str(err), code=1)
        _print_summary(result)
        raise typer.Exit(0 if result["ok"] else 1)

    @app.command("fleet")
    def fleet_cmd(
        connect: ConnectOpt = None,
        listen: ListenOpt = None,
        mode: ModeOpt = "peer",
        fleet: FleetOpt = "default",
        once: Annotated[bool, typer.Option(help="Print one snapshot and exit.")] = False,
        timeout: Annotated[float, typer.Option(help="Wait this long for a snapshot, "
                                               "s.")] = 10.0,
        credentials: CredentialsOpt = None,
    ) -> None:
        """A live table of the robots (from the coordinator's fleet snapshots)."""
        from rich.live import Live

        from nrobotic.platform.client import FleetWatcher

        with _open(_endpoints(connect, listen, mode, credentials)) as bus:
            watcher = FleetWatcher(bus, _keys(fleet))
            deadline = time.monotonic() + timeout
            while watcher.latest is None:
                if time.monotonic() > deadline:
                    watcher.close()
                    fail(f"no fleet snapshot within {timeout:g} s (is a coordinator running?)",
                         code=1)
                time.sleep(0.1)
            if once:
                typer.echo(_fleet_table_text(watcher.latest))
                watcher.close()
                return
            try:
                with Live(_fleet_table(watcher.latest), refresh_per_second=4) as live:
                    while True:
                        time.sleep(0.25)
                        live.update(_fleet_table(watcher.latest))
            except KeyboardInterrupt:
                pass
            finally:
                watcher.close()

    app.add_typer(mission_app, name="mission")

    @mission_app.command("submit")
    def mission_submit(
        goal: Annotated[str, typer.Option(help="Goal X,Y in metres.")],
        robot: Annotated[str | None, typer.Option(help="Robot id (default: the nearest "
                                                  "idle robot).")] = None,
        priority: Annotated[int, typer.Option(help="Higher runs first.")] = 0,
        id: Annotated[str | None, typer.Option("--id", help="Client-chosen mission id "
                                               "(a retry is not duplicated).")] = None,
        wait: Annotated[bool, typer.Option(help="Follow the mission's states to the "
                                           "end.")] = False,
        requeue_on_loss: Annotated[bool, typer.Option(
            "--requeue-on-loss", help="If its robot is lost, queue the mission again (for "
            "another idle robot, or the named one when it is back) instead of failing it.",
        )] = False,
        timeout: Annotated[float, typer.Option(help="With --wait: give up after this many "
                                               "s.")] = 600.0,
        connect: ConnectOpt = None,
        listen: ListenOpt = None,
        mode: ModeOpt = "peer",
        fleet: FleetOpt = "default",
        credentials: CredentialsOpt = None,
    ) -> None:
        """Submit a mission; prints its id (with --wait, its states; exit 1 unless it succeeds)."""
        from nrobotic.platform import client

        xy = _xy(goal, "--goal")
        keys = _keys(fleet)
        with _open(_endpoints(connect, listen, mode, credentials)) as bus:
            try:
                reply = client.submit(bus, keys, xy, robot, priority, id,
                                      requeue_on_loss=requeue_on_loss)
            except client.NoCoordinator as err:
                fail(str(err), code=1)
            if not reply.ok or reply.mission is None:
                e = reply.error
                fail(f"mission rejected: {e.code}: {e.message}" if e else "mission rejected",
                     code=1)
            typer.echo(reply.mission.id)
            if not wait:
                return
            final = client.follow(
                bus, keys, reply.mission.id, timeout,
                on_state=lambda m: typer.echo(
                    f"{m.id} {m.state}{' (' + m.reason + ')' if m.reason else ''}", err=True),
            )
        if final is None:
            fail(f"mission {reply.mission.id} did not end within {timeout:g} s", code=1)
        raise typer.Exit(0 if final.state == "succeeded" else 1)

    @mission_app.command("list")
    def mission_list(
        connect: ConnectOpt = None,
        listen: ListenOpt = None,
        mode: ModeOpt = "peer",
        fleet: FleetOpt = "default",
        as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
        credentials: CredentialsOpt = None,
    ) -> None:
        """List the coordinator's missions and their states."""
        from nrobotic.platform import client

        with _open(_endpoints(connect, listen, mode, credentials)) as bus:
            try:
                missions = client.list_missions(bus, _keys(fleet))
            except client.NoCoordinator as err:
                fail(str(err), code=1)
        if as_json:
            typer.echo(json.dumps([m.model_dump(mode="json") for m in missions], indent=2))
            return
        for m in missions:
            typer.echo(f"{m.id}\t{m.robot or '-'}\t{m.state}\t{list(m.goal)}\t{m.reason}")

    @mission_app.command("cancel")
    def mission_cancel(
        mission_id: Annotated[str, typer.Argument(help="The mission's id.")],
        connect: ConnectOpt = None,
        listen: ListenOpt = None,
        mode: ModeOpt = "peer",
        fleet: FleetOpt = "default",
        credentials: CredentialsOpt = None,
    ) -> None:
        """Cancel a mission."""
        from nrobotic.platform import client

        with _open(_endpoints(connect, listen, mode, credentials)) as bus:
            try:
                reply = client.cancel(bus, _keys(fleet), mission_id)
            except client.NoCoordinator as err:
                fail(str(err), code=1)
        if not reply.ok:
            e = reply.error
            fail(f"{e.code}: {e.message}" if e else "cancel refused", code=1)
        typer.echo(f"{mission_id} cancelled")


def _xy(text: str, flag: str) -> tuple[float, float]:
    from nrobotic.cli import fail

    parts = text.split(",")
    try:
        x, y = (float(p) for p in parts)
    except ValueError:
        fail(f"{flag}: expected X,Y (two numbers), got {text!r}")
    if not (math.isfinite(x) and math.isfinite(y)):
        fail(f"{flag}: coordinates must be finite, got {text!r}")
    return x, y


def _scenario_path(arg: str, scn: Any) -> Path:
    """A file path for child processes (a bundled name is written out once)."""
    p = Path(arg)
    if p.exists():
        return p.resolve()
    from nrobotic.cli import _bundled_dir

    res = _bundled_dir().joinpath(f"{arg}.json")
    out = Path("runs") / "scenarios" / f"{arg}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(res.read_text(encoding="utf-8"))
    return out.resolve()


def _fleet_rows(msg: Any) -> list[list[str]]:
    return [
        [r.robot_id, r.state, r.mission_id or "-", f"{r.x:.2f}", f"{r.y:.2f}",
         f"{r.theta:.2f}", f"{r.age_s:.1f}", "yes" if r.alive else "no"]
        for r in msg.robots
    ]


FLEET_HEADER = ["robot", "state", "mission", "x", "y", "theta", "age s", "alive"]


def _fleet_table(msg: Any) -> Any:
    from rich.table import Table

    t = Table(title="fleet")
    for h in FLEET_HEADER:
        t.add_column(h)
    for row in _fleet_rows(msg):
        t.add_row(*row)
    return t


def _fleet_table_text(msg: Any) -> str:
    lines = ["\t".join(FLEET_HEADER)] + ["\t".join(r) for r in _fleet_rows(msg)]
    return "\n".join(lines)


def _print_summary(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    from nrobotic.platform.rundata import contact_lines

    t = Table(title=f"{result['scenario']}: {'ok' if result['ok'] else 'NOT ok'}")
    for h in ["robot", "outcome", "distance", "optimum", "replans", "time s",
              "min obst. clear.", "min robot clear."]:
        t.add_column(h)
    for r in result["robots"]:
        t.add_row(r["id"], r["outcome"] + (f" ({r['reason']})" if r["reason"] else ""),
                  f"{r['distance']:.2f}", f"{r['optimum']:.2f}" if r["optimum"] else "-",
                  str(r["replans"]), f"{r['duration_s']:.1f}",
                  _fmt(r["min_obstacle_clearance"]), _fmt(r["min_robot_clearance"]))
    console = Console()
    console.print(t)
    for line in contact_lines(result.get("contacts", [])):
        console.print(line, style="bold red", markup=False, highlight=False)
    console.print(f"plot: {result.get('plot')}  run folder: {result.get('run_dir')}")


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"
