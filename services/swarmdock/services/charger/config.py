from __future__ import annotations

from typing import Literal

from pydantic import Field

from swarmdock.runtime.settings import ServiceSettings


class ChargerSettings(ServiceSettings):
    driver: Literal["sim", "serial"] = "sim"
    port: str = "/dev/ttyUSB2"
    rate_hz: float = Field(default=10.0, gt=0.0, le=100.0)
