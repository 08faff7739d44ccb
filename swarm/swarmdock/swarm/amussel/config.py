from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from swarmdock.runtime.settings import ServiceSettings
from swarmdock.schemas.keys import check_id


class AMusselSettings(ServiceSettings):
    #: the aMussels this process hosts (each publishes under its own id)
    amussels: list[str] = Field(default_factory=lambda: ["amussel1"], min_length=1, max_length=2000)
    seed: int = 0
    #: where each aMussel's battery, position and dock come from: its own energy model
    #: ("model", the swarm-level runs), or the full-stack simulator's readings of it ("sim":
    #: the world simulates the body and reports its status; the agent asks and uploads)
    source: Literal["model", "sim"] = "model"
    #: initial battery (state of charge) range and the square area they float in (m)
    soc_min: float = Field(default=0.2, ge=0.0, le=1.0)
    soc_max: float = Field(default=1.0, ge=0.0, le=1.0)
    area_m: float = Field(default=200.0, gt=0.0, le=1e5)
    rate_hz: float = Field(default=1.0, gt=0.0, le=50.0)
    request_below_soc: float = Field(default=0.35, ge=0.0, le=1.0)
    #: upload this many bytes of logged data once docked (0: what the model logged)
    upload_bytes: int = Field(default=0, ge=0, le=1 << 30)
    #: upload to this aPad at once, docked or not (tests, and a manual data pull)
    upload_to: str | None = None
    chunk_bytes: int = Field(default=256 * 1024, gt=0, le=1_000_000)
    retry_s: float = Field(default=2.0, gt=0.0, le=600.0)

    @field_validator("amussels")
    @classmethod
    def _ids(cls, value: list[str]) -> list[str]:
        return [check_id(v, "aMussel id") for v in value]
