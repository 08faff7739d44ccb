"""Parameters of the fusion core: plain pydantic, no Zenoh, no service settings."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class FilterParams(BaseModel):
    """The tracking filter of SPEC.md (equations 9-14 and the four heuristics)."""

    model_config = ConfigDict(extra="forbid")
    cycle_s: float = Field(default=0.1, gt=0.0, le=1.0)  # 10 Hz
    zeta_nn: float = Field(default=0.075, gt=0.0)  # (9)
    hue_var_slope: float = Field(default=0.5, ge=0.0)  # (10): 0.5 * (ey + 1) + 0.1
    hue_var_offset: float = Field(default=0.1, gt=0.0)
    #: white-noise acceleration spectral density of the constant-velocity model (norm^2/s^3)
    accel_noise: float = Field(default=1.0, gt=0.0)
    init_velocity_var: float = Field(default=0.5, gt=0.0)
    consecutive_calm: int = Field(default=6, ge=1)
    consecutive_turbulent: int = Field(default=3, ge=1)
    discontinuation_s: float = Field(default=3.0, gt=0.0)
    #: late (network) measurements are replayed into the past cycle they belong to, up to this
    #: far back; older ones are discarded and counted
    replay_window_s: float = Field(default=1.0, ge=0.0)
