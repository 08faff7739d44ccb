"""The simulated world: one or more aPads (each with its four docks, latches, coils and camera
pan) on one water, and the aMussels and debris they share. Pure Python + numpy, stepped by its
owner (the sim service or a test) at a fixed physics rate; deterministic for a given seed and
command sequence.

Every command and reading takes ``rig``, the aPad's index (0: the first, the only one in the
single-aPad scenarios), so the sim service can give each aPad's services their own hardware.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarmdock.schemas import messages as m
from swarmdock.schemas.vehicle import DOCK_INDICES, dock_bearing_rad
from swarmdock.sim.physics import (
    PRESETS,
    AMusselBody,
    AMusselParams,
    APadBody,
    Environment,
    HullParams,
    SpeedController,
    Waves,
    wrap_pi,
)

LATCH_OPEN, LATCH_CLOSING, LATCH_CLOSED, LATCH_OPENING = "open", "closing", "closed", "opening"


@dataclass(frozen=True)
class DockParams:
    """Dock geometry and the capture rule (SPEC: +-180 mm horizontally, 50 mm vertically)."""

    slot_radius_m: float = 0.61  # where the aMussel's neck sits when seated (hull + body radius)
    lateral_tol_m: float = 0.18  # final prongs
    vertical_tol_m: float = 0.05
    funnel_depth_m: float = 0.22  # how far outside the slot the prongs still funnel it in
    seat_lateral_m: float = 0.15  # inside this the coils couple; outside: captured, no charge
    latch_close_s: float = 0.6
    latch_open_s: float = 0.6
    coil_delay_s: float = 1.5
    coil_voltage_v: float = 24.0
    hull_heave_gain: float = 0.5  # the big hull heaves less than the small aMussel


@dataclass(frozen=True)
class PanParams:
    speed_radps: float = 1.2
    tolerance_rad: float = 0.003
    #: mechanical error of the 4 presets (what fine alignment corrects), drawn per world
    preset_error_max_rad: float = 0.06


@dataclass
class Dock:
    index: int
    latch: str = LATCH_OPEN
    timer_s: float = 0.0
    amussel_id: str | None = None
    seated: bool = False
    since_capture_s: float = 0.0

    @property
    def bearing_rad(self) -> float:
        return dock_bearing_rad(self.index)

    def charging(self, params: DockParams) -> bool:
        return (
            self.latch == LATCH_CLOSED
            and self.amussel_id is not None
            and self.seated
            and self.since_capture_s >= params.coil_delay_s
        )


@dataclass
class AMusselSpec:
    amussel_id: str
    north_m: float
    east_m: float
    soc: float = 0.4
    mode: str = "surface"
    rope_m: float | None = None  # anchored on a rope of this length at its start point


@dataclass
class DistractorSpec:
    kind: str  # debris | lily_pad
    north_m: float
    east_m: float
    radius_m: float
    hue_deg: float


@dataclass
class APadSpec:
    """A further aPad on the same water (the first one is WorldConfig.apad_*)."""

    north_m: float
    east_m: float
    yaw_rad: float = 0.0


@dataclass
class WorldConfig:
    env: Environment = field(default_factory=lambda: PRESETS["calm"])
    apad_north_m: float = 0.0
    apad_east_m: float = 0.0
    apad_yaw_rad: float = 0.0
    amussels: list[AMusselSpec] = field(default_factory=list)
    distractors: list[DistractorSpec] = field(default_factory=list)
    seed: int = 0
    physics_dt_s: float = 0.02
    gps_std_m: float = 1.5
    rtk: bool = True
    hull: HullParams = field(default_factory=HullParams)
    dock: DockParams = field(default_factory=DockParams)
    pan: PanParams = field(default_factory=PanParams)
    amussel: AMusselParams = field(default_factory=AMusselParams)
    #: the other aPads sharing this water (several aPads racing for the same aMussels)
    more_apads: list[APadSpec] = field(default_factory=list)


@dataclass
class APadRig:
    """One aPad's moving parts: hull, speed controller, docks, camera pan, wave attitude."""

    body: APadBody
    controller: SpeedController
    pan_preset_error: list[float]
    nu_ref: np.ndarray = field(default_factory=lambda: np.zeros(3))
    docks: list[Dock] = field(default_factory=lambda: [Dock(i) for i in DOCK_INDICES])
    pan_dock: int = 0
    pan_offset_rad: float = 0.0
    pan_angle_rad: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    roll_rate: float = 0.0
    pitch_rate: float = 0.0

    def pan_target_rad(self) -> float:
        return (
            dock_bearing_rad(self.pan_dock)
            + self.pan_preset_error[self.pan_dock]
            + self.pan_offset_rad
        )


class World:
    def __init__(self, config: WorldConfig) -> None:
        self.config = config
        self.rng = np.random.default_rng(config.seed)
        self.env = config.env
        self.waves = Waves(self.env, self.rng)
        self.t_s = 0.0
        poses = [
            APadSpec(config.apad_north_m, config.apad_east_m, config.apad_yaw_rad),
            *config.more_apads,
        ]
        e = config.pan.preset_error_max_rad
        self.rigs: list[APadRig] = []
        for pose in poses:
            rig = APadRig(
                APadBody(config.hull, pose.north_m, pose.east_m, pose.yaw_rad),
                SpeedController(config.hull),
                # mechanical error of each aPad's pan presets, drawn per world
                [float(x) for x in self.rng.uniform(-e, e, 4)],
            )
            rig.pan_angle_rad = rig.pan_target_rad()
            self.rigs.append(rig)
        self.amussels = {
            s.amussel_id: AMusselBody(
                s.amussel_id,
                config.amussel,
                s.north_m,
                s.east_m,
                soc=s.soc,
                mode=s.mode,
                anchor_ne=(s.north_m, s.east_m) if s.rope_m is not None else None,
                rope_m=s.rope_m or 0.0,
            )
            for s in config.amussels
        }
        self.distractors = list(config.distractors)
        self.events: list[str] = []

    # the first aPad, for the single-aPad scenarios and their tests
    @property
    def apad(self) -> APadBody:
        return self.rigs[0].body

    @property
    def docks(self) -> list[Dock]:
        return self.rigs[0].docks

    @property
    def nu_ref(self) -> np.ndarray:
        return self.rigs[0].nu_ref

    # --- commands -------------------------------------------------------------------------
    def set_speed_refs(
        self, surge_mps: float, sway_mps: float, yaw_rate_radps: float, *, rig: int = 0
    ) -> None:
        self.rigs[rig].nu_ref = np.array([surge_mps, sway_mps, yaw_rate_radps], dtype=float)

    def command_latch(self, dock_index: int, close: bool, *, rig: int = 0) -> None:
        dock = self.rigs[rig].docks[dock_index]
        if close and dock.latch in (LATCH_OPEN, LATCH_OPENING):
            dock.latch, dock.timer_s = LATCH_CLOSING, 0.0
        elif not close and dock.latch in (LATCH_CLOSED, LATCH_CLOSING):
            dock.latch, dock.timer_s = LATCH_OPENING, 0.0

    def command_pan(self, dock_index: int, fine_offset_rad: float = 0.0, *, rig: int = 0) -> None:
        r = self.rigs[rig]
        r.pan_dock, r.pan_offset_rad = dock_index, fine_offset_rad

    # --- geometry -------------------------------------------------------------------------
    def pan_moving(self, *, rig: int = 0) -> bool:
        r = self.rigs[rig]
        return abs(wrap_pi(r.pan_target_rad() - r.pan_angle_rad)) > self.config.pan.tolerance_rad

    def slot_world(self, dock_index: int, *, rig: int = 0) -> tuple[float, float]:
        r = self.rigs[rig]
        b = r.docks[dock_index].bearing_rad
        radius = self.config.dock.slot_radius_m
        return r.body.point_in_world(radius * math.cos(b), radius * math.sin(b))

    def offset_in_dock(
        self, dock_index: int, body: AMusselBody, *, rig: int = 0
    ) -> tuple[float, float, float]:
        """(radial outward, lateral, vertical) offset of an aMussel's neck from a dock's slot."""
        r = self.rigs[rig]
        b = r.body.yaw_rad + r.docks[dock_index].bearing_rad
        sn, se = self.slot_world(dock_index, rig=rig)
        dn, de = body.north_m - sn, body.east_m - se
        radial = dn * math.cos(b) + de * math.sin(b)
        lateral = -dn * math.sin(b) + de * math.cos(b)
        vertical = body.heave_m - self.config.dock.hull_heave_gain * self.waves.heave_m(
            sn, se, self.t_s
        )
        return radial, lateral, vertical

    # --- stepping -------------------------------------------------------------------------
    def step(self, dt_s: float | None = None) -> None:
        dt = dt_s or self.config.physics_dt_s
        for r in self.rigs:
            f = r.controller.thrusts(r.nu_ref, r.body.nu, dt)
            r.body.step(f, self.env, dt, r.controller.B)
            self._step_pan(r, dt)
            self._step_waves_on_hull(r, dt)
        for body in self.amussels.values():
            held = self.holder_of(body.amussel_id)
            body.step(
                self.env,
                self.waves,
                self.t_s,
                dt,
                charging=held is not None and held[1].charging(self.config.dock),
            )
            if held is not None:
                body.north_m, body.east_m = self.slot_world(held[1].index, rig=held[0])
                body.vel_ne = np.zeros(2)
            else:
                for r in self.rigs:
                    self._collide(r.body, body)
        for i, r in enumerate(self.rigs):
            for dock in r.docks:
                self._step_dock(i, dock, dt)
        self.t_s += dt

    def holder_of(self, amussel_id: str) -> tuple[int, Dock] | None:
        """(aPad index, dock) holding ``amussel_id``, if any aPad does."""
        for i, r in enumerate(self.rigs):
            for dock in r.docks:
                if dock.amussel_id == amussel_id:
                    return i, dock
        return None

    def dock_of(self, amussel_id: str, *, rig: int = 0) -> Dock | None:
        """The dock of aPad ``rig`` holding ``amussel_id``, if any."""
        held = self.holder_of(amussel_id)
        return held[1] if held is not None and held[0] == rig else None

    def _step_pan(self, r: APadRig, dt: float) -> None:
        err = wrap_pi(r.pan_target_rad() - r.pan_angle_rad)
        step = self.config.pan.speed_radps * dt
        r.pan_angle_rad = wrap_pi(r.pan_angle_rad + float(np.clip(err, -step, step)))

    def _step_waves_on_hull(self, r: APadRig, dt: float) -> None:
        sn, se = self.waves.slope(r.body.north_m, r.body.east_m, self.t_s)
        c, s = math.cos(r.body.yaw_rad), math.sin(r.body.yaw_rad)
        gain = self.config.dock.hull_heave_gain
        pitch = gain * math.atan(sn * c + se * s)
        roll = gain * math.atan(-sn * s + se * c)
        r.roll_rate, r.pitch_rate = (roll - r.roll_rad) / dt, (pitch - r.pitch_rad) / dt
        r.roll_rad, r.pitch_rad = roll, pitch

    def _collide(self, hull: APadBody, body: AMusselBody) -> None:
        """The hull pushes floating aMussels aside (no interpenetration)."""
        if body.depth_m > 0.3:
            return
        dn, de = body.north_m - hull.north_m, body.east_m - hull.east_m
        dist = math.hypot(dn, de)
        min_dist = self.config.hull.radius_m + body.params.body_radius_m
        if 1e-9 < dist < min_dist:
            body.north_m = hull.north_m + dn / dist * min_dist
            body.east_m = hull.east_m + de / dist * min_dist

    def _step_dock(self, rig: int, dock: Dock, dt: float) -> None:
        p = self.config.dock
        dock.timer_s += dt
        if dock.latch == LATCH_CLOSING and dock.timer_s >= p.latch_close_s:
            dock.latch = LATCH_CLOSED
            self._try_capture(rig, dock)
        elif dock.latch == LATCH_OPENING and dock.timer_s >= p.latch_open_s:
            dock.latch = LATCH_OPEN
            if dock.amussel_id is not None:
                body = self.amussels[dock.amussel_id]
                body.mode, body.anchor_ne, body.docked_dock = "surface", None, None
                body.north_m, body.east_m = self.slot_world(dock.index, rig=rig)
                self.events.append(
                    self._on(rig, f"released {dock.amussel_id} from dock {dock.index}")
                )
            dock.amussel_id, dock.seated = None, False
        if dock.amussel_id is not None:
            dock.since_capture_s += dt

    def _on(self, rig: int, event: str) -> str:
        return event if len(self.rigs) == 1 else f"aPad {rig}: {event}"

    def capture_check(
        self, dock_index: int, body: AMusselBody, *, rig: int = 0
    ) -> tuple[bool, bool, str]:
        """(captured, seated, why): the capture rule applied to one aMussel at one dock."""
        p = self.config.dock
        if body.mode == "docked" or body.depth_m > 0.05:
            return False, False, "not at the surface"
        radial, lateral, vertical = self.offset_in_dock(dock_index, body, rig=rig)
        if not -0.05 <= radial <= p.funnel_depth_m:
            return False, False, f"radial offset {radial:+.3f} m outside the prongs"
        if abs(lateral) > p.lateral_tol_m:
            return False, False, f"lateral offset {lateral:+.3f} m > {p.lateral_tol_m} m"
        if abs(vertical) > p.vertical_tol_m:
            return False, False, f"vertical offset {vertical:+.3f} m > {p.vertical_tol_m} m"
        return True, abs(lateral) <= p.seat_lateral_m, "captured"

    def _try_capture(self, rig: int, dock: Dock) -> None:
        best: tuple[float, AMusselBody] | None = None
        sn, se = self.slot_world(dock.index, rig=rig)
        for body in self.amussels.values():
            if self.holder_of(body.amussel_id) is not None:
                continue
            d = math.hypot(body.north_m - sn, body.east_m - se)
            if best is None or d < best[0]:
                best = (d, body)
        if best is None:
            return
        body = best[1]
        captured, seated, why = self.capture_check(dock.index, body, rig=rig)
        if captured:
            dock.amussel_id, dock.seated, dock.since_capture_s = body.amussel_id, seated, 0.0
            body.mode, body.anchor_ne, body.docked_dock = "docked", None, dock.index
            body.heave_m = 0.0
        self.events.append(self._on(rig, f"latch {dock.index} closed: {body.amussel_id} {why}"))

    # --- readings -------------------------------------------------------------------------
    def dock_reading(
        self, dock_index: int, *, rig: int = 0
    ) -> tuple[str, bool, float, float, str | None]:
        """(latch state, charging, coil voltage V, coil current A, aMussel id)."""
        dock = self.rigs[rig].docks[dock_index]
        p = self.config.dock
        charging = dock.charging(p)
        volts = p.coil_voltage_v if dock.latch == LATCH_CLOSED else 0.0
        amps = self.config.amussel.charge_w / p.coil_voltage_v if charging else 0.0
        return dock.latch, charging, volts, amps, dock.amussel_id if charging else None

    def imu(self, *, rig: int = 0) -> dict[str, float]:
        r = self.rigs[rig]
        acc = r.body.accel_body
        return {
            "roll_rad": r.roll_rad,
            "pitch_rad": r.pitch_rad,
            "yaw_rad": r.body.yaw_rad,
            "roll_rate_radps": r.roll_rate,
            "pitch_rate_radps": r.pitch_rate,
            "yaw_rate_radps": float(r.body.nu[2]),
            "accel_x_mps2": float(acc[0]) + 9.81 * math.sin(r.pitch_rad),
            "accel_y_mps2": float(acc[1]) - 9.81 * math.sin(r.roll_rad),
            "accel_z_mps2": -9.81 + float(self.rng.normal(0, 0.02 + self.env.wave_height_m)),
        }

    def gps(self, *, rig: int = 0) -> tuple[float, float, float]:
        body = self.rigs[rig].body
        std = 0.02 if self.config.rtk else self.config.gps_std_m
        return (
            body.north_m + float(self.rng.normal(0, std)),
            body.east_m + float(self.rng.normal(0, std)),
            std,
        )

    def snapshot(
        self, *, apad_id: str, sender_id: str, now_ns: int, rig: int = 0, epoch_ns: int = 0
    ) -> m.SimWorldState:
        """What aPad ``rig``'s camera sees: its own pose and pan, every aMussel (one docked at
        another aPad is reported docked with no dock of this one, so it is not drawn here).
        ``epoch_ns``: the stamp of the world's time 0 (0, or a wall time: see SimLoop)."""
        r = self.rigs[rig]
        t_ns = int(round(self.t_s * 1e9)) + epoch_ns
        return m.SimWorldState(
            sender_id=sender_id,
            capture_ns=t_ns,
            publish_ns=now_ns,
            apad_id=apad_id,
            apad=m.BodyPose(
                north_m=r.body.north_m,
                east_m=r.body.east_m,
                yaw_rad=r.body.yaw_rad,
                roll_rad=r.roll_rad,
                pitch_rad=r.pitch_rad,
            ),
            pan_angle_rad=r.pan_angle_rad,
            pan_moving=self.pan_moving(rig=rig),
            pan_dock_index=r.pan_dock,
            amussels=[
                m.SimAMussel(
                    amussel_id=b.amussel_id,
                    pose=m.BodyPose(
                        north_m=b.north_m,
                        east_m=b.east_m,
                        down_m=b.depth_m - b.heave_m,
                        roll_rad=b.roll_rad,
                        pitch_rad=b.pitch_rad,
                    ),
                    mode=m.AMusselMode(b.mode),
                    docked_dock=b.docked_dock
                    if b.mode == "docked" and self.dock_of(b.amussel_id, rig=rig) is not None
                    else None,
                    battery_soc=b.soc,
                )
                for b in self.amussels.values()
            ],
            distractors=[
                m.SimDistractor(
                    kind=d.kind,  # type: ignore[arg-type]
                    north_m=d.north_m,
                    east_m=d.east_m,
                    radius_m=d.radius_m,
                    hue_deg=d.hue_deg,
                )
                for d in self.distractors
            ],
            wave_height_m=self.env.wave_height_m,
            wave_period_s=self.env.wave_period_s,
            sun_elevation_rad=self.env.sun_elevation_rad,
            seed=self.config.seed,
            sim_time_ns=t_ns,
        )
