from __future__ import annotations

from pathlib import Path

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
    #: services the loop can do without: their loss is logged (and shown in the status) and the
    #: approach goes on, on hue alone for nn (the paper's detector); move one to ``upstream`` to
    #: stop the vehicle instead
    optional_upstream: list[str] = Field(default_factory=lambda: ["nn", "align"])
    #: SQLite file keeping dock occupancy, pan offsets and the attempt across restarts (None:
    #: forget everything on exit; `swarmdock up` sets one under its state directory)
    state_path: Path | None = None
    #: use the align service's fine-alignment (off: search with the coarse pan preset)
    align: bool = True
