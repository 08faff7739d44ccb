"""Host side of the board line protocol (see PROTOCOL.md) and the real serial drivers."""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import serial

from swarmdock.edge.errors import (
    BadReading,
    BoardRefused,
    ChecksumError,
    DeviceUnavailable,
    FramingError,
    LinkTimeout,
)
from swarmdock.edge.interfaces import (
    DockBoards,
    DockReading,
    GpsReading,
    ImuReading,
    MotionDriver,
    PanDrive,
    PanReading,
)
from swarmdock.runtime.clock import Clock, WallClock
from swarmdock.schemas import messages as m
from swarmdock.schemas.messages import LatchState
from swarmdock.schemas.vehicle import DOCK_INDICES, pan_preset_rad

_log = logging.getLogger("swarmdock.edge.serial")

MAX_LINE_BYTES = 120
_ALLOWED = set(b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789._+-,")


def checksum(body: bytes) -> int:
    ck = 0
    for b in body:
        ck ^= b
    return ck


def encode_frame(seq: int, verb: str, *args: object) -> bytes:
    body = ",".join([str(seq), verb, *(_fmt(a) for a in args)]).encode()
    if not set(body) <= _ALLOWED:
        raise FramingError(f"characters outside the protocol alphabet in {body!r}")
    return b"$" + body + b"*" + f"{checksum(body):02X}".encode() + b"\n"


def _fmt(value: object) -> str:
    return f"{value:.4f}" if isinstance(value, float) else str(value)


@dataclass(frozen=True)
class Frame:
    seq: int
    verb: str
    args: tuple[str, ...]


def decode_frame(line: bytes) -> Frame:
    """Parse one line (without its newline); raise FramingError / ChecksumError saying why."""
    line = line.rstrip(b"\r")
    start = line.rfind(b"$")
    if start < 0:
        raise FramingError(f"no '$' in {line[:40]!r}")
    line = line[start:]
    if len(line) > MAX_LINE_BYTES:
        raise FramingError(f"line of {len(line)} bytes exceeds {MAX_LINE_BYTES}")
    star = line.rfind(b"*")
    if star < 0 or len(line) - star != 3:
        raise FramingError(f"no '*CK' checksum at the end of {line!r}")
    body, ck_text = line[1:star], line[star + 1 :]
    try:
        ck = int(ck_text, 16)
    except ValueError:
        raise FramingError(f"checksum {ck_text!r} is not hex in {line!r}") from None
    if checksum(body) != ck:
        raise ChecksumError(f"checksum {ck:02X} != computed {checksum(body):02X} in {line!r}")
    if not set(body) <= _ALLOWED:
        raise FramingError(f"characters outside the protocol alphabet in {line!r}")
    parts = body.decode().split(",")
    if len(parts) < 2 or not parts[0].isdigit():
        raise FramingError(f"frame needs <seq>,<verb>: {line!r}")
    return Frame(int(parts[0]), parts[1], tuple(parts[2:]))


class SerialLink:
    """One serial port speaking the board protocol; thread-safe request / answer."""

    def __init__(
        self, port: str, *, baudrate: int = 115200, timeout_s: float = 0.2, retries: int = 2
    ) -> None:
        self.port_name = port
        self.baudrate = baudrate
        self.timeout_s = timeout_s
        self.retries = retries
        self._port: serial.Serial | None = None
        self._buf = bytearray()
        self._seq = 0
        self._lock = threading.Lock()
        self.bad_lines = 0
        self.last_bad_line = ""

    def open(self) -> None:
        try:
            self._port = serial.serial_for_url(self.port_name, baudrate=self.baudrate, timeout=0.02)
        except (serial.SerialException, ValueError) as exc:
            raise DeviceUnavailable(f"cannot open serial port {self.port_name}: {exc}") from None

    def close(self) -> None:
        if self._port is not None:
            self._port.close()
            self._port = None

    def request(self, verb: str, *args: object) -> tuple[str, ...]:
        """Send a request, return the ACK's data (after the verb) or raise a LinkError."""
        with self._lock:
            if self._port is None:
                self.open()
            assert self._port is not None
            self._seq = (self._seq + 1) % 65536
            frame = encode_frame(self._seq, verb, *args)
            for _attempt in range(self.retries + 1):
                try:
                    self._port.reset_input_buffer()
                    self._buf.clear()
                    self._port.write(frame)
                    answer = self._await(self._seq)
                except serial.SerialException as exc:
                    self.close()
                    raise DeviceUnavailable(f"serial port {self.port_name} failed: {exc}") from None
                if answer is None:
                    continue
                if answer.verb == "NAK":
                    raise BoardRefused(
                        f"{verb} refused by the board: {','.join(answer.args) or 'no reason'}"
                    )
                if answer.verb != "ACK":
                    raise FramingError(f"answer verb {answer.verb!r} is neither ACK nor NAK")
                return answer.args[1:] if answer.args and answer.args[0] == verb else answer.args
            raise LinkTimeout(
                f"no answer to {verb} on {self.port_name} within {self.timeout_s} s "
                f"x {self.retries + 1} tries"
            )

    def _await(self, seq: int) -> Frame | None:
        assert self._port is not None
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            chunk = self._port.read(256)
            if chunk:
                self._buf.extend(chunk)
            while b"\n" in self._buf:
                line, _, rest = bytes(self._buf).partition(b"\n")
                self._buf = bytearray(rest)
                try:
                    frame = decode_frame(line)
                except (FramingError, ChecksumError) as exc:
                    self.bad_lines += 1
                    self.last_bad_line = str(exc)
                    _log.warning(
                        "bad line from board",
                        extra={"fields": {"port": self.port_name, "reason": str(exc)}},
                    )
                    continue
                if frame.seq == seq:
                    return frame
            if len(self._buf) > 4 * MAX_LINE_BYTES:  # no newline in sight: line noise
                self.bad_lines += 1
                self._buf.clear()
        return None


def _floats(args: Sequence[str], n: int, what: str) -> list[float]:
    if len(args) < n:
        raise FramingError(f"{what} answer has {len(args)} fields, expected {n}: {args}")
    try:
        values = [float(a) for a in args[:n]]
    except ValueError:
        raise FramingError(f"{what} answer has a non-number: {args}") from None
    for i, v in enumerate(values):
        if not math.isfinite(v):
            raise BadReading(f"{what} answer field {i + 1} is {args[i]!r}, not a finite number")
    return values


def _check(what: str, model: type[m.Message], **values: float) -> None:
    """Refuse a reading the message it becomes would refuse (the same bounds), at the driver,
    so a bad board value is a clear driver error and never a service's crash."""
    for name, v in values.items():
        lo, hi = m.field_bounds(model, name)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise BadReading(f"{what}: {name} = {v} outside [{lo}, {hi}]")


#: the pan's preset per dock (the board takes absolute angles)
PAN_PRESETS_RAD = tuple(pan_preset_rad(i) for i in DOCK_INDICES)


class _OnLink:
    """A device behind one serial link: connecting opens the port, disconnecting closes it."""

    def __init__(self, link: SerialLink, *, clock: Clock | None = None) -> None:
        self.link = link
        #: readings are stamped on the clock the consumer judges their age by (the runtime's)
        self.clock: Clock = clock or WallClock()

    def connect(self) -> None:
        self.link.open()

    def disconnect(self) -> None:
        self.link.close()


class SerialDockBoards(_OnLink, DockBoards):
    def set_latch(self, dock_index: int, close: bool) -> None:
        self.link.request("LATCH", dock_index, "CLOSE" if close else "OPEN")

    def reading(self, dock_index: int) -> DockReading:
        args = self.link.request("DOCK", dock_index)
        if len(args) < 5:
            raise FramingError(f"DOCK answer too short: {args}")
        try:
            latch = LatchState(args[1].lower())
        except ValueError:
            raise FramingError(f"unknown latch state {args[1]!r}") from None
        volts, amps = _floats(args[3:5], 2, "DOCK")
        _check("DOCK", m.ChargeStatus, coil_voltage_v=volts, coil_current_a=amps)
        if args[0] != str(dock_index):
            raise BadReading(f"asked dock {dock_index}, the board answered for dock {args[0]!r}")
        return DockReading(
            dock_index,
            latch,
            args[2] == "1",
            volts,
            amps,
            args[5] if len(args) > 5 and args[5] else None,
            self.clock.now_ns(),
        )


class SerialPan(_OnLink, PanDrive):
    def __init__(
        self,
        link: SerialLink,
        *,
        clock: Clock | None = None,
        preset_rad: Sequence[float] = PAN_PRESETS_RAD,
    ) -> None:
        super().__init__(link, clock=clock)
        self.preset_rad = list(preset_rad)
        self._dock = 0

    def command(self, dock_index: int, fine_offset_rad: float) -> None:
        self._dock = dock_index
        self.link.request("PAN", self.preset_rad[dock_index] + fine_offset_rad)

    def reading(self) -> PanReading:
        angle, target, moving = _floats(self.link.request("PANSTATE"), 3, "PANSTATE")
        _check("PANSTATE", m.PanState, angle_rad=angle, target_angle_rad=target)
        return PanReading(angle, target, self._dock, moving > 0.5, self.clock.now_ns())


class SerialMotion(_OnLink, MotionDriver):
    def send_speed_refs(self, surge_mps: float, sway_mps: float, yaw_rate_radps: float) -> None:
        self.link.request("SPEED", float(surge_mps), float(sway_mps), float(yaw_rate_radps))

    def imu(self) -> ImuReading:
        r, p, y, rr, pr, yr, ax, ay, az = _floats(self.link.request("IMU"), 9, "IMU")
        _check(
            "IMU",
            m.ImuSample,
            roll_rad=r,
            pitch_rad=p,
            yaw_rad=y,
            roll_rate_radps=rr,
            pitch_rate_radps=pr,
            yaw_rate_radps=yr,
            accel_x_mps2=ax,
            accel_y_mps2=ay,
            accel_z_mps2=az,
        )
        return ImuReading(r, p, y, rr, pr, yr, ax, ay, az, stamp_ns=self.clock.now_ns())

    def gps(self) -> GpsReading:
        n, e, std, rtk = _floats(self.link.request("GPS"), 4, "GPS")
        _check("GPS", m.GpsFix, std_m=std)
        return GpsReading(n, e, std, rtk > 0.5, self.clock.now_ns())
