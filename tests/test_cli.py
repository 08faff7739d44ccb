from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from swarmdock.tools.cli import COMMANDS, main

from .conftest import swarmdock_cli


def test_help_lists_every_service_and_tool(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    for name in COMMANDS:
        assert f"  {name} " in text


def test_unknown_command_is_an_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["frobnicate"]) == 2
    assert "unknown command 'frobnicate'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["demo", "--speed", "-1"], "--speed, --attempt-timeout and --timeout must be positive"),
        (["demo", "--apads", "2", "--timeout", "nan"], "must be positive"),
        (["demo", "--charge", "-5"], "--charge must be zero or more"),
        (["bench", "docking", "--trials", "0"], "--trials must be at least 1"),
        (["bench", "docking", "--speed", "0"], "--speed and --timeout must be positive"),
        (["scenario", "lake", "--speed", "0"], "--speed must be positive"),
        (["eval-detector", "--detector", "hue", "--dataset", "x", "--limit", "-3"], "--limit"),
        (
            ["eval-detector", "--detector", "nn", "--dataset", "x", "--threshold", "2"],
            "a score, from 0 to 1",
        ),
    ],
)
def test_long_runs_refuse_impossible_numbers_before_starting(
    argv: list[str], said: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Exit 2 and what was wrong, at once: not a traceback from a stack that could not start
    (demo) or an empty table and exit 0 (bench docking)."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert said in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["dataset", "--source", "lake", "--out"], "--out"),
        (["bench", "docking", "--trials", "1", "--logs"], "--logs"),
        (["bench", "swarm", "--days", "0.01", "--record"], "--record"),
        (["bench", "swarm", "--days", "0.01", "--plot"], "--plot"),
    ],
)
def test_an_output_that_cannot_be_created_is_refused_before_the_work(
    argv: list[str], flag: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Not a traceback after the frames were rendered or the runs made (or, for a docking
    trial's logs, a benchmark that never exited)."""
    (tmp_path / "a-file").write_text("")
    with pytest.raises(SystemExit) as exc:
        main([*argv, str(tmp_path / "a-file" / "out" / "x.png")])
    assert exc.value.code == 2
    assert f"{flag} " in (err := capsys.readouterr().err) and "cannot create it" in err


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["host", "--own-sessions"], "no service given"),
        (["host", "--own-sessions", "frobnicate"], "'frobnicate' is not a service"),
        (["host", "motion", "--", "motion"], "a service twice in one process"),
    ],
)
def test_host_refuses_what_it_cannot_run_by_name(
    argv: list[str], said: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    assert said in capsys.readouterr().err


def test_the_tools_that_talk_to_a_vehicle_say_when_none_answers() -> None:
    """No router at --connect: one line naming the endpoint and an exit status, no traceback."""
    from swarmdock.tools.launcher import free_port

    nobody = f"tcp/127.0.0.1:{free_port()}"
    for argv, code in ((["status"], 1), (["mission", "status"], 2)):
        out = swarmdock_cli(*argv, "--connect", nobody)
        assert out.returncode == code, out.stderr
        assert f"swarmdock {argv[0]}: " in out.stderr and nobody in out.stderr
        assert "Traceback" not in out.stderr


def test_status_says_so_when_the_router_answers_but_nothing_is_alive(router: str) -> None:
    out = swarmdock_cli("status", "--connect", router)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "" and f"no live services under 'swarmdock' at {router}" in out.stderr


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_subcommand_explains_itself(name: str) -> None:
    out = swarmdock_cli(name, "--help")
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout


def test_bad_settings_are_reported_before_starting() -> None:
    out = swarmdock_cli("motion", "--set", "rate_hz=-3")
    assert out.returncode == 2 and "rate_hz" in out.stderr
    out = swarmdock_cli("fusion", "--print-settings", "--set", "filter.discontinuation_s=2.5")
    assert out.returncode == 0 and '"discontinuation_s": 2.5' in out.stdout


def test_a_mission_wait_says_at_once_when_the_vehicle_cannot_act(make_bus: Any) -> None:
    import threading

    from swarmdock.runtime.clock import ManualClock
    from swarmdock.schemas import messages as m
    from swarmdock.schemas.keys import Keys
    from swarmdock.tools.mission import MissionClient, MissionError

    keys = Keys("swarmdock", "stuck")
    clock = ManualClock(10_000_000_000)
    mc = MissionClient(make_bus(), keys, clock)
    mc.STALL_WALL_S = 0.5
    mc.SAFE_STOP_LIMIT_S = 2.0
    with pytest.raises(MissionError, match="swarm clock has not moved"):
        mc.wait_until(lambda _new: False, timeout_s=100.0)

    docking = make_bus()
    pub = docking.publisher(keys.docking_state(), latest_only=True)
    stop = threading.Event()

    def vehicle(phase: m.DockingPhase) -> None:  # a clock that runs and a docking state
        while not stop.wait(0.02):
            clock.set_ns(clock.now_ns() + 100_000_000)
            now = clock.now_ns()
            pub.put(
                m.DockingState(
                    sender_id="stuck/docking",
                    capture_ns=now,
                    publish_ns=now,
                    phase=phase,
                    reason="charge status of dock 0 stale or missing",
                )
            )

    th = threading.Thread(target=vehicle, args=(m.DockingPhase.SAFE_STOP,), daemon=True)
    th.start()
    try:
        with pytest.raises(MissionError, match="safe stop for 2 s: charge status of dock 0"):
            mc.wait_until(lambda _new: False, timeout_s=100.0)
    finally:
        stop.set()
        th.join()

    def clock_only() -> None:
        for _ in range(200):
            clock.set_ns(clock.now_ns() + 100_000_000)
            time.sleep(0.02)

    threading.Thread(target=clock_only, daemon=True).start()
    with pytest.raises(MissionError, match="no docking state"):  # the clock runs, docking is gone
        mc.wait_until(lambda _new: False, timeout_s=100.0)


def test_up_on_wall_clocks_is_refused_where_it_cannot_hold() -> None:
    # the world is stamped in wall time only in real time, on one simulated vehicle
    for extra in (["--speed", "2"], ["--real"], ["--apads", "2"]):
        out = swarmdock_cli("up", "--wall-clock", *extra)
        assert out.returncode == 2 and "--wall-clock" in out.stderr, (extra, out.stderr)


def test_status_shows_what_each_service_says_of_its_work(router: str) -> None:
    """A real fusion service on the router: ``status --detail`` prints its own figures under
    its line (what the README's bring-up tells a user to check), ``--json`` all of it."""
    import json
    import subprocess
    import sys

    from .conftest import wait_for

    fusion = subprocess.Popen(
        [sys.executable, "-m", "swarmdock.tools", "fusion", "--connect", router, "--clock", "wall"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        assert wait_for(lambda: "fusion" in swarmdock_cli("status", "--connect", router).stdout, 30)
        out = swarmdock_cli("status", "--connect", router, "--detail", "--service", "fusion")
        assert out.returncode == 0, out.stderr
        lines = out.stdout.splitlines()
        assert lines[0].split()[:3] == ["apad1", "fusion", "running"], out.stdout
        shown = {ln.split(":")[0].strip() for ln in lines[1:]}
        assert {"valid_cycles", "imu_check", "imu_check_held", "cpus", "nice"} <= shown, shown
        rows = json.loads(swarmdock_cli("status", "--connect", router, "--json").stdout)
        assert [r["service"] for r in rows] == ["fusion"], rows
        assert rows[0]["status"]["detail"]["valid_cycles"] == 0
        # a service that is not alive: said on stderr, still exit 0 (the router answered)
        none = swarmdock_cli("status", "--connect", router, "--service", "docking")
        assert none.returncode == 0 and none.stdout == ""
        assert "none of docking is alive" in none.stderr
    finally:
        fusion.terminate()
        fusion.wait(timeout=10)
