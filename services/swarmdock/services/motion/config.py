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
    imu_rate_hz: float = Field(default=20.0, gt=0.0, le=200.0)
