"""Visual-servoing guidance laws (SPEC equations 1-4) and the regulator parameter sets."""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field

from swarmdock.schemas.vehicle import dock_bearing_rad


class RegulatorParams(BaseModel):
    """One row set of the paper's Table 1."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    k1_mps: float = Field(gt=0.0, le=2.0)
    k2_radps: float = Field(gt=0.0, le=3.0)
    sigma: float = Field(gt=0.0)
    a: float = Field(gt=0.0)
    r_search_radps: float = Field(gt=0.0, le=3.0)
    consecutive_frames: int = Field(ge=1)


CALM = RegulatorParams(
    k1_mps=0.25, k2_radps=0.35, sigma=0.245, a=1.0, r_search_radps=0.3, consecutive_frames=6
)
TURBULENT = RegulatorParams(
    k1_mps=0.3, k2_radps=0.4, sigma=0.35, a=1.0, r_search_radps=0.4, consecutive_frames=3
)


def surge_ref_mps(ex_norm: float, p: RegulatorParams) -> float:
    """(1): u_ref = k1 exp(-ex^2 / (2 sigma^2)): faster when the target is centred."""
    return p.k1_mps * math.exp(-(ex_norm**2) / (2.0 * p.sigma**2))


def yaw_rate_ref_radps(ex_norm: float, p: RegulatorParams) -> float:
    """(2): r_ref = k2 tanh(a ex): turn to keep the target centred."""
    return p.k2_radps * math.tanh(p.a * ex_norm)


def dock_velocity(u_ref_mps: float, dock_index: int) -> tuple[float, float]:
    """(3, 4): [u_x, u_y] = R(alpha) [u_ref, 0] with alpha = i pi/2 (body x fwd, y starboard)."""
    alpha = dock_bearing_rad(dock_index)
    ux, uy = math.cos(alpha) * u_ref_mps, math.sin(alpha) * u_ref_mps
    return (0.0 if abs(ux) < 1e-12 else ux), (0.0 if abs(uy) < 1e-12 else uy)
