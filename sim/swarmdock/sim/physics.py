"""Physics of the simulated world: the aPad's 3-DOF hull, its thrusters and speed controllers,
aMussels drifting, bobbing and anchored, and the water they float on. Pure numpy, no Zenoh.

Frames: world is NED (north, east, down) in metres; body is x forward, y starboard; yaw is
clockwise from north. ``nu`` = [u, v, r] (surge m/s, sway m/s, yaw rate rad/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def wrap_pi(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def rot2(angle_rad: float) -> F64:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s], [s, c]])


# ---------------------------------------------------------------------------------------------
# Environment
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Environment:
    """Water and weather. Current and wind are given as the direction they flow *towards*."""

    name: str = "calm"
    current_mps: float = 0.0
    current_dir_rad: float = 0.0
    wind_mps: float = 0.0
    wind_dir_rad: float = 0.0
    wave_height_m: float = 0.02  # significant wave height (crest to trough)
    wave_period_s: float = 2.0
    sun_elevation_rad: float = 0.7  # 0: dawn, ~1.2: noon glare
    water_density: float = 1000.0

    def current_ne(self) -> F64:
        return self.current_mps * np.array(
            [math.cos(self.current_dir_rad), math.sin(self.current_dir_rad)]
        )

    def wind_ne(self) -> F64:
        return self.wind_mps * np.array([math.cos(self.wind_dir_rad), math.sin(self.wind_dir_rad)])


PRESETS: dict[str, Environment] = {
    "calm": Environment(
        "calm", current_mps=0.0, wind_mps=0.5, wave_height_m=0.02, wave_period_s=2.0
    ),
    # the lagoon: wind and chop, a drifting aMussel
    "turbulent": Environment(
        "turbulent",
        current_mps=0.06,
        current_dir_rad=0.8,
        wind_mps=6.0,
        wind_dir_rad=0.8,
        wave_height_m=0.16,
        wave_period_s=1.6,
    ),
}


class Waves:
    """A sum of a few sinusoids: heave at a point, and the hull's roll and pitch."""

    def __init__(self, env: Environment, rng: np.random.Generator) -> None:
        n = 3
        self.amps_m = env.wave_height_m / 2.0 * np.array([0.7, 0.45, 0.3])
        self.omegas = 2 * math.pi / env.wave_period_s * np.array([1.0, 1.37, 0.71])
        self.dirs = env.wind_dir_rad + rng.normal(0.0, 0.4, n)
        g = 9.81
        self.ks = self.omegas**2 / g  # deep-water dispersion
        self.phases = rng.uniform(0, 2 * math.pi, n)

    def heave_m(self, north_m: float, east_m: float, t_s: float) -> float:
        proj = north_m * np.cos(self.dirs) + east_m * np.sin(self.dirs)
        return float(np.sum(self.amps_m * np.sin(self.omegas * t_s - self.ks * proj + self.phases)))

    def slope(self, north_m: float, east_m: float, t_s: float) -> tuple[float, float]:
        """Surface slope (d heave / d north, d heave / d east) at a point."""
        proj = north_m * np.cos(self.dirs) + east_m * np.sin(self.dirs)
        d = -self.amps_m * self.ks * np.cos(self.omegas * t_s - self.ks * proj + self.phases)
        return float(np.sum(d * np.cos(self.dirs))), float(np.sum(d * np.sin(self.dirs)))


# ---------------------------------------------------------------------------------------------
# aPad hull, thrusters and low-level speed controllers
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HullParams:
    radius_m: float = 0.55
    mass_kg: float = 45.0
    inertia_z_kgm2: float = 7.0
    added_mass_uv_kg: float = 15.0  # surge and sway alike: the hull is round
    added_inertia_r_kgm2: float = 1.5
    lin_damp_uv: float = 12.0  # N per m/s
    quad_damp_uv: float = 30.0  # N per (m/s)^2
    lin_damp_r: float = 4.0  # N m per rad/s
    quad_damp_r: float = 2.0  # N m per (rad/s)^2
    wind_area_m2: float = 0.25
    thruster_radius_m: float = 0.4
    max_thrust_n: float = 25.0  # per thruster, forward and reverse alike

    def mass_matrix(self) -> F64:
        m = self.mass_kg + self.added_mass_uv_kg
        return np.diag([m, m, self.inertia_z_kgm2 + self.added_inertia_r_kgm2])


def thruster_allocation(params: HullParams) -> F64:
    """Allocation matrix B (3 x 4): tau = B @ f for the four thrusters in an X.

    Thrusters sit at 45, 135, 225, 315 deg around the hull (body frame) and push at +-45 deg,
    so any surge / sway / yaw combination is reachable.
    """
    cols = []
    for pos_deg, push_deg in ((45, -45), (135, 45), (225, -45), (315, 45)):
        p, b = math.radians(pos_deg), math.radians(push_deg)
        x, y = params.thruster_radius_m * math.cos(p), params.thruster_radius_m * math.sin(p)
        fx, fy = math.cos(b), math.sin(b)
        cols.append([fx, fy, x * fy - y * fx])
    return np.array(cols).T


def damping_force(params: HullParams, nu_rel: F64) -> F64:
    u, v, r = nu_rel
    return np.array(
        [
            params.lin_damp_uv * u + params.quad_damp_uv * u * abs(u),
            params.lin_damp_uv * v + params.quad_damp_uv * v * abs(v),
            params.lin_damp_r * r + params.quad_damp_r * r * abs(r),
        ]
    )


AIR_DENSITY = 1.2  # kg/m^3


def steady_speed_mps(params: HullParams, force_n: float) -> float:
    """Closed form, in still air and water: the surge speed where ``force_n`` balances linear
    and quadratic hydrodynamic damping plus the air drag on the superstructure."""
    a = params.quad_damp_uv + 0.5 * AIR_DENSITY * params.wind_area_m2
    b = params.lin_damp_uv
    return float((-b + math.sqrt(b * b + 4 * a * abs(force_n))) / (2 * a)) * math.copysign(
        1, force_n
    )


@dataclass
class SpeedController:
    """PI speed controllers (surge, sway, yaw rate) with damping feed-forward, then thruster
    allocation and saturation (all thrusts scaled together so the force keeps its direction)."""

    params: HullParams
    kp: F64 = field(default_factory=lambda: np.array([2.5, 2.5, 3.0]))  # 1/s
    ki: F64 = field(default_factory=lambda: np.array([0.6, 0.6, 0.8]))  # 1/s^2
    integral: F64 = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        self.B = thruster_allocation(self.params)
        self.B_pinv = np.linalg.pinv(self.B)
        self.M = self.params.mass_matrix()

    def thrusts(self, nu_ref: F64, nu: F64, dt_s: float) -> F64:
        err = nu_ref - nu
        self.integral = np.clip(self.integral + err * dt_s, -0.5, 0.5)
        tau = self.M @ (self.kp * err + self.ki * self.integral) + damping_force(
            self.params, nu_ref
        )
        f = self.B_pinv @ tau
        peak = float(np.max(np.abs(f)))
        if peak > self.params.max_thrust_n:
            f = f * (self.params.max_thrust_n / peak)
            self.integral *= 0.98  # anti wind-up while saturated
        return f


@dataclass
class APadBody:
    params: HullParams = field(default_factory=HullParams)
    north_m: float = 0.0
    east_m: float = 0.0
    yaw_rad: float = 0.0
    nu: F64 = field(default_factory=lambda: np.zeros(3))
    accel_body: F64 = field(default_factory=lambda: np.zeros(3))

    def step(self, thrusts_n: F64, env: Environment, dt_s: float, B: F64) -> None:
        """Integrate one step (semi-implicit Euler) under thrust, damping, current and wind."""
        rot = rot2(self.yaw_rad)
        current_body = rot.T @ env.current_ne()
        nu_rel = self.nu - np.array([current_body[0], current_body[1], 0.0])
        tau = B @ thrusts_n - damping_force(self.params, nu_rel)
        wind_rel_body = rot.T @ env.wind_ne() - self.nu[:2]
        speed = float(np.hypot(*wind_rel_body))
        tau[:2] += 0.5 * AIR_DENSITY * self.params.wind_area_m2 * speed * wind_rel_body
        acc: F64 = np.asarray(np.linalg.solve(self.params.mass_matrix(), tau), np.float64)
        self.accel_body = acc
        self.nu = self.nu + acc * dt_s
        d_ne = rot @ self.nu[:2]
        self.north_m += float(d_ne[0]) * dt_s
        self.east_m += float(d_ne[1]) * dt_s
        self.yaw_rad = wrap_pi(self.yaw_rad + float(self.nu[2]) * dt_s)

    def point_in_world(self, x_body_m: float, y_body_m: float) -> tuple[float, float]:
        d = rot2(self.yaw_rad) @ np.array([x_body_m, y_body_m])
        return self.north_m + float(d[0]), self.east_m + float(d[1])


# ---------------------------------------------------------------------------------------------
# aMussels
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AMusselParams:
    body_radius_m: float = 0.06
    cap_radius_m: float = 0.06
    cap_height_m: float = 0.10  # top of the cap above the water line when surfaced
    drag_rate_per_s: float = 1.5  # how fast it follows the water (first-order)
    windage_mps_per_mps: float = 0.01  # leeway from wind on the cap
    capacity_wh: float = 40.0
    surface_draw_w: float = 0.6
    dive_draw_w: float = 3.0  # buoyancy engine pumping
    charge_w: float = 15.0
    full_voltage_v: float = 12.6
    empty_voltage_v: float = 10.5


@dataclass
class AMusselBody:
    amussel_id: str
    params: AMusselParams = field(default_factory=AMusselParams)
    north_m: float = 0.0
    east_m: float = 0.0
    vel_ne: F64 = field(default_factory=lambda: np.zeros(2))
    depth_m: float = 0.0  # 0 when surfaced (cap above water), positive when sunk
    mode: str = "surface"  # surface | sink | hover | docked
    soc: float = 0.5
    anchor_ne: tuple[float, float] | None = None
    rope_m: float = 0.0
    docked_dock: int | None = None
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    heave_m: float = 0.0

    def voltage_v(self) -> float:
        p = self.params
        return p.empty_voltage_v + (p.full_voltage_v - p.empty_voltage_v) * self.soc

    def step(
        self, env: Environment, waves: Waves, t_s: float, dt_s: float, *, charging: bool
    ) -> None:
        p = self.params
        draw_w = p.surface_draw_w + (p.dive_draw_w if self.mode in ("sink", "hover") else 0.0)
        gain_w = p.charge_w if charging else 0.0
        self.soc = float(
            np.clip(self.soc + (gain_w - draw_w) * dt_s / 3600.0 / p.capacity_wh, 0.0, 1.0)
        )
        if self.mode == "docked":
            return
        target_depth = {"surface": 0.0, "hover": 1.0, "sink": 3.0}[self.mode]
        if self.soc <= 0.0:
            target_depth = 0.0  # a dead aMussel floats up (positive buoyancy)
        self.depth_m += float(np.clip(target_depth - self.depth_m, -0.1 * dt_s, 0.1 * dt_s))
        water = env.current_ne() + p.windage_mps_per_mps * env.wind_ne()
        if self.depth_m > 0.2:
            water = env.current_ne()
        self.vel_ne = self.vel_ne + (water - self.vel_ne) * min(1.0, p.drag_rate_per_s * dt_s)
        self.north_m += float(self.vel_ne[0]) * dt_s
        self.east_m += float(self.vel_ne[1]) * dt_s
        if self.anchor_ne is not None:
            self._hold_on_rope()
        self.heave_m = waves.heave_m(self.north_m, self.east_m, t_s)
        sn, se = waves.slope(self.north_m, self.east_m, t_s)
        self.pitch_rad, self.roll_rad = math.atan(sn), math.atan(se)

    def _hold_on_rope(self) -> None:
        assert self.anchor_ne is not None
        dn, de = self.north_m - self.anchor_ne[0], self.east_m - self.anchor_ne[1]
        dist = math.hypot(dn, de)
        if dist > self.rope_m > 0.0 or (self.rope_m == 0.0 and dist > 0):
            scale = self.rope_m / dist if dist > 0 else 0.0
            self.north_m, self.east_m = (
                self.anchor_ne[0] + dn * scale,
                self.anchor_ne[1] + de * scale,
            )
            radial = np.array([dn, de]) / max(dist, 1e-9)
            outward = float(self.vel_ne @ radial)
            if outward > 0:
                self.vel_ne = self.vel_ne - outward * radial
