"""The shore dashboard writes a real rerun recording that rerun itself reads back."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from swarmdock.dashboards.recorder import SwarmRecorder
from swarmdock.schemas import messages as m
from swarmdock.schemas.keys import Keys

from .conftest import wait_for
from .test_perception import scene


def test_recorder_writes_a_recording_rerun_can_read(tmp_path: Path, make_bus: Any) -> None:
    keys = Keys("swarmdock", "apad1")
    pub_bus, rec_bus = make_bus(), make_bus()
    out = tmp_path / "shore.rrd"
    rec = SwarmRecorder(rec_bus, keys, out=out)
    world_pub = pub_bus.publisher(keys.sim_world(), latest_only=False)
    event_pub = pub_bus.publisher(keys.docking_event(), latest_only=False)
    track_pub = pub_bus.publisher(keys.track(), latest_only=False)
    stamp = {"sender_id": "apad1/test", "capture_ns": 5_000_000_000, "publish_ns": 5_000_000_000}
    logged = [0]

    def publish_and_pump() -> bool:
        world_pub.put(scene([(3.0, 0.5)]))
        track_pub.put(m.Track(**stamp, valid=True, ex_norm=0.2, ey_norm=-0.1))
        event_pub.put(
            m.DockingEvent(
                **stamp,
                kind=m.DockingEventKind.DOCKED,
                phase=m.DockingPhase.IDLE,
                message="amussel1 charging",
            )
        )
        logged[0] += rec.pump()
        return logged[0] >= 3

    assert wait_for(publish_and_pump, 10)
    rec.close()
    assert out.stat().st_size > 0
    rerun = str(Path(sys.executable).with_name("rerun"))  # the CLI ships with rerun-sdk
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    verify = subprocess.run(
        [rerun, "rrd", "verify", str(out)], capture_output=True, text=True, env=env, timeout=60
    )
    assert verify.returncode == 0, verify.stderr
    printed = subprocess.run(
        [rerun, "rrd", "print", "--verbose", str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert printed.returncode == 0, printed.stderr
    for entity in ("/map/apad", "/map/amussels", "/image_coords/track/ex", "/docking/events"):
        assert entity in printed.stdout, entity
    # the layout travels with the recording: a blueprint store with the viewport and its views
    # (7 on the docking tab, 4 on the swarm tab)
    assert "/viewport@ViewportBlueprint:root_container" in printed.stdout
    views = {
        line.split(" - ")[1]
        for line in printed.stdout.splitlines()
        if "ViewBlueprint:class_identifier" in line
    }
    assert len(views) == 11, views
