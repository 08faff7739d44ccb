"""``swarmdock camera``: publishes frames (latest-only) with capture time, mounting and pan state,
and moves the pan on command."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from swarmdock.edge.errors import EdgeError
from swarmdock.edge.horizon import estimate_horizon
from swarmdock.edge.interfaces import Camera, PanDrive
from swarmdock.edge.mounting import MountingCheck
from swarmdock.runtime.frames import encode_jpeg
from swarmdock.runtime.service import Runtime, ServiceSpec
from swarmdock.schemas import messages as m
from swarmdock.services.camera.config import CameraSettings


def make_camera(settings: CameraSettings, rt: Runtime) -> Camera:
    if settings.driver == "sim":
        from swarmdock.edge.sim_twins import SimCamera

        return SimCamera(rt, seed=settings.seed, channel=settings.channel)
    from swarmdock.edge.camera import VideoCamera

    return VideoCamera(
        settings.source,
        mounting=settings.mounting,
        channel=settings.channel,
        end_of_file=settings.end_of_file,
        clock=rt.clock,
    )


def make_pan(settings: CameraSettings, rt: Runtime) -> PanDrive | None:
    if settings.pan_driver == "none":
        return None
    if settings.pan_driver == "sim":
        from swarmdock.edge.sim_twins import SimPan

        return SimPan(rt)
    from swarmdock.edge.serial_link import SerialLink, SerialPan

    return SerialPan(SerialLink(settings.pan_port), clock=rt.clock)


def note_end_of_file(camera: Camera, rt: Runtime, seen: dict[str, Any]) -> None:
    """One log line when a video file starts over or ends (and stays so in the status)."""
    loops, ended = getattr(camera, "loops", 0), getattr(camera, "ended", False)
    if loops != seen["loops"]:
        rt.log.info("end of file: playing it again", extra={"fields": {"loops": loops}})
    if ended and not seen["ended"]:
        mode = getattr(camera, "end_of_file", "")
        rt.log.warning(f"end of file: {'stopped' if mode == 'stop' else 'holding the last frame'}")
    seen.update(loops=loops, ended=ended)
    rt.detail.update(loops=loops, ended=ended)


#: with a camera that pushes frames, pan commands and readings are still served this often
PAN_POLL_S = 0.02


def main(settings: CameraSettings, rt: Runtime) -> None:
    camera = make_camera(settings, rt)
    pan = make_pan(settings, rt)
    raw = settings.encoding == "raw"
    frame_pub = rt.bus.publisher(
        rt.keys.frame(settings.channel), latest_only=True, shared_memory=raw, local_first=True
    )
    jpeg_pub = rt.bus.publisher(rt.keys.frame_jpeg(settings.channel), latest_only=True)
    pan_pub = rt.bus.publisher(rt.keys.pan_state(), latest_only=True)
    pan_in = rt.bus.subscribe(m.PanCommand, rt.keys.pan_cmd(), latest_only=False)
    camera.connect()
    if pan is not None:
        pan.connect()
    seq = 0
    seen = {"loops": 0, "ended": False}
    pan_commands = 0
    jpeg_copies = 0  # frames copied as JPEG for a consumer off the vehicle (none: no work)
    last_capture_ns = -1
    check = MountingCheck(camera.mounting) if settings.check_mounting else None

    def loop_times() -> Iterator[int]:
        if not camera.pushes:  # the twin renders when read: read it at the frame rate
            yield from rt.ticks(settings.frame_rate_hz)
            return
        while not rt.stop.is_set():  # publish each frame as it arrives; serve the pan between
            camera.wait_new(last_capture_ns, timeout_s=PAN_POLL_S)
            yield rt.now_ns()

    try:
        for now_ns in loop_times():
            reading = None
            try:
                if pan is not None:
                    for cmd in pan_in.take():
                        pan.command(cmd.message.dock_index, cmd.message.fine_offset_rad)
                        pan_commands += 1
                    reading = pan.reading()
                frame = camera.read_latest(now_ns, max_age_s=settings.max_frame_age_s)
                note_end_of_file(camera, rt, seen)
            except EdgeError as exc:
                rt.log.warning("device error", extra={"fields": {"reason": str(exc)}})
                rt.bus.counters.last_error = str(exc)
                continue
            if reading is not None:
                pan_pub.put(
                    m.PanState(
                        **rt.stamp(reading.stamp_ns),
                        angle_rad=reading.angle_rad,
                        target_angle_rad=reading.target_angle_rad,
                        dock_index=reading.dock_index,
                        moving=reading.moving,
                        commands=pan_commands,
                    )
                )
            if frame is None or frame.capture_ns == last_capture_ns:
                continue  # nothing new from the sensor
            last_capture_ns = frame.capture_ns
            h, w = frame.image.shape[:2]
            image = np.ascontiguousarray(frame.image)
            # once here for every detector (their ROIs follow it), on the frame before JPEG
            estimate = settings.horizon and settings.channel == "rgb" and image.ndim == 3
            horizon = estimate_horizon(image, camera.mounting) if estimate else None
            header = m.FrameHeader(
                **rt.stamp(frame.capture_ns),
                camera_id=settings.camera_id,
                seq=seq,
                channel=settings.channel,
                encoding=m.ImageEncoding.JPEG
                if not raw
                else (m.ImageEncoding.BGR8 if image.ndim == 3 else m.ImageEncoding.MONO8),
                width_px=w,
                height_px=h,
                mounting=camera.mounting,
                pan_angle_rad=reading.angle_rad if reading else 0.0,
                pan_moving=reading.moving if reading else False,
                dock_index=reading.dock_index if reading else 0,
                source_index=frame.index,
                media_time_s=frame.media_time_s,
                horizon_estimated=estimate,
                horizon=horizon.line() if horizon is not None else None,
            )
            jpeg = None if raw else encode_jpeg(image, settings.jpeg_quality)
            frame_pub.put_frame(header, image.tobytes() if jpeg is None else jpeg)
            if jpeg_pub.matching():  # a consumer off the vehicle: a JPEG copy for it
                if jpeg is None:
                    jpeg = encode_jpeg(image, settings.jpeg_quality)
                jpeg_pub.put_frame(
                    header.model_copy(update={"encoding": m.ImageEncoding.JPEG}), jpeg
                )
                jpeg_copies += 1
                rt.detail["jpeg_copies"] = jpeg_copies
            if check is not None and settings.channel == "rgb":
                verdict = check.offer(frame.image)
                if verdict is not None:
                    rt.detail["mounting_check"] = verdict
                    if verdict.startswith("wrong"):
                        rt.log.warning(f"mounting check: {verdict}")
                    else:
                        rt.log.info(f"mounting check: {verdict}")
            seq += 1
            rt.detail["frames"] = seq
            rt.detail["sim_cpu_s"] = round(camera.sim_cpu_s, 4)
    finally:
        camera.disconnect()
        if pan is not None:
            pan.disconnect()


SPEC = ServiceSpec(
    "camera",
    CameraSettings,
    main,
    description="Camera frames (camera twin or a real camera / video file) "
    "and the camera's pan mechanism.",
)


def entry(argv: list[str]) -> int:
    return SPEC.entry(argv)
