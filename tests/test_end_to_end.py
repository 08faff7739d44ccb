"""The whole vehicle stack as separate processes over real Zenoh, in accelerated sim time."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

from swarmdock.schemas import messages as m
from swarmdock.tools.launcher import RestartPolicy, Stack, free_port, sim_wiring

from .conftest import heavy, wait_for


@heavy  # a whole vehicle of processes that must keep up at 3x real time: never beside a fleet
def test_short_docking_end_to_end(tmp_path) -> None:  # type: ignore[no-untyped-def]
    args = {
        "sim": [
            "--scenario",
            "trial",
            "--seed",
            "3",
            "--speed",
            "3",
            "--set",
            'scenario_args={"distance_m": 2.5, "condition": "calm"}',
        ]
    }
    with Stack(
        sim_wiring(), service_args=args, log_dir=tmp_path, state_dir=tmp_path / "state"
    ) as stack:
        assert stack.wait_alive(90) == []
        mission = stack.mission()
        try:
            refused = mission.undock(2)
            assert refused.outcome == "refused" and "dock_empty" in refused.message
            # the docking service killed in the middle of an attempt comes back knowing it was
            assert mission.request(m.DockingAction.DOCK, dock_index=0, amussel_id="amussel1").ok
            assert mission.wait_until(lambda new: any("-> search" in e.message for e in new), 60), [
                e.message for e in mission.log
            ]
            stack.procs["docking"].kill()
            stack.restart("docking")
            assert stack.wait_alive(60) == []

            def ended() -> bool:
                try:
                    return "restarted during" in mission.status().reason
                except Exception:  # not answering yet
                    return False

            assert wait_for(ended, 30), (tmp_path / "docking.log").read_text()[-2000:]
            result = mission.dock("amussel1", 0, timeout_s=120)
            assert result.outcome == "docked", (
                result,
                (tmp_path / "docking.log").read_text()[-3000:],
            )
            # the live IMU reached the fusion: it undid the wave pitch and followed the turns
            fusion = stack.bus.request(  # type: ignore[union-attr]
                stack.keys.service_status("fusion"), m.ServiceStatus, timeout_s=5.0
            )
            assert fusion is not None
            assert fusion.detail["yaw_compensated"] > 0 and fusion.detail["pitch_compensated"] > 0
            # it measured each detector's scatter: the twin's are precise, weighed as before
            scatter = fusion.detail["scatter"]
            assert {"hue", "nn"} <= set(scatter), scatter
            assert all(0 <= s["std"] < 0.05 and s["scale"] >= 1.0 for s in scatter.values())
            # it checked the IMU's signs against the detections: the twin's blame none
            check = fusion.detail["imu_check"]
            assert check["detector"] in ("hue", "nn") and check["pairs"] > 0, check
            assert not check["verdict"].startswith("the IMU's"), check

            # and it leaves out the docked aMussel the camera now faces: held at dock 0, it
            # moves with the aPad (the dock board's latch, through the charger, says so)
            def held_left_out() -> int:
                st = stack.bus.request(  # type: ignore[union-attr]
                    stack.keys.service_status("fusion"), m.ServiceStatus, timeout_s=5.0
                )
                return int(st.detail["imu_check_held"]) if st is not None else 0

            assert wait_for(lambda: held_left_out() > 0, 15), fusion.detail
            # the align service's measurement, not the pan timeout, ended the pan phase
            assert any("camera on dock 0" in e.message for e in mission.log), [
                e.message for e in mission.log
            ]
            # and it followed docking out of that phase: no SIFT while docked
            align = stack.bus.request(  # type: ignore[union-attr]
                stack.keys.service_status("align"), m.ServiceStatus, timeout_s=5.0
            )
            assert align is not None and align.detail["docking_aligning"] is False, align
            kinds = [e.kind for e in mission.log]
            assert (
                m.DockingEventKind.TARGET_FOUND in kinds
                and m.DockingEventKind.LATCH_CLOSED in kinds
            )
            again = mission.request(m.DockingAction.DOCK, dock_index=0, amussel_id="amussel1")
            assert not again.ok and again.code == m.ReplyCode.DOCK_OCCUPIED
            assert mission.undock(0, timeout_s=30).outcome == "undocked"
            released = mission.request(m.DockingAction.DOCK, dock_index=0, amussel_id="amussel1")
            assert released.ok, released.message  # the dock is free again
            mission.abort()
            # an optional service dies: docking says it carries on without it, and why
            stack.procs["nn"].kill()
            assert stack.bus is not None

            def degraded() -> object:
                st = stack.bus.request(  # type: ignore[union-attr]
                    stack.keys.service_status("docking"), m.ServiceStatus, timeout_s=5.0
                )
                return st.detail.get("degraded")

            assert wait_for(lambda: degraded() == ["nn"], 15), degraded()
        finally:
            mission.close()
        pids = [p.pid for p in stack.procs.values()]
        codes = stack.stop(timeout_s=2.0)  # every service gone within 2 s of SIGTERM, or SIGKILL
    assert codes.pop("nn") != 0  # killed above
    assert all(c == 0 for c in codes.values()), codes
    assert not any(
        psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE for p in pids
    )


def test_restart_policy_backs_off_and_gives_up() -> None:
    p = RestartPolicy(initial_s=1.0, max_s=5.0, window_s=60.0, max_restarts=4)
    assert [p.on_exit("nn", t) for t in (0.0, 1.0, 3.0, 7.0)] == [1.0, 2.0, 4.0, 5.0]
    assert p.on_exit("nn", 12.0) is None  # the fifth exit within a minute
    assert p.on_exit("hue", 12.0) == 1.0  # per service
    assert p.on_exit("nn", 200.0) == 1.0  # the window has passed: a fresh start


class Up:
    """``swarmdock up --services sim motion charger`` as a user starts it, in its own process
    group (so a Ctrl-C reaches all of it), with its output read line by line."""

    def __init__(self) -> None:
        cmd = [sys.executable, "-m", "swarmdock.tools", "up", "--port", str(free_port())]
        cmd += ["--services", "sim", "motion", "charger"]
        self.proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.seen = ""

    def read_until(self, text: str, timeout_s: float = 60.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and text not in self.seen:
            line = self.proc.stdout.readline()  # type: ignore[union-attr]
            if not line:
                break
            self.seen += line
        return text in self.seen

    def ctrl_c(self) -> int:
        os.killpg(self.proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
        return self.proc.wait(timeout=30)

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)


def test_launcher_restarts_a_dead_service() -> None:
    up = Up()
    try:
        assert up.read_until("all services alive"), up.seen
        motion = next(
            c for c in psutil.Process(up.proc.pid).children() if "motion" in " ".join(c.cmdline())
        )
        motion.kill()
        assert up.read_until("motion exited with status -9: restarting in 1 s"), up.seen
        assert up.read_until("restarted motion (restart 1)"), up.seen
        children = psutil.Process(up.proc.pid).children()
        assert any("motion" in " ".join(c.cmdline()) and c.pid != motion.pid for c in children)
        assert up.ctrl_c() == 0
    finally:
        up.close()


def test_launcher_stops_everything_on_ctrl_c() -> None:
    up = Up()
    try:
        assert up.read_until("all services alive"), up.seen
        children = psutil.Process(up.proc.pid).children(recursive=True)
        assert len(children) == 3
        up.ctrl_c()
        _, alive = psutil.wait_procs(children, timeout=10)
        assert not alive
    finally:
        up.close()


def test_a_stack_whose_start_fails_half_way_closes_what_it_opened(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """``__exit__`` does not run when ``__enter__`` raises: the stack must close its router and
    stop what it spawned itself (a benchmark whose trial failed so hung at exit)."""
    (tmp_path / "a-file").write_text("")
    stack = Stack(sim_wiring(), services=["sim", "motion"], log_dir=tmp_path / "a-file" / "logs")
    with pytest.raises(OSError), stack:
        pass
    assert stack.bus is None  # the router's session is closed
    assert all(p.poll() is not None for p in stack.procs.values())
