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

from .conftest import client_settings, frame_header, wait_for
from .test_perception import scene


def write_video(path: Path, fps: float) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (640, 480))
    assert writer.isOpened()
    r = Renderer(seed=3)
    for i in range(10):
        writer.write(r.render(scene([(2.0 + 0.05 * i, 0.1)])).raw)
    writer.release()
    return path


@pytest.fixture
def video(tmp_path: Path) -> Path:
    return write_video(tmp_path / "dock.avi", 20.0)


def video_settings(router: str, video: Path, **sets: Any) -> CameraSettings:
    """The camera service on the test video, with no pan."""
    return client_settings(
        CameraSettings, router, driver="video", source=str(video), pan_driver="none", **sets
    )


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
    settings = video_settings(
        router,
        video,
        frame_rate_hz=20.0,
        encoding="raw",
    )
    svc = run_service("camera", settings, camera_main)
    bus = make_bus()
    frames = bus.subscribe(m.FrameHeader, svc.rt.keys.frame("rgb"), latest_only=False, frames=True)
    got: list[Any] = []
    assert wait_for(lambda: bool(got.extend(frames.take())) or len(got) >= 3, 15)
    header = got[-1].message
    # raw pixels for the vehicle's own consumers (through Zenoh's shared memory): no decoding
    assert header.mounting == m.Mounting.CW90 and header.encoding == m.ImageEncoding.BGR8
    assert [g.message.seq for g in got] == sorted(g.message.seq for g in got)
    image = decode_image(header, got[-1].payload)
    assert image.shape == (480, 640, 3) and np.mean(image) > 20
    # no JPEG copy is made while nobody takes it
    assert svc.rt.detail.get("jpeg_copies", 0) == 0
    # a consumer of the JPEG copy (the shore) gets the same frames, encoded
    copies = bus.subscribe(
        m.FrameHeader, svc.rt.keys.frame_jpeg("rgb"), latest_only=False, frames=True
    )
    jpegs: list[Any] = []
    assert wait_for(lambda: bool(jpegs.extend(copies.take())) or len(jpegs) >= 2, 15)
    assert jpegs[-1].message.encoding == m.ImageEncoding.JPEG
    small = decode_image(jpegs[-1].message, jpegs[-1].payload)
    assert small.shape == image.shape and len(jpegs[-1].payload) < image.nbytes / 3
    assert svc.rt.detail["jpeg_copies"] >= len(jpegs)


@pytest.mark.parametrize(
    ("sets", "encoding"),
    [({}, m.ImageEncoding.BGR8), ({"encoding": "jpeg"}, m.ImageEncoding.JPEG)],
)
def test_a_camera_sends_raw_frames_to_its_own_consumers_by_default(
    video: Path, router: str, make_bus: Any, run_service: Any, sets: dict[str, Any], encoding: Any
) -> None:
    settings = video_settings(router, video, **sets)
    svc = run_service("camera", settings, camera_main)
    frames = make_bus().subscribe(
        m.FrameHeader, svc.rt.keys.frame("rgb"), latest_only=True, frames=True
    )
    got: list[Any] = []
    assert wait_for(lambda: bool(got.extend(frames.take())) or len(got) >= 1, 15)
    assert got[-1].message.encoding == encoding
    # the image is still Zenoh's buffer (a frame a consumer skips is never copied out of it);
    # read, it is copied once into bytes
    assert not isinstance(got[-1].raw, bytes)
    assert decode_image(got[-1].message, got[-1].payload).shape == (480, 640, 3)
    assert isinstance(got[-1].raw, bytes) and got[-1].payload is got[-1].raw


@pytest.mark.parametrize("estimate", [True, False])
def test_the_camera_finds_each_frames_horizon_once_for_every_detector(
    video: Path, router: str, make_bus: Any, run_service: Any, estimate: bool
) -> None:
    """The header carries the horizon the camera found in the frame (the detectors' ROIs follow
    it), the same line each detector finds itself, so both detect the same; with
    ``horizon=false`` it carries none and each detector estimates it again."""
    from swarmdock.edge.horizon import ESTIMATE, estimate_horizon, of_header
    from swarmdock.services.nn.detector import OnnxDetector
    from swarmdock.services.nn.params import SHIPPED_MODEL

    settings = video_settings(
        router,
        video,
        frame_rate_hz=20.0,
        encoding="raw",  # the very pixels the camera looked at
        horizon=estimate,
    )
    svc = run_service("camera", settings, camera_main)
    frames = make_bus().subscribe(
        m.FrameHeader, svc.rt.keys.frame("rgb"), latest_only=True, frames=True
    )
    got: list[Any] = []
    assert wait_for(lambda: bool(got.extend(frames.take())) or len(got) >= 1, 15)
    header, image = got[-1].message, decode_image(got[-1].message, got[-1].payload)
    found = estimate_horizon(image, header.mounting)
    assert found is not None  # the twin's frames show their horizon
    if not estimate:
        assert not header.horizon_estimated and header.horizon is None
        assert of_header(header) == ESTIMATE
        return
    assert header.horizon_estimated and header.horizon == found.line()
    assert of_header(header) == found
    hue, nn = HueDetector(), OnnxDetector(SHIPPED_MODEL)
    told = hue.detect(image, header.mounting, of_header(header))
    assert told is not None and told == HueDetector().detect(image, header.mounting)
    assert nn.detect_all(image, header.mounting, of_header(header)) == nn.detect_all(
        image, header.mounting
    )
    # a header saying the camera found no horizon: the ROIs fall back, nothing is estimated
    none = header.model_copy(update={"horizon": None})
    assert of_header(none) is None
    assert hue.roi_drop_top(image, header.mounting, None) == hue.params.roi_fallback_drop_top
    assert hue.horizon is None
    assert nn.roi_drop(image, header.mounting, None) == 0.0


def _frames_until(cam: VideoCamera, done: Any, timeout_s: float = 10.0) -> list[Any]:
    seen: list[Any] = []
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not done(seen):
        f = cam.read(0)
        if f is not None and (not seen or f.capture_ns != seen[-1].capture_ns):
            seen.append(f)
        time.sleep(0.005)
    return seen


def test_frames_carry_their_index_and_media_time(video: Path) -> None:
    with VideoCamera(str(video), end_of_file="stop") as cam:
        seen = _frames_until(cam, lambda s: cam.ended)
        assert cam.ended and cam.read(0) is None  # stopped: no frame is current any more
    indices = [f.index for f in seen]
    assert indices == sorted(indices) and indices[-1] == 9
    assert all(f.media_time_s == pytest.approx(f.index / 20.0) for f in seen)


def test_end_of_file_loops_or_holds(video: Path) -> None:
    with VideoCamera(str(video), end_of_file="loop") as cam:
        seen = _frames_until(cam, lambda s: cam.loops >= 1 and s and s[-1].index == 2)
        assert cam.loops >= 1 and not cam.ended
        assert any(f.index == 9 for f in seen) and seen[-1].index == 2  # started over
    with VideoCamera(str(video), end_of_file="hold") as cam:
        seen = _frames_until(cam, lambda s: len([f for f in s if f.index == 9]) >= 3)
        held = [f for f in seen if f.index == 9]
        assert cam.ended and len(held) >= 3  # the last frame, re-stamped each period
        assert held[-1].capture_ns > held[0].capture_ns


def test_a_pushing_camera_wakes_its_reader_on_each_new_frame(tmp_path: Path) -> None:
    """The service waits for the driver's next frame instead of polling on a timer (which
    added up to a frame period of latency): every frame of the file is seen in order. The file
    plays at 5 frames/s: the driver keeps the newest frame only, so a reader held up for a
    frame period by a loaded machine would miss one (at 20 frames/s, 50 ms: it did, once in a
    CI run with the suite on both cores)."""
    assert VideoCamera.pushes
    video = write_video(tmp_path / "slow.avi", 5.0)
    with VideoCamera(str(video), end_of_file="stop") as cam:
        seen: list[int] = []
        last, wakeups = -1, 0
        while not cam.ended:
            cam.wait_new(last, timeout_s=5.0)
            wakeups += 1
            f = cam.read(0)
            if f is None:
                break
            if f.capture_ns != last:
                assert f.index is not None
                seen.append(f.index)
                last = f.capture_ns
    assert seen == list(range(10))
    assert wakeups <= 12  # woken by frames, not spinning (a no-op wait loops thousands of times)


def test_a_device_number_is_a_source() -> None:
    assert CameraSettings(source=0).source == "0"  # type: ignore[arg-type]
    assert CameraSettings.model_validate({"source": 2}).source == "2"


def test_a_jpeg_bigger_than_its_header_is_refused_before_decoding() -> None:
    from swarmdock.runtime.frames import encode_jpeg, jpeg_size
    from swarmdock.schemas.errors import DecodeError

    big = encode_jpeg(np.zeros((1200, 1600, 3), np.uint8))
    assert jpeg_size(big) == (1600, 1200)
    header = frame_header(width_px=64, height_px=48, mounting=m.Mounting.UPRIGHT)
    with pytest.raises(DecodeError, match="JPEG is 1600x1200, header says 64x48"):
        decode_image(header, big)
    with pytest.raises(DecodeError, match="not a JPEG"):
        decode_image(header, b"\x00" * 100)


def test_consumers_of_one_jpeg_in_a_process_share_one_decode() -> None:
    import threading

    from swarmdock.runtime.frames import SharedDecodes, encode_jpeg

    raw = Renderer(seed=4).render(scene([(3.0, 0.1)])).raw
    jpeg = encode_jpeg(raw)
    shared = SharedDecodes()
    # each subscriber holds its own copy of the payload: equal bytes, not the same object
    copies = [bytes(bytearray(jpeg)) for _ in range(3)]
    got: list[np.ndarray] = []
    start = threading.Barrier(3)

    def consume(payload: bytes) -> None:
        start.wait()
        img = shared.decode(payload, cv2.IMREAD_COLOR)
        assert img is not None
        got.append(img)

    threads = [threading.Thread(target=consume, args=(c,)) for c in copies]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert (shared.decodes, shared.shared) == (1, 2)  # at once, and still decoded once
    assert all(g is got[0] for g in got)
    assert np.array_equal(got[0], cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR))
    with pytest.raises(ValueError, match="read-only"):
        got[0][0, 0] = 0  # shared: nobody may write into it

    # other bytes (the next frame), and the same bytes read as grey, are decoded afresh
    other = encode_jpeg(Renderer(seed=4).render(scene([(2.0, -0.1)])).raw)
    assert not np.array_equal(shared.decode(other, cv2.IMREAD_COLOR), got[0])
    grey = shared.decode(jpeg, cv2.IMREAD_GRAYSCALE)
    assert grey is not None and grey.ndim == 2
    assert shared.decodes == 3
    # a payload that is no JPEG is not kept: asked again, it is tried again
    assert shared.decode(b"\xff\xd8" + b"\x00" * 50, cv2.IMREAD_COLOR) is None
    assert shared.decode(b"\xff\xd8" + b"\x00" * 50, cv2.IMREAD_COLOR) is None
    assert shared.decodes == 5
    # decode_image goes through the process's share: a frame's consumers get one image
    header = frame_header(width_px=640, height_px=480)
    first, second = decode_image(header, copies[0]), decode_image(header, copies[1])
    assert first is second and not first.flags.writeable


def test_the_mounting_check_finds_the_sky_and_names_a_wrong_setting() -> None:
    from swarmdock.edge.mounting import MountingCheck, sky_side, upright

    r = Renderer(seed=5)
    raws = [r.render(scene([(2.0 + 0.4 * i, 0.05 * i)])).raw for i in range(15)]
    assert all(sky_side(upright(raw, m.Mounting.CW90)) == "top" for raw in raws[:5])
    right = MountingCheck(m.Mounting.CW90)
    wrong = MountingCheck(m.Mounting.CCW90)
    verdicts = [(right.offer(raw), wrong.offer(raw)) for raw in raws]
    assert verdicts[-1][0] == "ok" and all(v == (None, None) for v in verdicts[:-1])
    assert verdicts[-1][1] is not None and verdicts[-1][1].startswith("wrong")
    assert "sky is on the bottom" in verdicts[-1][1] and "rotate 180" in verdicts[-1][1]
    flat = MountingCheck(m.Mounting.UPRIGHT)
    grey = np.full((480, 640, 3), 128, np.uint8)  # no side stands out: no claim either way
    assert [flat.offer(grey) for _ in range(15)][-1] == "unsure"


def test_the_camera_service_says_when_its_mounting_looks_wrong(
    video: Path, router: str, run_service: Any
) -> None:
    settings = video_settings(
        router,
        video,
        frame_rate_hz=20.0,
        mounting="ccw90",  # the video is cw90 footage
    )
    svc = run_service("camera", settings, camera_main)
    assert wait_for(lambda: "mounting_check" in svc.rt.detail, 15)
    assert svc.rt.detail["mounting_check"].startswith("wrong: with mounting=ccw90")
