from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from swarmdock.runtime.settings import ServiceSettings
from swarmdock.schemas.messages import Mounting


class CameraSettings(ServiceSettings):
    driver: Literal["sim", "video"] = "sim"
    #: video driver: a device index (0, or "0"), a video file, a stream URL or a GStreamer pipeline
    source: str = "0"
    #: video file ended: "loop" from the start, "stop" publishing (the service keeps running and
    #: says so), or "hold" the last frame (re-stamped, so consumers see it as the camera's now)
    end_of_file: Literal["loop", "stop", "hold"] = "loop"
    camera_id: str = "kinect"
    channel: Literal["rgb", "ir"] = "rgb"
    mounting: Mounting = Mounting.CW90
    #: look at the first frames and warn when the sky is not at the top once they are turned
    #: upright by ``mounting`` (a wrong mounting setting, said at start-up)
    check_mounting: bool = True
    frame_rate_hz: float = Field(default=10.0, gt=0.0, le=120.0)
    #: how frames travel to the vehicle's own consumers: "raw" (the default since stop 35:
    #: BGR8 / MONO8 in Zenoh shared memory, no encoding, no decoding; a consumer on another
    #: host gets the same ~0.9 MB a frame over its link) or "jpeg" (each consumer decodes; for
    #: detectors that run off the vehicle); a JPEG copy goes on <frame key>/jpeg whenever
    #: something subscribes to it (the shore, recordings)
    encoding: Literal["raw", "jpeg"] = "raw"
    jpeg_quality: int = Field(default=85, ge=10, le=100)
    #: find the horizon in each colour frame here, once, and send it in the frame's header to
    #: every detector (each made its own estimate of the same frame before: ~1-2 ms a frame
    #: each); false: the header carries none and each detector estimates it
    horizon: bool = True
    #: frames older than this are not published (a stalled camera must not look alive)
    max_frame_age_s: float = Field(default=0.5, gt=0.0)
    pan_driver: Literal["sim", "serial", "none"] = "sim"
    pan_port: str = "/dev/ttyUSB1"
    pan_state_rate_hz: float = Field(default=10.0, gt=0.0, le=100.0)
    #: renderer seed for the camera twin (textures, noise)
    seed: int = Field(default=0, ge=0)

    @field_validator("source", mode="before")
    @classmethod
    def _device_number(cls, v: object) -> object:
        # `--set source=0` and SWARMDOCK_SOURCE=0 arrive as the number 0: a device index
        return str(v) if isinstance(v, int) and not isinstance(v, bool) else v
