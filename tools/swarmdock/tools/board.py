"""A dock / motion / pan board on a pseudo-terminal: the board's side of the line protocol
(``swarmdock.edge.serial_link``), honest or misbehaving on demand. The serial drivers' tests
and ``swarmdock faults`` talk to it through pyserial exactly as to a real board on a USB
serial port."""

from __future__ import annotations

import os
import select
import threading

from swarmdock.edge.errors import ChecksumError, FramingError
from swarmdock.edge.serial_link import decode_frame, encode_frame


class PtyBoard:
    """The board's side of the line protocol on a pty master, with selectable misbehaviour."""

    def __init__(self) -> None:
        self.master, slave = os.openpty()
        self.port = os.ttyname(slave)
        self._slave = slave
        self.mode = "ok"  # ok | silent | garbage_first | bad_checksum_first | partial | nak
        #: seconds each answer waits before it is sent (a slow board)
        self.delay_s = 0.0
        self.latch = {i: "OPEN" for i in range(4)}
        self.speed: tuple[float, float, float] | None = None
        self.pan = 0.0
        #: answers to replace the honest ones with, by verb (a board gone wrong)
        self.override: dict[str, tuple[object, ...]] = {}
        self._stop = threading.Event()
        self._buf = b""
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _send(self, data: bytes) -> None:
        os.write(self.master, data)

    def _answer(self, seq: int, verb: str, args: tuple[str, ...]) -> bytes:
        if self.mode == "nak":
            return encode_frame(seq, "NAK", "FAULT")
        if verb in self.override:
            return encode_frame(seq, "ACK", verb, *self.override[verb])
        if verb == "LATCH":
            self.latch[int(args[0])] = "CLOSED" if args[1] == "CLOSE" else "OPEN"
            return encode_frame(seq, "ACK", "LATCH")
        if verb == "DOCK":
            d = int(args[0])
            charging = "1" if self.latch[d] == "CLOSED" else "0"
            return encode_frame(
                seq, "ACK", "DOCK", d, self.latch[d], charging, 24.0, 0.6, "amussel7"
            )
        if verb == "PAN":
            self.pan = float(args[0])
            return encode_frame(seq, "ACK", "PAN")
        if verb == "PANSTATE":
            return encode_frame(seq, "ACK", "PANSTATE", self.pan, self.pan, 0)
        if verb == "SPEED":
            self.speed = (float(args[0]), float(args[1]), float(args[2]))
            return encode_frame(seq, "ACK", "SPEED")
        if verb == "IMU":
            return encode_frame(seq, "ACK", "IMU", *([0.01] * 8), -9.81)
        if verb == "GPS":
            return encode_frame(seq, "ACK", "GPS", 1.5, -2.0, 0.02, 1)
        return encode_frame(seq, "NAK", "UNKNOWN")

    def _run(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self.master], [], [], 0.05)
            if not r:
                continue
            try:
                self._buf += os.read(self.master, 1024)
            except OSError:
                return
            while b"\n" in self._buf:
                line, self._buf = self._buf.split(b"\n", 1)
                try:
                    f = decode_frame(line)
                except (FramingError, ChecksumError):
                    continue
                if self.mode == "silent":
                    continue
                answer = self._answer(f.seq, f.verb, f.args)
                if self.delay_s > 0:
                    self._stop.wait(self.delay_s)
                if self.mode == "garbage_first":
                    self._send(b"\x00\xff#noise*ZZ\n$12,ACK*")  # noise, then a partial line
                    self._send(b"\n")
                elif self.mode == "bad_checksum_first":
                    self._send(answer[:-3] + b"00\n")  # same frame, wrong checksum
                elif self.mode == "partial":
                    self._send(answer[:7])
                    self._stop.wait(0.03)
                    answer = answer[7:]
                self._send(answer)

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2)
        os.close(self.master)
        os.close(self._slave)
