from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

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
    #: what the world's time 0 is stamped as. "zero": the swarm clock's 0, the vehicle's
    #: services follow the clock's ticks (``--clock sim``). "wall": the wall time the world
    #: starts at, so the services run on their own wall clocks (``--clock wall``, as on a real
    #: aPad) and receive no ticks; real time only (speed 1, not stepped, not in lockstep)
    world_epoch: Literal["zero", "wall"] = "zero"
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

    @model_validator(mode="after")
    def _wall_epoch_is_real_time(self) -> SimSettings:
        if self.world_epoch == "wall" and (self.speed != 1.0 or self.stepped or self.sim_lockstep):
            raise ValueError(
                "world_epoch='wall' runs the world on the wall clock: it needs speed=1 and "
                "neither stepped nor sim_lockstep"
            )
        return self
