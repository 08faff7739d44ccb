from __future__ import annotations

from typing import Literal

from pydantic import Field

from swarmdock.runtime.settings import ServiceSettings
from swarmdock.schemas.messages import BoxNorm
from swarmdock.services.fusion.params import FilterParams


class FusionSettings(ServiceSettings):
    filter: FilterParams = Field(default_factory=FilterParams)
    #: calm / turbulent N: "auto" follows the water condition the motion service publishes
    condition: Literal["auto", "calm", "turbulent"] = "auto"
    #: undo the camera's wave pitch (from the IMU, at each frame's capture time) before fusing
    pitch_compensation: bool = True
    focal_px: float = Field(default=525.0, gt=0.0)
    up_height_px: float = Field(default=640.0, gt=0.0)
    #: run a cycle without a hue detection once the next one is overdue: the camera's observed
    #: frame period + the detector's observed latency + this grace, at most ``cycle_max_wait_s``
    cycle_grace_s: float = Field(default=0.05, ge=0.0)
    cycle_max_wait_s: float = Field(default=1.0, gt=0.0, le=10.0)
    #: the vehicle's own structure in the upright image (normalised boxes, e.g. the dock prongs
    #: a real mast sees): detections centred there are dropped before fusing; measure them once
    #: on the vehicle (an empty lake, the detectors' boxes) and put them in its config file
    self_mask: list[BoxNorm] = Field(default_factory=list, max_length=32)
