"""A whole fleet in one process: the coordinator and every robot agent on the in-memory
bus, simulated time advanced by hand in fixed steps. Deterministic for a given seed and
free of the operating system's scheduling, it is what the in-process tests and the
moving-object benchmark run; ``nrobotic launch`` runs the same code as processes."""

from __future__ import annotations

from nrobotic.bus import MemoryBus
from nrobotic.config import ManualClock
from nrobotic.keys import Keys
from nrobotic.messages import Event, MapMsg, Mission, PathMsg, Pose, decode
from nrobotic.planner.scenario import Scenario
from nrobotic.platform import client
from nrobotic.platform.coordinator import Coordinator
from nrobotic.platform.rundata import RunData, summarize
from nrobotic.robots.agent import AgentOptions, RobotAgent

#: control step of the simulation, simulated seconds (the agents' 20 Hz)
DT = 0.05


class FleetSim:
    """The scenario's fleet with its missions submitted; ``run`` steps it to the end."""

    def __init__(self, scenario: Scenario, seed: int = 1, late_escape_ticks: int = 1) -> None:
        """``late_escape_ticks`` K > 1 stands for a busy machine: while a robot gets out of
        a moving object's way, only every K-th control tick of it runs (each one late,
        moving it as ``RobotAgent.tick_dt`` allows), as its process's ticks come late
        under load."""
        self.scenario = scenario
        self.late_escape_ticks = late_escape_ticks
        self._steps = 0
        self._waited: dict[str, float] = {}
        self.bus = MemoryBus()
        self.clock = ManualClock()
        self.keys = Keys()
        self.coord = Coordinator(self.bus, scenario, self.keys, self.clock)
        self.coord.start()
        self.data = RunData()
        b, k = self.bus, self.keys
        b.subscribe(k.all_poses, lambda _k, p: self.data.add_pose(decode(Pose, p)))
        b.subscribe(k.all_paths, lambda _k, p: self.data.add_path(decode(PathMsg, p)))
        b.subscribe(k.all_events, lambda _k, p: self.data.add_event(decode(Event, p)))
        b.subscribe(k.all_missions, lambda _k, p: self.data.add_mission(decode(Mission, p)))
        b.subscribe(k.map, lambda _k, p: self.data.add_map(decode(MapMsg, p)))
        self.agents = [
            RobotAgent(b, scenario, spec, k, self.clock, AgentOptions(seed=seed + i))
            for i, spec in enumerate(scenario.fleet())
        ]
        for a in self.agents:
            a.start()
        self.step()
        self.ids: list[str] = []
        for i, m in enumerate(scenario.mission_list()):
            reply = client.submit(b, k, m.goal, m.robot, m.priority, f"m{i}")
            if not reply.ok:
                raise ValueError(f"mission {i}: {reply.error}")
            self.ids.append(f"m{i}")

    def step(self) -> None:
        self.clock.advance(DT)
        self._steps += 1
        for a in self.agents:
            dt = self._due(a)
            if dt is not None:
                a.tick(dt)

    def _due(self, a: RobotAgent) -> float | None:
        """How far the agent's tick now moves it, or None if its tick is skipped."""
        if self.late_escape_ticks <= 1:
            return DT
        waited = self._waited.get(a.id, 0.0) + DT
        if a.escaping and self._steps % self.late_escape_ticks:
            self._waited[a.id] = waited
            return None
        self._waited[a.id] = 0.0
        return a.tick_dt(waited)

    def run(self, sim_s: float) -> dict[str, object]:
        """Step until every mission ended or ``sim_s`` simulated seconds; the summary."""
        n = 0
        while self.clock.now_s() < sim_s and not self.data.all_missions_done(self.ids):
            self.step()
            n += 1
            if n % 10 == 0:
                self.coord.tick()
        return summarize(self.scenario, self.data, self.clock.epoch_ns, self.ids)

    def close(self) -> None:
        for a in self.agents:
            a.stop()
        self.coord.stop()
