"""Several aPads on one water (the full stack, every service of every aPad a process of its
own, routers meshed as over WiFi): the aMussels' own requests are one stream, and each aPad's
broker claims, docks, charges and releases from it."""

from __future__ import annotations

import io
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from swarmdock.schemas import messages as m
from swarmdock.services.sim.loop import Rates, SimLoop
from swarmdock.sim import scenarios
from swarmdock.sim.world import World
from swarmdock.tools.fleet import FleetLedger, run_fleet_demo

from . import browser
from .conftest import heavy, wait_for


def _ev(rid: str, mid: str, state: m.RequestState, apad: str, epoch: int = 1) -> m.RequestEvent:
    return m.RequestEvent(
        sender_id=f"{apad}/broker",
        capture_ns=1,
        publish_ns=1,
        request_id=rid,
        amussel_id=mid,
        state=state,
        epoch=epoch,
        apad_id=apad,
        dock_index=0,
    )


def test_fleet_ledger_catches_two_apads_on_one_amussel() -> None:
    s = m.RequestState
    led = FleetLedger()
    led.on_event(_ev("a-r1", "a", s.CLAIMED, "apad1"), 0.0)
    led.on_event(_ev("a-r1", "a", s.CLAIMED, "apad2"), 0.0)  # same epoch, two holders
    led.on_event(_ev("a-r1", "a", s.DOCKED, "apad1"), 1.0)
    led.on_event(_ev("a-r2", "a", s.DOCKED, "apad2", epoch=2), 2.0)  # still in apad1's dock
    assert led.double_claims == ["a-r1 epoch 1: apad1, apad2"]
    assert led.double_docked == ["a: apad1 and apad2"]
    assert led.unconfirmed() == ["apad1/a", "apad2/a"]  # the world never showed either
    led.on_status(
        m.AMusselStatus(
            sender_id="apad1/sim",
            capture_ns=1,
            publish_ns=1,
            amussel_id="a",
            mode=m.AMusselMode.DOCKED,
            battery_soc=0.3,
            battery_voltage_v=3.6,
            docked_to="apad1",
        )
    )
    assert led.unconfirmed() == ["apad2/a"]
    assert led.done(["apad1", "apad2"], 1, release=False)
    assert not led.done(["apad1", "apad2"], 1, release=True)  # nothing released yet
    assert not led.done(["apad1", "apad2"], 2, release=False)


def test_one_world_gives_each_apad_its_own_hardware_and_one_status_per_amussel() -> None:
    world = World(scenarios.swarm(3, apads=2, per_apad=2))
    loops = [
        SimLoop(
            world,
            vehicle_id=v,
            sender_id="sim",
            speed=1.0,
            rates=Rates(),
            rig=i,
            speed_ref_timeout_s=0.5,
        )
        for i, v in enumerate(["apad1", "apad2"])
    ]
    loops[0].vehicle_ids = ["apad1", "apad2"]
    loops[1].velocity(
        m.VelocityCommand(
            sender_id="x",
            capture_ns=0,
            publish_ns=0,
            surge_mps=0.5,
            sway_mps=0.0,
            yaw_rate_radps=0.0,
        )
    )
    start = [(r.body.north_m, r.body.east_m) for r in world.rigs]
    for _ in range(100):
        world.step(0.02)
    outs = [lp.readings() for lp in loops]
    moved = [
        math.hypot(r.body.north_m - n, r.body.east_m - e)
        for r, (n, e) in zip(world.rigs, start, strict=True)
    ]
    assert moved[0] < 0.02 and moved[1] > 0.2  # only apad2 was commanded (apad1 drifts)
    assert outs[0].world is not None and outs[1].world is not None
    assert outs[0].world.apad.east_m != outs[1].world.apad.east_m  # each sees from its hull
    assert len(outs[0].amussels) == 4 and outs[1].amussels == []  # reported once, not twice


@heavy
@pytest.mark.timeout(600)  # 20 processes on 2 cores: ~65-100 s here, more on a busy machine
def test_two_apads_dock_two_amussels_each_from_one_request_stream(tmp_path: Path) -> None:
    out = io.StringIO()
    s = run_fleet_demo(
        n_apads=2,
        per_apad=2,
        out=tmp_path,
        seed=1,
        speed=2.0,
        preset="calm",
        charge_s=10.0,
        timeout_s=420.0,
        console=Console(file=out, width=200),
    )
    assert s["ok"], out.getvalue()
    docked: dict[str, list[str]] = s["docked"]  # type: ignore[assignment]
    released: dict[str, list[str]] = s["released"]  # type: ignore[assignment]
    for apad in ("apad1", "apad2"):
        assert len(set(docked[apad])) >= 2, out.getvalue()
        assert set(released[apad]) >= set(docked[apad]) - {docked[apad][-1]}
    assert s["double_claims"] == [] and s["double_docked"] == [] and s["unconfirmed"] == []
    # each aPad's services say what they did: saw, found, tracked, moved
    health: dict[str, dict[str, object]] = s["vehicles"]  # type: ignore[assignment]
    for apad in ("apad1", "apad2"):
        row = health[apad]
        for k in ("camera.frames", "hue.found", "nn.found", "fusion.valid_cycles"):
            assert isinstance(row[k], int) and row[k] > 0, (apad, row)
        assert row["hue.frames"] >= row["hue.found"], row  # type: ignore[operator]
        assert row["motion.turned_rad"] > 0.5 and row["motion.farthest_from_start_m"] > 0.5, row  # type: ignore[operator]
    # every docking was the world's truth, under the aPad whose broker said so
    seen = set(s["seen_docked"])  # type: ignore[call-overload]
    assert {f"{a}/{mid}" for a, mids in docked.items() for mid in mids} <= seen
    # each docked aMussel's log went to the aPad it docked at first, and from there to the shore
    logs: dict[str, dict[str, int]] = s["datalogs"]  # type: ignore[assignment]
    everyone = {mid for mids in docked.values() for mid in mids}
    assert sum(logs[a]["logs_forwarded"] for a in ("apad1", "apad2")) >= len(everyone), logs
    assert logs["shore"]["chunks_stored"] >= 4 * len(everyone), logs  # 4 chunks of 16 KiB each
    assert json.loads((tmp_path / "summary.json").read_text())["ok"] is True
    # the shore's swarm map, a rerun recording rerun's own CLI reads back
    printed = subprocess.run(
        [
            str(Path(sys.executable).with_name("rerun")),
            "rrd",
            "print",
            "--verbose",
            str(s["recording"]),
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "RERUN_ANALYTICS": "0"},
        timeout=60,
    )
    assert printed.returncode == 0, printed.stderr
    for entity in ("/swarm/map/apads", "/swarm/map/amussels", "/swarm/map/claims"):
        assert entity in printed.stdout, entity
    assert "/viewport@ViewportBlueprint:root_container" in printed.stdout  # its layout too
    # and as the operator sees it: rerun's web viewer serving the file, in headless Chromium
    shot = tmp_path / "dashboard-swarm.png"
    missing = _swarm_screenshot(Path(str(s["recording"])), shot)
    assert missing == [], f"{missing}; see {shot}"


def swarm_view_drawn(img: np.ndarray) -> list[str]:
    """What the swarm layout still lacks: the aPads (blue discs) and the aMussels (coloured
    from red, empty, to green, full) on the map, and the request counts plotted."""
    from swarmdock.dashboards.recorder import _soc_color

    missing = []
    # two discs, each partly under its docked aMussels: 268 pixels on a busy machine's run (at
    # this tolerance the viewer's own blue widgets give none; at 28 they give ~970)
    if browser.colour_pixels(img, [40, 90, 200], tol=20) < 150:
        missing.append("aPads on the map")
    if sum(browser.colour_pixels(img, _soc_color(x / 10), tol=12) for x in range(11)) < 40:
        missing.append("aMussels on the map")
    if len(np.unique(img.reshape(-1, 3), axis=0)) < 400:
        missing.append("anything much at all")
    return missing


def _swarm_screenshot(recording: Path, shot: Path) -> list[str]:
    import socket
    import urllib.parse

    from swarmdock.tools.launcher import free_port

    browser.chromium_or_skip()
    rerun = str(Path(sys.executable).with_name("rerun"))
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    # compacted first by rerun's own tool (3 000+ small chunks -> a few dozen): the web viewer
    # under SwiftShader takes minutes over the raw file, seconds over this
    compact = shot.with_name("swarm-compact.rrd")
    subprocess.run(
        [rerun, "rrd", "optimize", str(recording), "-o", str(compact)],
        check=True,
        capture_output=True,
        env=env,
        timeout=120,
    )
    web_port, grpc_port = free_port(), free_port()
    viewer = subprocess.Popen(
        [
            rerun,
            "--serve-web",
            "--web-viewer-port",
            str(web_port),
            "--port",
            str(grpc_port),
            str(compact),
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        # .venv/bin/rerun is a Python wrapper around the native viewer: stop both, as a group
        start_new_session=True,
    )

    def serving() -> bool:
        with socket.socket() as sock:
            return sock.connect_ex(("127.0.0.1", web_port)) == 0

    try:
        assert wait_for(serving, 30), "rerun's web viewer did not start"
        grpc = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
        with browser.page(f"http://127.0.0.1:{web_port}/?url={grpc}") as tab:
            missing = browser.shoot_until(tab, shot, swarm_view_drawn, timeout_s=120, settle=True)
        # and the check can fail: a page with none of it drawn
        assert len(swarm_view_drawn(np.full((1000, 1600, 3), 255, np.uint8))) == 3
        return missing
    finally:
        os.killpg(viewer.pid, signal.SIGTERM)
        try:
            viewer.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(viewer.pid, signal.SIGKILL)
            viewer.wait(10)
        # and nothing of it is left behind
        assert wait_for(lambda: not _group_alive(viewer.pid), 10), (
            "rerun's viewer outlived its stop"
        )


def _group_alive(pgid: int) -> bool:
    """Any process of the group still running (a zombie waiting for its reaper is not)."""
    import psutil

    for proc in psutil.process_iter(["status"]):
        try:
            if os.getpgid(proc.pid) == pgid and proc.info["status"] != psutil.STATUS_ZOMBIE:
                return True
        except (ProcessLookupError, psutil.Error):
            continue
    return False


def test_a_request_one_broker_forgot_or_its_holder_lost_counts_as_lost() -> None:
    from swarmdock.tools.fleet import _lost

    s = m.RequestState
    ok = {"a-r1": _ev("a-r1", "a", s.RELEASED, "apad1")}
    assert _lost({"apad1": dict(ok), "apad2": dict(ok), "shore": dict(ok)}) == []
    held = {"b-r1": _ev("b-r1", "b", s.CHARGING, "apad2")}
    tables = {"apad1": {**ok, **held}, "apad2": dict(ok), "shore": {**ok, **held}}
    assert _lost(tables) == [
        "b-r1: held by apad2, which does not know it",
        "b-r1: unknown to apad2",
    ]


def test_the_shore_store_check_counts_missing_and_doubled_chunks(tmp_path: Path) -> None:
    import sqlite3

    from swarmdock.swarm.ledger import Ledger
    from swarmdock.tools.faults import _shore_records

    db = tmp_path / "shore.sqlite"
    led = Ledger(db)
    for i in (0, 1, 3):  # chunk 2 of 4 never arrived
        led.store_chunk("a", "a-log1", i, 4, b"x", 0, 1)
    assert led.store_chunk("a", "a-log1", 1, 4, b"x", 0, 2) is False  # a resend: stored once
    led.close()
    assert _shore_records(db) == (1, 0)
    with sqlite3.connect(db) as c:  # a store without the key would double it: the check sees it
        c.execute("CREATE TABLE d2 AS SELECT * FROM datalog")
        c.execute("DROP TABLE datalog")
        c.execute("ALTER TABLE d2 RENAME TO datalog")
        c.execute("INSERT INTO datalog SELECT * FROM datalog WHERE chunk_index = 1")
    assert _shore_records(db) == (1, 1)
