"""Real camera driver: OpenCV ``VideoCapture`` on a device index, a video file or a stream URL.

A recorded video file is a valid camera (played at its own frame rate, looping if asked).
"""

from __future__ import annotations

import threading

import cv2
import numpy as np

from swarmdock.edge.errors import DeviceUnavailable
from swarmdock.edge.interfaces import Camera, CameraFrame
from swarmdock.runtime.clock import Clock, WallClock
from swarmdock.schemas.messages import Mounting


class VideoCamera(Camera):
    def __init__(
        self,
        source: str,
        *,
        mounting: Mounting = Mounting.CW90,
        loop: bool = True,
        channel: str = "rgb",
        clock: Clock | None = None,
    ) -> None:
        self.source = source
        #: frames are stamped on the clock the services judge their age by (the runtime's)
        self.clock: Clock = clock or WallClock()
        self.mounting = mounting
        self.loop = loop
        self.channel = channel
        self._cap: cv2.VideoCapture | None = None
        self._latest: CameraFrame | None = None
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

    def _grab_loop(self) -> None:
        assert self._cap is not None
        while not self._stop.is_set():
            ok, img = self._cap.read()
            if not ok:
                if self.loop and isinstance(self.source, str) and not self.source.isdigit():
                    self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    continue
                self.error = f"video source {self.source!r} ended or failed"
                return
            self._latest = CameraFrame(np.asarray(img, np.uint8), self.clock.now_ns(), self.channel)
            if self._period_s:
                self._stop.wait(self._period_s)

    def read(self, now_ns: int) -> CameraFrame | None:
        if self.error and self._latest is None:
            raise DeviceUnavailable(self.error)
        return self._latest

    def disconnect(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._cap is not None:
            self._cap.release()
            self._cap = None
