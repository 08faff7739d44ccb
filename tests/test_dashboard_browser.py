"""The live dashboard as the operator sees it: rerun's web viewer served by `swarmdock up
--dashboard`'s dashboard (and by rerun for the fleet's swarm map, in test_fleet.py), opened in
headless Chromium, judged by its screenshot. The README's pictures are these screenshots
(``SWARMDOCK_SCREENSHOTS=docs/img pytest tests/test_dashboard_browser.py tests/test_fleet.py``)."""

from __future__ import annotations

import contextlib
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from swarmdock.dashboards.recorder import DETECTOR_COLOURS, TRACK_COLOUR
from swarmdock.schemas import messages as m
from swarmdock.tools import wiring as w
from swarmdock.tools.launcher import Stack, free_port, sim_wiring

from . import browser
from .conftest import heavy


def vehicle_view_drawn(img: np.ndarray) -> list[str]:
    """What the vehicle layout still lacks: the camera picture (a photograph has thousands of
    colours, rerun's own interface a few hundred) with the hue and network boxes and the track
    on it, and the offset plot with each source in its colour."""
    h, w_px = img.shape[:2]
    camera = img[int(0.06 * h) : int(0.52 * h), : int(0.38 * w_px)]
    plot = img[int(0.52 * h) :, : int(0.38 * w_px)]
    missing = []
    colours = len(np.unique(camera.reshape(-1, 3), axis=0))
    if colours < 3000:
        missing.append(f"camera picture ({colours} colours in its view)")
    for name, rgb in (("hue", DETECTOR_COLOURS["hue"]), ("nn", DETECTOR_COLOURS["nn"])):
        if browser.colour_pixels(camera, rgb) < 20:
            missing.append(f"{name} box on the camera")
        if browser.colour_pixels(plot, rgb) < 60:
            missing.append(f"{name} offsets in the plot")
    if browser.colour_pixels(plot, TRACK_COLOUR) < 60:
        missing.append("track offsets in the plot")
    return missing


class PacedWorld:
    """Steps the stepped simulator at real time (0.1 s of world per 0.1 s of wall) until paused."""

    def __init__(self, stack: Stack) -> None:
        assert stack.bus is not None
        self.bus, self.key = stack.bus, stack.keys.sim_step()
        self.running, self.done = threading.Event(), threading.Event()
        self.running.set()
        self.thread = threading.Thread(target=self._run, name="paced-world", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        stamp = {"sender_id": "apad1/test", "capture_ns": 0, "publish_ns": 0}
        step = m.SimStepRequest(**stamp, duration_s=0.1)
        while not self.done.is_set():
            if not self.running.wait(0.2):
                continue
            t0 = time.monotonic()
            # not served yet, or the stack going down: the next round tries again
            with contextlib.suppress(Exception):
                self.bus.request(self.key, m.ClockTick, step, timeout_s=10)
            self.done.wait(max(0.0, 0.1 - (time.monotonic() - t0)))

    def pause(self) -> None:
        self.running.clear()
        time.sleep(0.5)  # a step in flight finishes

    def close(self) -> None:
        self.done.set()
        self.thread.join(15)


@heavy
@pytest.mark.timeout(400)
def test_the_live_dashboard_shows_one_apad_docking_in_a_browser(tmp_path: Path) -> None:
    browser.chromium_or_skip()
    web_port, grpc_port = free_port(), free_port()
    wiring = w.with_dashboard(sim_wiring(), web_port=web_port, grpc_port=grpc_port)
    args = {
        "sim": [
            "--scenario",
            "trial",
            "--seed",
            "3",
            "--stepped",  # the world advances when this test says (paced below), and pauses
            "--set",
            'scenario_args={"distance_m": 4.0, "condition": "calm"}',
        ],
        "dashboard": ["--set", "frame_every=3"],
    }
    with Stack(wiring, service_args=args, log_dir=tmp_path) as stack:
        world = PacedWorld(stack)  # the services wait for the world's clock to start
        assert stack.wait_alive(90) == []
        assert stack.bus is not None
        # the dashboard is alive before its viewer is up (starting rerun's servers takes a
        # while on a loaded machine): its status has the URL once the viewer can be opened
        deadline = time.monotonic() + 60
        while True:
            status = stack.bus.request(
                stack.keys.service_status("dashboard"), m.ServiceStatus, timeout_s=5.0
            )
            if "url" in status.detail or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        url = str(status.detail["url"])  # what the dashboard logs for the operator
        assert url.startswith(f"http://127.0.0.1:{web_port}/?url=") and str(grpc_port) in url
        assert f"live dashboard: open {url}" in (tmp_path / "dashboard.log").read_text()
        mission = stack.mission()
        try:
            with browser.page(url) as tab:  # the operator opens it before the docking starts
                assert mission.request(m.DockingAction.DOCK, dock_index=0, amussel_id="amussel1").ok
                assert mission.wait_until(
                    lambda new: any(e.kind == m.DockingEventKind.TARGET_FOUND for e in new), 90
                ), [e.message for e in mission.log]
                # a few seconds into the approach the world pauses (the simulator is stepped),
                # so the viewer, which SwiftShader slows to far behind real time on two cores,
                # catches up with what the dashboard logged; every service stays up meanwhile
                time.sleep(3.0)
                world.pause()
                shot = tmp_path / "dashboard-one-apad.png"
                missing = browser.shoot_until(tab, shot, vehicle_view_drawn, timeout_s=180)
                assert missing == [], f"{missing}; see {shot}"
            # and the check can fail: a page with none of it drawn
            assert len(vehicle_view_drawn(np.full((1000, 1600, 3), 255, np.uint8))) == 6
        finally:
            world.close()
            mission.close()
