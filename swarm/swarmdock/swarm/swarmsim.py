"""The swarm-level simulator on the bus: a :class:`SwarmWorld` plus its aMussels' agents in one
process, stepped in lockstep with the real broker services (each a Zenoh session of its own).

Each step: the world advances ``step_s``; every aMussel publishes what its agent decides
(docking requests on ``zenoh.ext`` advanced publishers with history, statuses); every aPad's
stand-ins publish GPS, docking events and charge status; the clock ticks; then the simulator
asks every broker (``StepSync``) and waits until each has done its work for that time. Dock,
goto and undock commands arrive meanwhile on the docking services' keys, answered by the world.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from swarmdock.runtime.bus import Bus, Publisher
from swarmdock.runtime.errors import BusError
from swarmdock.schemas import messages as m
from swarmdock.schemas.codec import decode
from swarmdock.schemas.keys import Keys
from swarmdock.schemas.vehicle import DOCK_INDICES
from swarmdock.swarm.registry import order_key
from swarmdock.swarm.world import SwarmWorld

NS = 1_000_000_000


@dataclass
class SimStats:
    steps: int = 0
    step_timeouts: int = 0
    published_requests: set[str] = field(default_factory=set)
    request_wall_ns: dict[str, int] = field(default_factory=dict)
    request_sim_ns: dict[str, int] = field(default_factory=dict)
    #: wall ms / sim s from a request's first publication to its first claim
    request_to_claim_ms: list[float] = field(default_factory=list)
    request_to_claim_sim_s: list[float] = field(default_factory=list)
    claimed: set[str] = field(default_factory=set)
    states: dict[str, m.RequestEvent] = field(default_factory=dict)
    #: hourly samples: (sim hours, aMussels alive, below critical, mean battery)
    timeline: list[tuple[float, int, int, float]] = field(default_factory=list)


class SwarmSim:
    def __init__(
        self,
        bus: Bus,
        namespace: str,
        world: SwarmWorld,
        *,
        step_s: float = 60.0,
        start_s: float = 6 * 3600.0,
        step_timeout_s: float = 5.0,
    ) -> None:
        self.bus = bus
        self.ns = namespace
        self.keys = Keys(namespace, next(iter(world.apads)))
        self.world = world
        self.step_s = step_s
        self.t_ns = int(start_s * NS)
        self.step_timeout_s = step_timeout_s
        self.stats = SimStats()
        self._lock = threading.Lock()
        self._req_pubs: dict[str, Publisher[Any]] = {}
        self._charge_last: dict[tuple[str, int], tuple[bool, str | None]] = {}
        self._clock_pub = bus.publisher(self.keys.clock(), latest_only=False)
        self.events = bus.subscribe(
            m.RequestEvent, self.keys.request_event_all(), latest_only=False
        )
        bus.serve(f"{namespace}/apad/*/docking/command", self._on_command)

    def stamp(self, sender: str) -> dict[str, Any]:
        return {"sender_id": sender, "capture_ns": self.t_ns, "publish_ns": self.t_ns}

    # --- the docking services' stand-in -----------------------------------------------------
    def _on_command(self, payload: bytes) -> m.DockingReply:
        cmd = decode(m.DockingCommand, payload)
        apad = cmd.sender_id.split("/")[0]
        target = (
            (cmd.north_m, cmd.east_m)
            if cmd.north_m is not None and cmd.east_m is not None
            else None
        )
        with self._lock:
            ok, why = self.world.command(
                apad,
                cmd.action,
                amussel_id=cmd.amussel_id,
                dock_index=cmd.dock_index,
                target=target,
            )
        return m.DockingReply(
            **self.stamp(f"{apad}/docking"),
            ok=ok,
            code=m.ReplyCode.OK if ok else m.ReplyCode.BUSY,
            message=why,
        )

    # --- one step ---------------------------------------------------------------------------
    def tick(self) -> None:
        """Publish the clock without advancing (while the brokers start)."""
        self._clock_pub.put(
            m.ClockTick(**self.stamp("sim/swarmsim"), sim_time_ns=self.t_ns, speed=1000.0)
        )

    def step(self, brokers: int) -> None:
        with self._lock:
            events = self.world.advance(self.step_s)
            self.t_ns += int(self.step_s * NS)
        self._follow_events()
        self._publish_amussels()
        self._publish_apads(events)
        self.tick()
        sync = m.StepSync(**self.stamp("sim/swarmsim"), sim_time_ns=self.t_ns)
        try:
            done = sum(
                1
                for _ in self.bus.request_all(
                    self.keys.step_sync_all(), m.StepDone, sync, timeout_s=self.step_timeout_s
                )
            )
        except BusError:
            done = 0
        if done < brokers:
            self.stats.step_timeouts += 1
        self.stats.steps += 1
        self._follow_events()
        elapsed_s = self.stats.steps * self.step_s
        if elapsed_s % 3600.0 < self.step_s:  # once per simulated hour
            self._sample(elapsed_s / 3600.0)

    def _sample(self, hours: float) -> None:
        ms = list(self.world.amussels.values())
        crit = ms[0].params.critical_below_soc if ms else 0.1
        self.stats.timeline.append(
            (
                round(hours, 3),
                sum(1 for a in ms if a.alive),
                sum(1 for a in ms if a.soc < crit),
                round(sum(a.soc for a in ms) / max(1, len(ms)), 4),
            )
        )

    def _follow_events(self) -> None:
        for r in self.events.take():
            ev = r.message
            prev = self.stats.states.get(ev.request_id)
            if prev is None or order_key(ev) > order_key(prev):  # the table's own merge rule
                self.stats.states[ev.request_id] = ev
            if ev.state == m.RequestState.CLAIMED and ev.request_id not in self.stats.claimed:
                self.stats.claimed.add(ev.request_id)
                t_wall = self.stats.request_wall_ns.get(ev.request_id)
                t_sim = self.stats.request_sim_ns.get(ev.request_id)
                if t_wall is not None and t_sim is not None:
                    self.stats.request_to_claim_ms.append((time.monotonic_ns() - t_wall) / 1e6)
                    self.stats.request_to_claim_sim_s.append((self.t_ns - t_sim) / NS)
            if ev.state in m.TERMINAL_STATES:
                mussel = self.world.amussels.get(ev.amussel_id)
                if mussel is not None:
                    mussel.request_ended(ev.request_id)

    def _publish_amussels(self) -> None:
        for aid, mussel in self.world.amussels.items():
            rid = mussel.wants_request(self.t_ns)
            sender = f"{aid}/agent"
            if rid is not None:
                pub = self._req_pubs.get(aid)
                if pub is None:
                    pub = self.bus.publisher(
                        self.keys.docking_request(aid), latest_only=False, history=1
                    )
                    self._req_pubs[aid] = pub
                pub.put(mussel.request_message(rid, self.stamp(sender)))
                if rid not in self.stats.published_requests:
                    self.stats.published_requests.add(rid)
                    self.stats.request_wall_ns[rid] = time.monotonic_ns()
                    self.stats.request_sim_ns[rid] = self.t_ns
            if mussel.status_due(self.t_ns) or mussel.docked_to is not None:
                self.bus.put(
                    self.keys.amussel_status(aid), mussel.status_message(self.stamp(sender))
                )

    def _publish_apads(self, events: list[Any]) -> None:
        for ev in events:
            self.bus.put(
                self.keys.docking_event(vehicle_id=ev.apad_id),
                m.DockingEvent(
                    **self.stamp(f"{ev.apad_id}/docking"),
                    kind=ev.kind,
                    phase=m.DockingPhase.IDLE,
                    dock_index=ev.dock_index,
                    amussel_id=ev.amussel_id,
                    message=ev.message,
                ),
            )
        for a in self.world.apads.values():
            sender = f"{a.apad_id}/motion"
            self.bus.put(
                self.keys.gps(vehicle_id=a.apad_id),
                m.GpsFix(
                    **self.stamp(sender), north_m=a.north_m, east_m=a.east_m, std_m=0.02, rtk=True
                ),
            )
            for i in DOCK_INDICES:
                charging, v, amps, aid = self.world.coil(a.apad_id, i)
                last = self._charge_last.get((a.apad_id, i))
                if last == (charging, aid) and not charging:
                    continue
                self._charge_last[(a.apad_id, i)] = (charging, aid)
                self.bus.put(
                    self.keys.charge_status(i, vehicle_id=a.apad_id),
                    m.ChargeStatus(
                        **self.stamp(f"{a.apad_id}/charger"),
                        dock_index=i,
                        latch=m.LatchState.CLOSED if aid else m.LatchState.OPEN,
                        charging=charging,
                        coil_voltage_v=v,
                        coil_current_a=round(amps, 4),
                        amussel_id=aid,
                    ),
                )


def run(
    sim: SwarmSim,
    *,
    brokers: int,
    days: float,
    progress: Callable[[float], None] | None = None,
    on_step: Callable[[], object] | None = None,
) -> float:
    """Step ``days`` of simulated time; returns the wall seconds it took."""
    steps = int(days * 86400 / sim.step_s)
    t0 = time.monotonic()
    for k in range(steps):
        sim.step(brokers)
        if on_step is not None:
            on_step()
        if progress is not None and (k % 10 == 0 or k == steps - 1):
            progress((k + 1) / steps)
    return time.monotonic() - t0


__all__ = ["SwarmSim", "run"]
