from __future__ import annotations

import math
from typing import Literal

from pydantic import Field

from swarmdock.runtime.settings import ServiceSettings
from swarmdock.schemas.messages import BoxNorm
from swarmdock.services.fusion.cycle import FusionCycler
from swarmdock.services.fusion.filter import CameraGeometry, TrackingFilter
from swarmdock.services.fusion.params import FilterParams


class FusionSettings(ServiceSettings):
    filter: FilterParams = Field(default_factory=FilterParams)
    #: calm / turbulent N: "auto" follows the water condition the motion service publishes
    condition: Literal["auto", "calm", "turbulent"] = "auto"
    #: undo the camera's wave pitch (from the IMU, at each frame's capture time) before fusing
    pitch_compensation: bool = True
    #: and its roll (the image turned about its centre), so the track is in the frame of the
    #: camera at its mount's tilt: a cap's image wanders sideways with the roll, which the
    #: track would otherwise follow as motion. The IMU's signs are the twin's: pitch positive
    #: tilts the camera looking ahead down, roll positive turns the image clockwise (NED's are
    #: both the other way; README, "From the simulator to the real aPad")
    roll_compensation: bool = True
    #: the camera in the upright image (the twin's defaults: 525 px, 480 x 640 upright); a
    #: real aPad's come from its calibration, in its vehicle file
    focal_px: float = Field(default=525.0, gt=0.0)
    up_width_px: float = Field(default=480.0, gt=0.0)
    up_height_px: float = Field(default=640.0, gt=0.0)
    #: the mast's downward tilt (rad); the yaw compensation turns rays about the vertical
    camera_tilt_rad: float = Field(default=math.radians(15.0), ge=-1.2, le=1.2)
    #: move each cycle's prediction by the aPad's own turn since the cycle before (the IMU's
    #: yaw rate, integrated between the frames' capture times)
    yaw_compensation: bool = True
    #: IMU samples turning faster than this are a glitch, not the hull (the aPad turns at
    #: ~0.4 rad/s when docking, the recorded approaches at up to ~1.7): left out and counted
    max_yaw_rate_radps: float = Field(default=3.0, gt=0.0, le=50.0)
    #: run a cycle without a hue detection once the next one is overdue: the camera's observed
    #: frame period + the detector's observed latency + this grace, at most ``cycle_max_wait_s``
    cycle_grace_s: float = Field(default=0.05, ge=0.0)
    cycle_max_wait_s: float = Field(default=1.0, gt=0.0, le=10.0)
    #: the vehicle's own structure in the upright image (normalised boxes, e.g. the dock prongs
    #: a real mast sees): detections centred there are dropped before fusing; measure them once
    #: on the vehicle (an empty lake, the detectors' boxes) and put them in its config file
    self_mask: list[BoxNorm] = Field(default_factory=list, max_length=32)

    def geometry(self) -> CameraGeometry:
        return CameraGeometry(
            self.focal_px, self.up_width_px, self.up_height_px, self.camera_tilt_rad
        )


def make_cycler(settings: FusionSettings) -> FusionCycler:
    """The filter and its cycling as the service runs them (``swarmdock replay`` runs the same)."""
    filt = TrackingFilter(
        settings.filter, turbulent=settings.condition == "turbulent", geometry=settings.geometry()
    )
    return FusionCycler(
        filt,
        grace_s=settings.cycle_grace_s,
        max_wait_s=settings.cycle_max_wait_s,
        pitch_compensation=settings.pitch_compensation,
        focal_px=settings.focal_px,
        up_height_px=settings.up_height_px,
        up_width_px=settings.up_width_px,
        roll_compensation=settings.roll_compensation,
        self_mask=settings.self_mask,
        yaw_compensation=settings.yaw_compensation,
        max_yaw_rate_radps=settings.max_yaw_rate_radps,
    )
