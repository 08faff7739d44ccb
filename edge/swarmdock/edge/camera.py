"""Real camera driver: OpenCV ``VideoCapture`` on a device index, a video file, a stream URL or
a GStreamer pipeline.

A recorded video file is a valid camera: played at its own frame rate (each frame presented at
its media time, so playback does not drift), each frame carrying its index and media time, and
at the end of the file it loops, stops or holds the last frame, as ``end_of_file`` says.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from typing import Literal

import cv2
import numpy as np

from swarmdock.edge.errors import DeviceUnavailable
from swarmdock.edge.interfaces import Camera, CameraFrame
from swarmdock.runtime.clock import Clock, WallClock
from swarmdock.schemas.messages import Mounting


class VideoCamera(Camera):
    pushes = True

    def __init__(
        self,
        source: str,
        *,
        mounting: Mounting = Mounting.CW90,
        end_of_file: Literal["loop", "stop", "hold"] = "loop",
        channel: str = "rgb",
        clock: Clock | None = None,
    ) -> None:
        self.source = source
        #: frames are stamped on the clock the services judge their age by (the runtime's)
        self.clock: Clock = clock or WallClock()
        self.mounting = mounting
        self.end_of_file = end_of_file
        self.channel = channel
        #: how often the file started over, and whether it ended for good (for the service's log)
        self.loops = 0
        self.ended = False
        self._cap: cv2.VideoCapture | None = None
        self._latest: CameraFrame | None = None
        self._arrived = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error = ""

    def connect(self) -> None:
        src: int | str = int(self.source) if self.source.isdigit() else self.source
        cap = cv2.VideoCapture(src)
        if not cap.isOpened():
            raise DeviceUnavailable(f"cannot open video source {self.source!r}")
        self._cap = cap
        fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
        self._period_s = 1.0 / fps if isinstance(src, str) else 0.0  # files play at their rate
        self._thread = threading.Thread(target=self._grab_loop, name="camera-grab", daemon=True)
        self._thread.start()

    def _is_file(self) -> bool:
        return bool(self._period_s)

    def _grab_loop(self) -> None:
        assert self._cap is not None
        index, start_s = 0, time.monotonic()
        while not self._stop.is_set():
            ok, img = self._cap.read()
            if not ok:
                if not self._is_file() or index == 0:
                    self.error = f"video source {self.source!r} ended or failed"
                    return
                # the last frame is current for its whole period, as on a real camera
                self._stop.wait(max(0.0, start_s + index * self._period_s - time.monotonic()))
                if self.end_of_file == "loop":
                    self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    index, start_s = 0, time.monotonic()
                    self.loops += 1
                    continue
                self.ended = True
                self._hold(index - 1)
                return
            media_s = index * self._period_s
            if self._is_file():  # present each frame at its media time: no drift
                self._stop.wait(max(0.0, start_s + media_s - time.monotonic()))
            self._put(
                CameraFrame(
                    np.asarray(img, np.uint8),
                    self.clock.now_ns(),
                    self.channel,
                    index=index if self._is_file() else None,
                    media_time_s=media_s if self._is_file() else None,
                )
            )
            index += 1

    def _put(self, frame: CameraFrame) -> None:
        with self._arrived:
            self._latest = frame
            self._arrived.notify_all()

    def wait_new(self, after_capture_ns: int, timeout_s: float) -> None:
        with self._arrived:
            self._arrived.wait_for(
                lambda: self._latest is not None and self._latest.capture_ns != after_capture_ns,
                timeout=timeout_s,
            )

    def _hold(self, last_index: int) -> None:
        """End of file in "hold" mode: the last frame again, re-stamped each frame period."""
        while self.end_of_file == "hold" and not self._stop.wait(self._period_s):
            last = self._latest
            if last is not None:
                self._put(dataclasses.replace(last, capture_ns=self.clock.now_ns()))

    def read(self, now_ns: int) -> CameraFrame | None:
        if self.error and self._latest is None:
            raise DeviceUnavailable(self.error)
        if self.ended and self.end_of_file == "stop":
            return None  # stopped at the end of the file: no frame is current
        return self._latest

    def disconnect(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._cap is not None:
            self._cap.release()
            self._cap = None
