"""The real camera driver on a recorded video file, and the camera service publishing from it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from swarmdock.edge.camera import VideoCamera
from swarmdock.edge.errors import DeviceUnavailable, StaleReading
from swarmdock.runtime.frames import decode_image
from swarmdock.schemas import messages as m
from swarmdock.services.camera.config import CameraSettings
from swarmdock.services.camera.main import main as camera_main
from swarmdock.services.hue.detector import HueDetector
from swarmdock.sim.render import Renderer

from .conftest import client_settings, wait_for
from .test_perception import scene


@pytest.fixture
def video(tmp_path: Path) -> Path:
    path = tmp_path / "dock.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 20.0, (640, 480))
    assert writer.isOpened()
    r = Renderer(seed=3)
    for i in range(10):
        writer.write(r.render(scene([(2.0 + 0.05 * i, 0.1)])).raw)
    writer.release()
    return path


def test_a_video_file_is_a_camera(video: Path) -> None:
    cam = VideoCamera(str(video), mounting=m.Mounting.CW90)
    with cam:
        assert wait_for(lambda: cam.read(0) is not None, 5)
        frame = cam.read(0)
        assert frame is not None and frame.image.shape == (480, 640, 3)
        assert HueDetector().detect(frame.image, cam.mounting) is not None  # a real picture
        with pytest.raises(StaleReading):
            cam.read_latest(frame.capture_ns + 2_000_000_000, max_age_s=0.5)


def test_missing_video_is_reported() -> None:
    with pytest.raises(DeviceUnavailable, match="cannot open"):
        VideoCamera("/nonexistent/video.avi").connect()


def test_camera_service_publishes_a_video_over_zenoh(
    video: Path, router: str, make_bus: Any, run_service: Any
) -> None:
    settings = client_settings(
        CameraSettings,
        router,
        driver="video",
        source=str(video),
        pan_driver="none",
        frame_rate_hz=20.0,
    )
    svc = run_service("camera", settings, camera_main)
    bus = make_bus()
    frames = bus.subscribe(m.FrameHeader, svc.rt.keys.frame("rgb"), latest_only=False, frames=True)
    got: list[Any] = []
    assert wait_for(lambda: bool(got.extend(frames.take())) or len(got) >= 3, 15)
    header = got[-1].message
    assert header.mounting == m.Mounting.CW90 and header.encoding == m.ImageEncoding.JPEG
    assert [g.message.seq for g in got] == sorted(g.message.seq for g in got)
    image = decode_image(header, got[-1].payload)
    assert image.shape == (480, 640, 3) and np.mean(image) > 20
