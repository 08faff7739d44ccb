"""The real serial drivers against a pseudo-terminal whose other end plays the board."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmdock.edge.errors import (
    BadReading,
    BoardRefused,
    ChecksumError,
    FramingError,
    LinkTimeout,
)
from swarmdock.edge.serial_link import (
    Frame,
    SerialDockBoards,
    SerialLink,
    SerialMotion,
    SerialPan,
    decode_frame,
    encode_frame,
)
from swarmdock.schemas.messages import LatchState
from swarmdock.tools.board import PtyBoard

from .conftest import fuzz_examples


@pytest.fixture
def board() -> Iterator[PtyBoard]:
    b = PtyBoard()
    yield b
    b.close()


def test_frame_codec_rejects_bad_lines() -> None:
    line = encode_frame(7, "DOCK", 2).rstrip(b"\n")
    assert decode_frame(line).args == ("2",)
    assert decode_frame(b"junk" + line + b"\r").seq == 7
    with pytest.raises(ChecksumError):
        decode_frame(line[:-2] + b"00")
    with pytest.raises(FramingError):
        decode_frame(b"$7,DOCK,2")
    with pytest.raises(FramingError):
        decode_frame(b"no dollar here")
    with pytest.raises(FramingError):
        encode_frame(1, "LATCH", "a*b")


def test_drivers_talk_to_the_board(board: PtyBoard) -> None:
    link = SerialLink(board.port)
    docks, pan, motion = SerialDockBoards(link), SerialPan(link), SerialMotion(link)
    docks.connect()
    try:
        docks.set_latch(2, close=True)
        r = docks.reading(2)
        assert (r.latch, r.charging, r.coil_voltage_v, r.amussel_id) == (
            LatchState.CLOSED,
            True,
            24.0,
            "amussel7",
        )
        pan.command(1, 0.01)
        assert pan.reading().angle_rad == pytest.approx(1.5808, abs=1e-3)
        motion.send_speed_refs(0.25, 0.0, -0.1)
        assert board.speed == (0.25, 0.0, -0.1)
        assert motion.imu().accel_z_mps2 == pytest.approx(-9.81)
        assert motion.gps().rtk
    finally:
        docks.disconnect()


@pytest.mark.parametrize("mode", ["garbage_first", "bad_checksum_first", "partial"])
def test_line_noise_is_skipped_and_counted(board: PtyBoard, mode: str) -> None:
    board.mode = mode
    link = SerialLink(board.port, timeout_s=0.3)
    try:
        assert SerialDockBoards(link).reading(0).latch == LatchState.OPEN
        if mode != "partial":
            assert link.bad_lines >= 1 and link.last_bad_line
    finally:
        link.close()


def test_silent_board_times_out_then_recovers(board: PtyBoard) -> None:
    link = SerialLink(board.port, timeout_s=0.1, retries=1)
    try:
        board.mode = "silent"
        with pytest.raises(LinkTimeout, match="no answer to DOCK"):
            SerialDockBoards(link).reading(1)
        board.mode = "ok"  # the board comes back: the next request just works
        assert SerialDockBoards(link).reading(1).latch == LatchState.OPEN
    finally:
        link.close()


def test_refusal_carries_the_boards_reason(board: PtyBoard) -> None:
    board.mode = "nak"
    link = SerialLink(board.port)
    try:
        with pytest.raises(BoardRefused, match="FAULT"):
            SerialDockBoards(link).set_latch(0, close=True)
    finally:
        link.close()


@pytest.mark.parametrize(
    ("verb", "answer", "reason"),
    [
        (
            "DOCK",
            (0, "OPEN", "0", 1000.0, 0.6, ""),
            r"coil_voltage_v = 1000.0 outside \[0.0, 60.0\]",
        ),
        (
            "DOCK",
            (3, "CLOSED", "1", 24.0, 0.6, "m9"),
            "asked dock 0, the board answered for dock '3'",
        ),
        ("IMU", ("nan", *([0.0] * 7), -9.81), "field 1 is 'nan', not a finite number"),
        ("IMU", (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1e6), "accel_z_mps2"),
        ("GPS", (1.0, 2.0, "inf", 1), "not a finite number"),
        ("PANSTATE", (99.0, 0.0, 0), "angle_rad = 99.0"),
    ],
)
def test_impossible_readings_are_refused_at_the_driver(
    board: PtyBoard, verb: str, answer: tuple[object, ...], reason: str
) -> None:
    link = SerialLink(board.port)
    docks, pan, motion = SerialDockBoards(link), SerialPan(link), SerialMotion(link)
    read = {"DOCK": lambda: docks.reading(0), "IMU": motion.imu, "GPS": motion.gps}
    read["PANSTATE"] = pan.reading
    docks.connect()
    try:
        read[verb]()  # honest first
        board.override[verb] = answer
        with pytest.raises(BadReading, match=reason):
            read[verb]()
        del board.override[verb]
        read[verb]()  # and the link is fine afterwards
    finally:
        docks.disconnect()


def test_the_charger_service_survives_a_board_gone_wrong(
    board: PtyBoard, router: str, make_bus: Any, run_service: Any
) -> None:
    from swarmdock.schemas import messages as m
    from swarmdock.services.charger.config import ChargerSettings
    from swarmdock.services.charger.main import main as charger_main

    from .conftest import client_settings, wait_for

    svc = run_service(
        "charger",
        client_settings(ChargerSettings, router, driver="serial", port=board.port, rate_hz=20.0),
        charger_main,
    )
    bus = make_bus()
    charge = bus.subscribe(m.ChargeStatus, svc.rt.keys.charge_status_all(), latest_only=False)
    assert wait_for(lambda: len(charge.take()) > 0, 10)
    board.override["DOCK"] = (0, "OPEN", "0", 1000.0, 0.6, "")  # 1000 V on every dock
    assert wait_for(lambda: "coil_voltage_v = 1000.0" in svc.rt.bus.counters.last_error, 10)
    assert svc.thread.is_alive()
    status = bus.request(svc.rt.keys.service_status("charger"), m.ServiceStatus, timeout_s=5)
    assert status.state == m.ServiceState.RUNNING
    charge.take()
    del board.override["DOCK"]  # the board recovers: readings flow again
    assert wait_for(lambda: len(charge.take()) > 0, 10)


@settings(max_examples=fuzz_examples(300), deadline=None)
@given(raw=st.binary(max_size=400))
def test_the_line_parser_never_fails_but_with_a_protocol_error(raw: bytes) -> None:
    from swarmdock.edge.errors import LinkError

    try:
        frame = decode_frame(raw)
    except LinkError as exc:
        assert str(exc)
    else:  # whatever parses is a well-formed frame that encodes back to a valid line
        assert decode_frame(encode_frame(frame.seq, frame.verb, *frame.args).rstrip(b"\n")) == frame


@settings(max_examples=fuzz_examples(200), deadline=None)
@given(
    seq=st.integers(min_value=0, max_value=10**6),
    verb=st.sampled_from(["ACK", "DOCK", "IMU", "PAN"]),
    args=st.lists(st.from_regex(r"[A-Za-z0-9.\-]{0,12}", fullmatch=True), max_size=6),
)
def test_frames_round_trip(seq: int, verb: str, args: list[str]) -> None:
    assert decode_frame(encode_frame(seq, verb, *args).rstrip(b"\n")) == Frame(
        seq, verb, tuple(args)
    )
