"""One simulator step as a pure function of the world: apply the simulated hardware's commands,
advance the physics, and say which readings are due (no bus, no pacing, no threads)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from swarmdock.schemas import messages as m
from swarmdock.schemas.vehicle import DOCK_INDICES
from swarmdock.sim.world import World

_LATCH = {
    "open": m.LatchState.OPEN,
    "closing": m.LatchState.CLOSING,
    "closed": m.LatchState.CLOSED,
    "opening": m.LatchState.OPENING,
}


class Every:
    """True once per period of simulated time."""

    def __init__(self, rate_hz: float) -> None:
        self.period_s = 1.0 / rate_hz
        self.next_s = 0.0

    def due(self, t_s: float) -> bool:
        if t_s + 1e-9 >= self.next_s:
            self.next_s = max(self.next_s + self.period_s, t_s)
            return True
        return False


@dataclass
class Readings:
    """What one step has to publish (None / empty: not due this step)."""

    clock: m.ClockTick
    world: m.SimWorldState | None = None
    imu: m.ImuSample | None = None
    gps: m.GpsFix | None = None
    docks: list[m.ChargeStatus] = field(default_factory=list)
    amussels: list[m.AMusselStatus] = field(default_factory=list)
    events: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Rates:
    world_hz: float = 30.0
    imu_hz: float = 20.0
    gps_hz: float = 2.0
    dock_hz: float = 10.0
    amussel_hz: float = 1.0


class SimLoop:
    def __init__(
        self,
        world: World,
        *,
        vehicle_id: str,
        sender_id: str,
        speed: float,
        rates: Rates,
        speed_ref_timeout_s: float,
        rig: int = 0,
    ) -> None:
        self.world = world
        #: which of the world's aPads this loop is the hardware of
        self.rig = rig
        self.vehicle_id, self.sender_id, self.speed = vehicle_id, sender_id, speed
        self.speed_ref_timeout_s = speed_ref_timeout_s
        self._every = {
            "world": Every(rates.world_hz),
            "imu": Every(rates.imu_hz),
            "gps": Every(rates.gps_hz),
            "dock": Every(rates.dock_hz),
            "amussel": Every(rates.amussel_hz),
        }
        self._last_ref_s = -1e9
        #: the loop that also reports the aMussels (one report each, whichever aPad holds
        #: them) knows every aPad's vehicle id; the others leave it None
        self.vehicle_ids: list[str] | None = [vehicle_id] if rig == 0 else None
        #: the stamp of the world's time 0: 0 on the swarm clock; a wall time when the
        #: vehicle's services run on their own wall clocks (``world_epoch="wall"``)
        self.epoch_ns = 0

    @property
    def t_ns(self) -> int:
        return int(round(self.world.t_s * 1e9)) + self.epoch_ns

    def stamp(self) -> dict[str, Any]:
        return {"sender_id": self.sender_id, "capture_ns": self.t_ns, "publish_ns": self.t_ns}

    def tick(self, *, paused: bool = False) -> m.ClockTick:
        return m.ClockTick(**self.stamp(), sim_time_ns=self.t_ns, speed=self.speed, paused=paused)

    # --- commands from the simulated hardware's drivers ------------------------------------
    def velocity(self, cmd: m.VelocityCommand | None) -> None:
        """The newest speed references, or None when none came this step."""
        if cmd is not None:
            self.world.set_speed_refs(cmd.surge_mps, cmd.sway_mps, cmd.yaw_rate_radps, rig=self.rig)
            self._last_ref_s = self.world.t_s
        elif self.world.t_s - self._last_ref_s > self.speed_ref_timeout_s:
            self.world.set_speed_refs(0.0, 0.0, 0.0, rig=self.rig)  # the controller's watchdog

    def latch(self, cmd: m.LatchCommand) -> None:
        self.world.command_latch(cmd.dock_index, cmd.action == m.LatchAction.CLOSE, rig=self.rig)

    def pan(self, cmd: m.PanCommand) -> None:
        self.world.command_pan(cmd.dock_index, cmd.fine_offset_rad, rig=self.rig)

    # --- physics ---------------------------------------------------------------------------
    def step(self, dt_s: float) -> Readings:
        """Advance the world (alone on it) and say what is due."""
        self.world.step(dt_s)
        out = self.readings(events=list(self.world.events))
        self.world.events.clear()
        return out

    def readings(self, *, events: list[str] | None = None) -> Readings:
        """What this aPad's hardware has to publish now (the world already advanced: several
        loops, one per aPad, share one world stepped once)."""
        w, rig = self.world, self.rig
        out = Readings(clock=self.tick(), events=events or [])
        t, s = w.t_s, self.stamp()
        if self._every["world"].due(t):
            out.world = w.snapshot(
                apad_id=self.vehicle_id,
                sender_id=self.sender_id,
                now_ns=self.t_ns,
                rig=rig,
                epoch_ns=self.epoch_ns,
            )
        if self._every["imu"].due(t):
            out.imu = m.ImuSample.model_validate({**s, **w.imu(rig=rig)})
        if self._every["gps"].due(t):
            n, e, std = w.gps(rig=rig)
            out.gps = m.GpsFix(**s, north_m=n, east_m=e, std_m=std, rtk=w.config.rtk)
        if self._every["dock"].due(t):
            for i in DOCK_INDICES:
                latch, charging, volts, amps, mid = w.dock_reading(i, rig=rig)
                out.docks.append(
                    m.ChargeStatus(
                        **s,
                        dock_index=i,
                        latch=_LATCH[latch],
                        charging=charging,
                        coil_voltage_v=volts,
                        coil_current_a=amps,
                        amussel_id=mid,
                    )
                )
        if self._every["amussel"].due(t) and self.vehicle_ids is not None:
            for mid, body in w.amussels.items():
                held = w.holder_of(mid)
                out.amussels.append(
                    m.AMusselStatus(
                        **s,
                        amussel_id=mid,
                        mode=m.AMusselMode(body.mode),
                        battery_soc=body.soc,
                        battery_voltage_v=body.voltage_v(),
                        north_m=body.north_m,
                        east_m=body.east_m,
                        docked_to=self.vehicle_ids[held[0]] if held else None,
                        charging=bool(held and held[1].charging(w.config.dock)),
                    )
                )
        return out
