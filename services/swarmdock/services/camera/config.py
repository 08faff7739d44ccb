from __future__ import annotations

from typing import Literal

from pydantic import Field

from swarmdock.runtime.settings import ServiceSettings
from swarmdock.schemas.messages import Mounting


class CameraSettings(ServiceSettings):
    driver: Literal["sim", "video"] = "sim"
    #: video driver: a device index ("0"), a video file or a stream URL
    source: str = "0"
    camera_id: str = "kinect"
    channel: Literal["rgb", "ir"] = "rgb"
    mounting: Mounting = Mounting.CW90
    frame_rate_hz: float = Field(default=10.0, gt=0.0, le=120.0)
    jpeg_quality: int = Field(default=85, ge=10, le=100)
    #: frames older than this are not published (a stalled camera must not look alive)
    max_frame_age_s: float = Field(default=0.5, gt=0.0)
    pan_driver: Literal["sim", "serial", "none"] = "sim"
    pan_port: str = "/dev/ttyUSB1"
    pan_state_rate_hz: float = Field(default=10.0, gt=0.0, le=100.0)
    #: renderer seed for the camera twin (textures, noise)
    seed: int = Field(default=0, ge=0)
