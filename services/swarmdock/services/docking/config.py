from __future__ import annotations

from pydantic import Field

from swarmdock.runtime.settings import ServiceSettings
from swarmdock.services.docking.params import MachineParams


class DockingSettings(ServiceSettings):
    machine: MachineParams = Field(default_factory=MachineParams)
    rate_hz: float = Field(default=10.0, gt=0.0, le=100.0)
    #: services whose liveliness the docking loop needs while it moves the vehicle
    upstream: list[str] = Field(
        default_factory=lambda: ["camera", "hue", "fusion", "motion", "charger"]
    )
    #: use the align service's fine-alignment (off: search with the coarse pan preset)
    align: bool = True
