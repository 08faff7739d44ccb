"""The hardware interfaces every service programs against; real drivers and simulated twins
implement them, so sim or real is a setting.

Each device family is an abstract base with an explicit ``connect()`` / ``disconnect()`` (and a
context manager); readings carry the time they were taken, and a reading that is too old raises
:class:`StaleReading` instead of being returned as if it were current.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING

from swarmdock.edge.errors import StaleReading
from swarmdock.schemas.messages import LatchState, Mounting

if TYPE_CHECKING:  # numpy only for the frame's type: motion, charger and broker never load it
    import numpy as np
    from numpy.typing import NDArray


class Device(abc.ABC):
    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def disconnect(self) -> None: ...

    def __enter__(self) -> Device:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.disconnect()


@dataclass(frozen=True)
class CameraFrame:
    image: NDArray[np.uint8]  # raw orientation (as the sensor delivers it)
    capture_ns: int
    channel: str  # rgb | ir
    #: a recording's frame number (0-based) and media time, so replays can be joined to truth
    index: int | None = None
    media_time_s: float | None = None


class Camera(Device):
    mounting: Mounting = Mounting.UPRIGHT
    #: True when frames arrive on their own (a real camera, a file): the service publishes each
    #: as it arrives instead of polling on a timer, which added up to a frame period of latency
    pushes: bool = False
    #: CPU seconds this driver spent simulating (the twin's rendering): work a real vehicle's
    #: camera does not do, reported so a benchmark can leave it out of the vehicle's load
    sim_cpu_s: float = 0.0

    def wait_new(self, after_capture_ns: int, timeout_s: float) -> None:
        """Return once a frame newer than ``after_capture_ns`` is there, or after the timeout
        (cameras that only render when read return at once)."""

    @abc.abstractmethod
    def read(self, now_ns: int) -> CameraFrame | None:
        """The newest frame, or None when none has arrived yet."""

    def read_latest(self, now_ns: int, *, max_age_s: float) -> CameraFrame | None:
        frame = self.read(now_ns)
        if frame is not None and (now_ns - frame.capture_ns) * 1e-9 > max_age_s:
            raise StaleReading(
                f"camera frame is {(now_ns - frame.capture_ns) * 1e-9:.2f} s old "
                f"(limit {max_age_s} s)"
            )
        return frame


@dataclass(frozen=True)
class PanReading:
    angle_rad: float
    target_angle_rad: float
    dock_index: int
    moving: bool
    stamp_ns: int


class PanDrive(Device):
    @abc.abstractmethod
    def command(self, dock_index: int, fine_offset_rad: float) -> None: ...

    @abc.abstractmethod
    def reading(self) -> PanReading | None: ...


@dataclass(frozen=True)
class DockReading:
    dock_index: int
    latch: LatchState
    charging: bool
    coil_voltage_v: float
    coil_current_a: float
    amussel_id: str | None
    stamp_ns: int


class DockBoards(Device):
    @abc.abstractmethod
    def set_latch(self, dock_index: int, close: bool) -> None: ...

    @abc.abstractmethod
    def reading(self, dock_index: int) -> DockReading | None: ...


@dataclass(frozen=True)
class ImuReading:
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_radps: float
    pitch_rate_radps: float
    yaw_rate_radps: float
    accel_x_mps2: float
    accel_y_mps2: float
    accel_z_mps2: float
    stamp_ns: int


@dataclass(frozen=True)
class GpsReading:
    north_m: float
    east_m: float
    std_m: float
    rtk: bool
    stamp_ns: int


class MotionDriver(Device):
    """The aPad's low-level surge / sway / yaw-rate controllers (and its IMU / GPS)."""

    @abc.abstractmethod
    def send_speed_refs(self, surge_mps: float, sway_mps: float, yaw_rate_radps: float) -> None: ...

    @abc.abstractmethod
    def imu(self) -> ImuReading | None: ...

    @abc.abstractmethod
    def gps(self) -> GpsReading | None: ...
