from __future__ import annotations

from typing import Any

from pydantic import Field, field_validator

from swarmdock.runtime.settings import ServiceSettings
from swarmdock.schemas.keys import check_id


class SimSettings(ServiceSettings):
    scenario: str = (
        "demo"  # demo | lake | lagoon | trial | ahead | swarm (sim/swarmdock/sim/scenarios.py)
    )
    #: the vehicle ids of the scenario's aPads, in its order (empty: this vehicle alone); each
    #: aPad's hardware goes under its own id, so several vehicles share one water
    vehicles: list[str] = Field(default_factory=list, max_length=16)
    scenario_args: dict[str, Any] = Field(default_factory=dict)
    seed: int = Field(default=0, ge=0)
    #: simulated seconds per wall second (1 = real time); the whole system follows it
    speed: float = Field(default=1.0, gt=0.0, le=100.0)
    physics_dt_s: float = Field(default=0.02, gt=0.0, le=0.1)
    world_rate_hz: float = Field(default=30.0, gt=0.0, le=200.0)
    imu_rate_hz: float = Field(default=20.0, gt=0.0, le=200.0)
    gps_rate_hz: float = Field(default=2.0, gt=0.0, le=50.0)
    dock_rate_hz: float = Field(default=10.0, gt=0.0, le=100.0)
    amussel_rate_hz: float = Field(default=1.0, gt=0.0, le=20.0)
    #: the speed controller's own watchdog: no reference for this long -> zero references
    speed_ref_timeout_s: float = Field(default=0.5, gt=0.0)
    #: stepped mode: the world (and the clock) advance only when asked on <ns>/sim/<v>/step
    stepped: bool = False
    #: stop after this much simulated time (0: run until stopped)
    duration_s: float = Field(default=0.0, ge=0.0)
    #: lockstep (``sim_lockstep``): the services the world waits for at each step (those of
    #: them alive; the wiring's services in the loop)
    lockstep_services: list[str] = Field(default_factory=list, max_length=64)
    #: wall seconds the world waits at one step before it goes on without a service (said and
    #: counted: that run is then not reproducible); the first step waits for start-up
    lockstep_timeout_s: float = Field(default=10.0, gt=0.0, le=600.0)
    lockstep_start_timeout_s: float = Field(default=90.0, gt=0.0, le=3600.0)
    #: the longest the world runs between two waits, in simulated seconds
    lockstep_max_step_s: float = Field(default=0.1, gt=0.0, le=1.0)

    @field_validator("vehicles", "lockstep_services")
    @classmethod
    def _ids(cls, value: list[str]) -> list[str]:
        return [check_id(v) for v in value]
