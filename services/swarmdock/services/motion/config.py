from __future__ import annotations

from typing import Literal

from pydantic import Field

from swarmdock.runtime.settings import ServiceSettings


class MotionSettings(ServiceSettings):
    driver: Literal["sim", "serial"] = "sim"
    port: str = "/dev/ttyUSB0"
    rate_hz: float = Field(default=20.0, gt=0.0, le=200.0)
    #: a velocity command older than this (on the swarm clock) is stale: zero references
    command_timeout_s: float = Field(default=0.5, gt=0.0, le=10.0)
    #: the service whose commands these are: when its liveliness token goes, zero at once
    commander: str = "docking"
    imu_rate_hz: float = Field(default=20.0, gt=0.0, le=200.0)
    #: calm / turbulent from the IMU's wave motion (RMS roll + pitch rate, with hysteresis)
    condition_window_s: float = Field(default=10.0, gt=0.0)
    condition_high_radps: float = Field(default=0.06, gt=0.0)
    condition_low_radps: float = Field(default=0.035, gt=0.0)
    condition_period_s: float = Field(default=1.0, gt=0.0, le=60.0)
