"""Shared fixtures: a real Zenoh router on a free loopback port, clients of it, services run
in threads against it. Multicast scouting is always off, so tests never meet each other."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("RERUN_ANALYTICS", "0")

from swarmdock.runtime.bus import Bus, open_session
from swarmdock.runtime.connect import SharedSessions
from swarmdock.runtime.service import Runtime, open_runtime
from swarmdock.runtime.settings import ServiceSettings, ZenohSettings
from swarmdock.schemas import messages as m
from swarmdock.tools.launcher import free_port

#: the fuzz tests' examples times this: 1 in the suite (bounded), ``scripts/fuzz`` runs them
#: longer (``SWARMDOCK_FUZZ_X=100``)
FUZZ_X = max(1, int(os.environ.get("SWARMDOCK_FUZZ_X", "1")))


def fuzz_examples(n: int) -> int:
    return n * FUZZ_X


def rerun_cli(*argv: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    """rerun's own CLI (it ships with rerun-sdk; no analytics), to read a recording back."""
    return subprocess.run(
        [str(Path(sys.executable).with_name("rerun")), *argv],
        capture_output=True,
        text=True,
        env={**os.environ, "RERUN_ANALYTICS": "0"},
        timeout=timeout_s,
    )


def read_recording(
    rrd: Path, entities: Iterable[str], *, flag: str = "--verbose", verify: bool = True
) -> str:
    """A recording as rerun's own CLI reads it back: ``rrd verify`` passes (with ``verify``),
    ``rrd print FLAG`` lists each of ``entities``; the printout, for further checks."""
    if verify:
        checked = rerun_cli("rrd", "verify", str(rrd))
        assert checked.returncode == 0, checked.stderr
    printed = rerun_cli("rrd", "print", flag, str(rrd))
    assert printed.returncode == 0, printed.stderr
    for entity in entities:
        assert entity in printed.stdout, entity
    return printed.stdout


def blueprint_views(printed: str) -> set[str]:
    """The views of the blueprint a recording carries, from ``rerun rrd print --verbose``."""
    return {
        line.split(" - ")[1]
        for line in printed.splitlines()
        if "ViewBlueprint:class_identifier" in line
    }


def swarmdock_cli(*argv: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    """``swarmdock ARGV...`` in a fresh interpreter, as a user runs it (its text output kept)."""
    return subprocess.run(
        [sys.executable, "-m", "swarmdock.tools", *argv],
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


#: a test that loads both cores by itself (a whole fleet or vehicle of processes, a browser):
#: under ``scripts/test`` (``pytest -n 2 --dist loadgroup``) these take turns on one worker, so
#: two of them never share the machine while the other worker runs the rest
heavy = pytest.mark.xdist_group("heavy")


@pytest.fixture
def router() -> Iterator[str]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = Bus(open_session(ZenohSettings(mode="router", listen=[endpoint])))
    try:
        yield endpoint
    finally:
        bus.close()


@pytest.fixture
def make_bus(router: str) -> Iterator[Callable[[], Bus]]:
    made: list[Bus] = []

    def make() -> Bus:
        bus = Bus(open_session(ZenohSettings(mode="client", connect=[router])))
        made.append(bus)
        return bus

    yield make
    for b in made:
        b.close()


def client_settings(model: type[ServiceSettings], endpoint: str, **kw: Any) -> Any:
    return model(zenoh=ZenohSettings(mode="client", connect=[endpoint]), **kw)


class ServiceThread:
    """A service's ``main`` running in a thread with a real runtime (bus on the router)."""

    def __init__(
        self,
        name: str,
        settings: ServiceSettings,
        main: Callable[[Any, Runtime], None],
        sessions: SharedSessions | None = None,
    ) -> None:
        self.ready = threading.Event()
        self.error: BaseException | None = None
        self.rt: Runtime | None = None

        def run() -> None:
            try:
                with open_runtime(name, settings, sessions=sessions) as rt:
                    self.rt = rt
                    self.ready.set()
                    main(settings, rt)
            except BaseException as exc:  # surfaced by stop()
                self.error = exc
                self.ready.set()

        self.thread = threading.Thread(target=run, name=f"svc-{name}", daemon=True)
        self.thread.start()
        assert self.ready.wait(20), f"{name} did not start"
        if self.error:
            raise self.error

    def stop(self) -> None:
        if self.rt is not None:
            self.rt.stop.set()
        self.thread.join(timeout=10)
        assert not self.thread.is_alive(), "service thread did not stop"
        if self.error:
            raise self.error


@pytest.fixture
def run_service() -> Iterator[Callable[..., ServiceThread]]:
    started: list[ServiceThread] = []

    def start(
        name: str,
        settings: ServiceSettings,
        main: Callable[[Any, Runtime], None],
        sessions: SharedSessions | None = None,
    ) -> ServiceThread:
        """``sessions``: a composed process's shared sessions (else a session of its own)."""
        s = ServiceThread(name, settings, main, sessions)
        started.append(s)
        return s

    yield start
    for s in reversed(started):
        s.stop()


def wait_for(pred: Callable[[], bool], timeout_s: float = 10.0, step_s: float = 0.02) -> bool:
    """Poll ``pred`` until it is true or the timeout passes (events over bare sleeps)."""
    ev = threading.Event()
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        ev.wait(step_s)
    return pred()


def frame_header(**fields: Any) -> m.FrameHeader:
    """A camera frame header for a 640x480 cw90 JPEG at capture time 1 unless ``fields`` say
    otherwise (tests that publish or decode frames by hand)."""
    base: dict[str, Any] = {
        "sender_id": "apad1/test",
        "capture_ns": 1,
        "publish_ns": 1,
        "camera_id": "cam",
        "seq": 0,
        "channel": "rgb",
        "encoding": m.ImageEncoding.JPEG,
        "width_px": 640,
        "height_px": 480,
        "mounting": m.Mounting.CW90,
        "pan_angle_rad": 0.0,
        "pan_moving": False,
        "dock_index": 0,
    }
    return m.FrameHeader(**{**base, **fields})
