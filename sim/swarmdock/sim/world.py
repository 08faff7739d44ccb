"""The simulated world: one aPad with its four docks, latches, coils and camera pan, and the
aMussels and debris around it. Pure Python + numpy, stepped by its owner (the sim service or a
test) at a fixed physics rate; deterministic for a given seed and command sequence.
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


class World:
    def __init__(self, config: WorldConfig) -> None:
        self.config = config
        self.rng = np.random.default_rng(config.seed)
        self.env = config.env
        self.waves = Waves(self.env, self.rng)
        self.t_s = 0.0
        self.apad = APadBody(
            config.hull, config.apad_north_m, config.apad_east_m, config.apad_yaw_rad
        )
        self.controller = SpeedController(config.hull)
        self.nu_ref = np.zeros(3)
        self.docks = [Dock(i) for i in DOCK_INDICES]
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
        self.pan_dock = 0
        self.pan_offset_rad = 0.0
        e = config.pan.preset_error_max_rad
        self.pan_preset_error = [float(x) for x in self.rng.uniform(-e, e, 4)]
        self.pan_angle_rad = self.pan_target_rad()
        self.roll_rad = self.pitch_rad = 0.0
        self.roll_rate = self.pitch_rate = 0.0
        self.events: list[str] = []

    # --- commands -------------------------------------------------------------------------
    def set_speed_refs(self, surge_mps: float, sway_mps: float, yaw_rate_radps: float) -> None:
        self.nu_ref = np.array([surge_mps, sway_mps, yaw_rate_radps], dtype=float)

    def command_latch(self, dock_index: int, close: bool) -> None:
        dock = self.docks[dock_index]
        if close and dock.latch in (LATCH_OPEN, LATCH_OPENING):
            dock.latch, dock.timer_s = LATCH_CLOSING, 0.0
        elif not close and dock.latch in (LATCH_CLOSED, LATCH_CLOSING):
            dock.latch, dock.timer_s = LATCH_OPENING, 0.0

    def command_pan(self, dock_index: int, fine_offset_rad: float = 0.0) -> None:
        self.pan_dock, self.pan_offset_rad = dock_index, fine_offset_rad

    # --- geometry -------------------------------------------------------------------------
    def pan_target_rad(self) -> float:
        return (
            dock_bearing_rad(self.pan_dock)
            + self.pan_preset_error[self.pan_dock]
            + self.pan_offset_rad
        )

    def pan_moving(self) -> bool:
        return (
            abs(wrap_pi(self.pan_target_rad() - self.pan_angle_rad)) > self.config.pan.tolerance_rad
        )

    def slot_world(self, dock_index: int) -> tuple[float, float]:
        b = self.docks[dock_index].bearing_rad
        r = self.config.dock.slot_radius_m
        return self.apad.point_in_world(r * math.cos(b), r * math.sin(b))

    def offset_in_dock(self, dock_index: int, body: AMusselBody) -> tuple[float, float, float]:
        """(radial outward, lateral, vertical) offset of an aMussel's neck from a dock's slot."""
        b = self.apad.yaw_rad + self.docks[dock_index].bearing_rad
        sn, se = self.slot_world(dock_index)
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
        f = self.controller.thrusts(self.nu_ref, self.apad.nu, dt)
        self.apad.step(f, self.env, dt, self.controller.B)
        self._step_pan(dt)
        self._step_waves_on_hull(dt)
        for body in self.amussels.values():
            dock = self.dock_of(body.amussel_id)
            body.step(
                self.env,
                self.waves,
                self.t_s,
                dt,
                charging=dock is not None and dock.charging(self.config.dock),
            )
            if dock is not None:
                self._carry(body, dock)
            else:
                self._collide(body)
        for dock in self.docks:
            self._step_dock(dock, dt)
        self.t_s += dt

    def dock_of(self, amussel_id: str) -> Dock | None:
        """The dock holding ``amussel_id``, if any."""
        for dock in self.docks:
            if dock.amussel_id == amussel_id:
                return dock
        return None

    def _step_pan(self, dt: float) -> None:
        err = wrap_pi(self.pan_target_rad() - self.pan_angle_rad)
        step = self.config.pan.speed_radps * dt
        self.pan_angle_rad = wrap_pi(self.pan_angle_rad + float(np.clip(err, -step, step)))

    def _step_waves_on_hull(self, dt: float) -> None:
        sn, se = self.waves.slope(self.apad.north_m, self.apad.east_m, self.t_s)
        c, s = math.cos(self.apad.yaw_rad), math.sin(self.apad.yaw_rad)
        gain = self.config.dock.hull_heave_gain
        pitch = gain * math.atan(sn * c + se * s)
        roll = gain * math.atan(-sn * s + se * c)
        self.roll_rate, self.pitch_rate = (roll - self.roll_rad) / dt, (pitch - self.pitch_rad) / dt
        self.roll_rad, self.pitch_rad = roll, pitch

    def _collide(self, body: AMusselBody) -> None:
        """The hull pushes floating aMussels aside (no interpenetration)."""
        if body.depth_m > 0.3:
            return
        dn, de = body.north_m - self.apad.north_m, body.east_m - self.apad.east_m
        dist = math.hypot(dn, de)
        min_dist = self.config.hull.radius_m + body.params.body_radius_m
        if 1e-9 < dist < min_dist:
            body.north_m = self.apad.north_m + dn / dist * min_dist
            body.east_m = self.apad.east_m + de / dist * min_dist

    def _carry(self, body: AMusselBody, dock: Dock) -> None:
        body.north_m, body.east_m = self.slot_world(dock.index)
        body.vel_ne = np.zeros(2)

    def _step_dock(self, dock: Dock, dt: float) -> None:
        p = self.config.dock
        dock.timer_s += dt
        if dock.latch == LATCH_CLOSING and dock.timer_s >= p.latch_close_s:
            dock.latch = LATCH_CLOSED
            self._try_capture(dock)
        elif dock.latch == LATCH_OPENING and dock.timer_s >= p.latch_open_s:
            dock.latch = LATCH_OPEN
            if dock.amussel_id is not None:
                body = self.amussels[dock.amussel_id]
                body.mode, body.anchor_ne, body.docked_dock = "surface", None, None
                body.north_m, body.east_m = self.slot_world(dock.index)
                self.events.append(f"released {dock.amussel_id} from dock {dock.index}")
            dock.amussel_id, dock.seated = None, False
        if dock.amussel_id is not None:
            dock.since_capture_s += dt

    def capture_check(self, dock_index: int, body: AMusselBody) -> tuple[bool, bool, str]:
        """(captured, seated, why): the capture rule applied to one aMussel at one dock."""
        p = self.config.dock
        if body.mode == "docked" or body.depth_m > 0.05:
            return False, False, "not at the surface"
        radial, lateral, vertical = self.offset_in_dock(dock_index, body)
        if not -0.05 <= radial <= p.funnel_depth_m:
            return False, False, f"radial offset {radial:+.3f} m outside the prongs"
        if abs(lateral) > p.lateral_tol_m:
            return False, False, f"lateral offset {lateral:+.3f} m > {p.lateral_tol_m} m"
        if abs(vertical) > p.vertical_tol_m:
            return False, False, f"vertical offset {vertical:+.3f} m > {p.vertical_tol_m} m"
        return True, abs(lateral) <= p.seat_lateral_m, "captured"

    def _try_capture(self, dock: Dock) -> None:
        best: tuple[float, AMusselBody] | None = None
        for body in self.amussels.values():
            if self.dock_of(body.amussel_id) is not None:
                continue
            sn, se = self.slot_world(dock.index)
            d = math.hypot(body.north_m - sn, body.east_m - se)
            if best is None or d < best[0]:
                best = (d, body)
        if best is None:
            return
        body = best[1]
        captured, seated, why = self.capture_check(dock.index, body)
        if captured:
            dock.amussel_id, dock.seated, dock.since_capture_s = body.amussel_id, seated, 0.0
            body.mode, body.anchor_ne, body.docked_dock = "docked", None, dock.index
            body.heave_m = 0.0
        self.events.append(f"latch {dock.index} closed: {body.amussel_id} {why}")

    # --- readings -------------------------------------------------------------------------
    def dock_reading(self, dock_index: int) -> tuple[str, bool, float, float, str | None]:
        """(latch state, charging, coil voltage V, coil current A, aMussel id)."""
        dock = self.docks[dock_index]
        p = self.config.dock
        charging = dock.charging(p)
        volts = p.coil_voltage_v if dock.latch == LATCH_CLOSED else 0.0
        amps = self.config.amussel.charge_w / p.coil_voltage_v if charging else 0.0
        return dock.latch, charging, volts, amps, dock.amussel_id if charging else None

    def imu(self) -> dict[str, float]:
        acc = self.apad.accel_body
        return {
            "roll_rad": self.roll_rad,
            "pitch_rad": self.pitch_rad,
            "yaw_rad": self.apad.yaw_rad,
            "roll_rate_radps": self.roll_rate,
            "pitch_rate_radps": self.pitch_rate,
            "yaw_rate_radps": float(self.apad.nu[2]),
            "accel_x_mps2": float(acc[0]) + 9.81 * math.sin(self.pitch_rad),
            "accel_y_mps2": float(acc[1]) - 9.81 * math.sin(self.roll_rad),
            "accel_z_mps2": -9.81 + float(self.rng.normal(0, 0.02 + self.env.wave_height_m)),
        }

    def gps(self) -> tuple[float, float, float]:
        std = 0.02 if self.config.rtk else self.config.gps_std_m
        return (
            self.apad.north_m + float(self.rng.normal(0, std)),
            self.apad.east_m + float(self.rng.normal(0, std)),
            std,
        )

    def snapshot(self, *, apad_id: str, sender_id: str, now_ns: int) -> m.SimWorldState:
        t_ns = int(round(self.t_s * 1e9))
        return m.SimWorldState(
            sender_id=sender_id,
            capture_ns=t_ns,
            publish_ns=now_ns,
            apad_id=apad_id,
            apad=m.BodyPose(
                north_m=self.apad.north_m,
                east_m=self.apad.east_m,
                yaw_rad=self.apad.yaw_rad,
                roll_rad=self.roll_rad,
                pitch_rad=self.pitch_rad,
            ),
            pan_angle_rad=self.pan_angle_rad,
            pan_moving=self.pan_moving(),
            pan_dock_index=self.pan_dock,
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
                    docked_dock=b.docked_dock if b.mode == "docked" else None,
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
