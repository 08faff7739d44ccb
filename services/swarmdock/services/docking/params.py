"""Parameters of the docking core: plain pydantic, no Zenoh, no service settings."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from swarmdock.services.docking.guidance import CALM, TURBULENT, RegulatorParams


class MachineParams(BaseModel):
    """Every parameter of the docking state machine."""

    model_config = ConfigDict(extra="forbid")
    calm: RegulatorParams = CALM
    turbulent: RegulatorParams = TURBULENT
    #: "auto": switch from the IMU's wave motion; or force one set
    condition: Literal["auto", "calm", "turbulent"] = "auto"
    height_threshold_ey: float = Field(default=-0.5, ge=-1.0, le=1.0)
    lost_after_s: float = Field(default=1.0, gt=0.0)  # 10 frames at 10 Hz
    search_timeout_s: float = Field(default=180.0, gt=0.0)
    approach_timeout_s: float = Field(default=180.0, gt=0.0)
    #: keep closing in with the guidance laws until the latch reports closed, at most this long
    grasp_push_s: float = Field(default=1.5, ge=0.0)
    grasp_timeout_s: float = Field(default=6.0, gt=0.0)  # latch closed -> charging must rise
    backoff_s: float = Field(default=4.0, ge=0.0)
    backoff_surge_mps: float = Field(default=0.2, gt=0.0)
    max_retries: int = Field(default=3, ge=0)
    undock_s: float = Field(default=10.0, ge=0.0)
    undock_surge_mps: float = Field(default=0.25, gt=0.0)
    pan_timeout_s: float = Field(default=8.0, gt=0.0)
    align_tolerance_rad: float = Field(default=0.006, gt=0.0)
    align_max_iterations: int = Field(default=4, ge=0)
    #: inputs older than these send the aPad to a safe stop (zero references)
    track_max_age_s: float = Field(default=0.5, gt=0.0)
    charge_max_age_s: float = Field(default=1.0, gt=0.0)
    pan_max_age_s: float = Field(default=1.0, gt=0.0)
    resume_after_s: float = Field(default=1.0, ge=0.0)
    #: go to a point (GPS + IMU heading)
    goto_speed_mps: float = Field(default=0.4, gt=0.0, le=2.0)
    goto_sigma_rad: float = Field(default=0.5, gt=0.0)
    goto_slow_radius_m: float = Field(default=2.0, gt=0.0)
    goto_timeout_s: float = Field(default=600.0, gt=0.0)
    gps_max_age_s: float = Field(default=2.0, gt=0.0)
    imu_max_age_s: float = Field(default=0.5, gt=0.0)
    #: the aMussel asked for, told apart from the others by the position it reports: a target
    #: the search finds further than this from the bearing that position gives (plus the
    #: angle its and the aPad's GPS errors subtend there) is another aMussel or a buoy, and the
    #: search goes on. 0 turns the check off; it is skipped without a fresh position, a GPS fix
    #: and a heading, and nearer than ``target_check_min_m``
    target_bearing_gate_rad: float = Field(default=0.35, ge=0.0, le=3.2)
    #: the error of an aMussel's own reported position (1 sigma, m): its GPS, and its drift
    #: since the report
    target_position_std_m: float = Field(default=1.5, ge=0.0)
    target_position_max_age_s: float = Field(default=10.0, gt=0.0)
    target_check_min_m: float = Field(default=1.5, ge=0.0)
    #: the camera's focal length and the world-upright image's width (px): ex to a bearing
    focal_px: float = Field(default=525.0, gt=0.0)
    up_width_px: float = Field(default=480.0, gt=0.0)
