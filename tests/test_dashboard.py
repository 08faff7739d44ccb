"""The shore dashboard writes a real rerun recording that rerun itself reads back."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import rerun as rr

from swarmdock.dashboards.recorder import SwarmRecorder, upright_jpeg
from swarmdock.runtime.frames import encode_jpeg
from swarmdock.schemas import messages as m
from swarmdock.schemas.keys import Keys

from .conftest import blueprint_views, frame_header, read_recording, rerun_cli, wait_for
from .test_perception import scene


def test_recorder_writes_a_recording_rerun_can_read(tmp_path: Path, make_bus: Any) -> None:
    keys = Keys("swarmdock", "apad1")
    pub_bus, rec_bus = make_bus(), make_bus()
    out = tmp_path / "shore.rrd"
    rec = SwarmRecorder(rec_bus, keys, out=out, status_every_s=0.2)
    world_pub = pub_bus.publisher(keys.sim_world(), latest_only=False)
    event_pub = pub_bus.publisher(keys.docking_event(), latest_only=False)
    state_pub = pub_bus.publisher(keys.docking_state(), latest_only=True)
    track_pub = pub_bus.publisher(keys.track(), latest_only=False)
    frame_pub = pub_bus.publisher(keys.frame_jpeg("rgb"), latest_only=True)
    pub_bus.declare_alive(keys.alive("camera"))  # a service's liveliness token
    pub_bus.serve(  # and its status, which the dashboard asks for
        keys.service_status("camera"),
        lambda _payload: m.ServiceStatus(
            sender_id="apad1/camera",
            capture_ns=0,
            publish_ns=0,
            service="camera",
            vehicle_id="apad1",
            state=m.ServiceState.DEGRADED,
            uptime_s=3.0,
            pid=1,
            rejected={"apad1/cmd/pan": 2, "x": 1},
            last_error="pan port gone",
        ),
    )
    hue_pub = pub_bus.publisher(keys.detection("hue"), latest_only=False)
    charge_pub = pub_bus.publisher(keys.charge_status(2), latest_only=False)
    energy_pub = pub_bus.publisher(keys.dock_energy(2), latest_only=False)
    stamp = {"sender_id": "apad1/test", "capture_ns": 5_000_000_000, "publish_ns": 5_000_000_000}
    header = frame_header(**stamp, seq=1)
    jpeg = encode_jpeg(np.full((480, 640, 3), 90, np.uint8), 80)
    box = m.BoxNorm(x_min=0.1, y_min=-0.3, x_max=0.2, y_max=-0.2)
    hue = m.Detection(
        **stamp,
        source="hue",
        frame_seq=1,
        detected=True,
        ex_norm=0.15,
        ey_norm=-0.25,
        box=box,
        score=0.9,
    )
    logged = [0]

    def publish_and_pump() -> bool:
        world_pub.put(scene([(3.0, 0.5)]))
        frame_pub.put_frame(header, jpeg)
        hue_pub.put(hue)
        track_pub.put(m.Track(**stamp, valid=True, ex_norm=0.2, ey_norm=-0.1))
        state_pub.put(m.DockingState(**stamp, phase=m.DockingPhase.APPROACH, reason="target held"))
        event_pub.put(
            m.DockingEvent(
                **stamp,
                kind=m.DockingEventKind.DOCKED,
                phase=m.DockingPhase.IDLE,
                message="amussel1 charging",
            )
        )
        charge_pub.put(
            m.ChargeStatus(
                **stamp,
                dock_index=2,
                latch=m.LatchState.CLOSED,
                charging=True,
                coil_voltage_v=12.0,
                coil_current_a=0.5,
                amussel_id="amussel4",
            )
        )
        energy_pub.put(
            m.DockEnergy(
                **stamp,
                dock_index=2,
                charging=True,
                latched=True,
                energy_wh=1.25,
                session_energy_wh=0.5,
                amussel_id="amussel4",
                amussel_soc=0.42,
            )
        )
        logged[0] += rec.pump()
        return (
            logged[0] >= 5
            and rec._up_size != (0, 0)
            and bool(rec._alive_now)
            and "0.50 | 1.25" in rec._docks_shown
            and rec._last_phase == "approach"
            and "degraded" in rec._health_shown
        )

    assert wait_for(publish_and_pump, 10)
    # each live service's own word: its state, how many messages it rejected, its last error
    assert "| camera@apad1 | up | degraded | 3 | pan port gone |" in rec._health_shown
    # the docks table: which aMussel (and its battery) is latched, charging, at what power
    assert "| 2 | closed | yes | amussel4 (42%) | 6.0 | 0.50 | 1.25 | - |" in rec._docks_shown
    rec.close()
    assert out.stat().st_size > 0
    printed = read_recording(
        out,
        (
            "/map/apad",
            "/map/amussels",
            "/image_coords/track/ex",
            "/docking/log",  # phase changes with their reasons, and the docking events
            "/docking/phase",  # the state timeline
            "/camera/image",  # the upright picture, with the detectors' boxes and the track on it
            "/camera/image/hue",
            "/camera/image/track",
            "/health/services",  # camera@apad1 up
            "/health/events",
            "/docks/table",
            "/docks/2/energy_wh",
        ),
    )
    # the layout travels with the recording: a blueprint store with the viewport and its views
    # (12 on the docking tab, 4 on the swarm tab)
    assert "/viewport@ViewportBlueprint:root_container" in printed
    views = blueprint_views(printed)
    assert len(views) == 16, views
    assert "/docking/phase@StateChange:state" in printed


def test_the_camera_is_shown_upright_whatever_its_mounting() -> None:
    raw = np.zeros((480, 640, 3), np.uint8)
    raw[:, :40] = 255  # a cw90 camera: the raw left edge is the world's top
    for mounting, top_bright in ((m.Mounting.CW90, True), (m.Mounting.CCW90, False)):
        out = upright_jpeg(encode_jpeg(raw, 90), mounting)
        assert out is not None
        jpeg, size = out
        up = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        assert size == (480, 640) and up.shape == (640, 480, 3)
        assert (up[:20].mean() > 200) == top_bright and (up[-20:].mean() > 200) != top_bright
    assert upright_jpeg(b"not a jpeg", m.Mounting.CW90) is None


def test_bus_stamps_go_on_the_timeline_their_clock_belongs_to(tmp_path: Path) -> None:
    """The simulator's stamps (from zero) on a duration timeline, a real aPad's wall clock on a
    timestamp timeline, as rerun itself reads the file back."""
    import re

    from swarmdock.dashboards.recorder import set_stamp

    out = tmp_path / "stamps.rrd"
    rec = rr.RecordingStream("stamps")
    rec.save(str(out))
    set_stamp(rec, 5_000_000_000)  # the simulator, 5 s after its start
    rec.log("sim", rr.Scalars(1.0))
    rec.reset_time()
    set_stamp(rec, 1_765_000_000_000_000_000)  # a real aPad, December 2025
    rec.log("wall", rr.Scalars(2.0))
    rec.flush()
    rec.disconnect()
    printed = rerun_cli("rrd", "print", "-vv", str(out)).stdout
    sim, wall = printed.split("- /sim -")[1].split("- /wall -")
    assert re.search(r"sim_time\s", sim) and "Duration(ns)" in sim and " time " not in sim
    assert re.search(r"\stime\s", wall) and "sim_time" not in wall
    assert wall.count("Timestamp(ns)") >= 2  # log_time and the aPad's clock


def test_up_starts_the_dashboard_beside_one_vehicle_only() -> None:
    from swarmdock.tools import launcher
    from swarmdock.tools import wiring as w

    wired = w.with_dashboard(w.load(w.SIM_WIRING), web_port=8080, grpc_port=8081)
    dash = wired.services["dashboard"]
    assert dash.settings == {"serve": True, "web_port": 8080, "grpc_port": 8081}
    assert "<ns>/apad/<vehicle>/camera/rgb/jpeg" in dash.subscribes  # the shore entry, this vehicle
    assert "dashboard" not in w.load(w.SIM_WIRING).services  # the file itself is unchanged
    with pytest.raises(SystemExit) as refused:
        launcher.entry(["--apads", "2", "--dashboard"])
    assert refused.value.code == 2
