"""Warm starts (:mod:`swarmdock.tools.prefork`): children forked from a zygote that imported
the services behave as fresh ``python -m swarmdock.tools`` processes: their output, their exit
status, a real service that runs until it is stopped, and a stack whose processes fork."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import pytest

from swarmdock.schemas.errors import SwarmdockError
from swarmdock.tools.launcher import Stack, free_port, sim_wiring, stack_env
from swarmdock.tools.prefork import Children, ForkedProcess, Preforker, service_modules

ENV = stack_env()


@pytest.fixture(scope="module")
def zygote() -> Preforker:
    with Preforker(ENV, preload=service_modules(["charger"])) as z:
        yield z


def test_a_forked_command_writes_its_log_and_exits_with_its_own_status(
    zygote: Preforker, tmp_path: Path
) -> None:
    ok, bad = tmp_path / "ok.log", tmp_path / "bad.log"
    version = zygote.spawn(["--version"], log=str(ok))
    unknown = zygote.spawn(["no-such-command"], log=str(bad))
    assert version.wait(30) == 0 and unknown.wait(30) == 2
    assert ok.read_text().startswith("swarmdock ")
    assert "unknown command 'no-such-command'" in bad.read_text()
    assert version.poll() == 0  # and it stays so


def test_a_forked_service_runs_until_stopped_and_stops_cleanly(
    zygote: Preforker, tmp_path: Path
) -> None:
    """A real service (the charger on the simulated driver, alone on a peer session) keeps
    running, then stops on SIGTERM as it would started fresh."""
    log = tmp_path / "charger.log"
    argv = ["charger", "--mode", "peer", "--listen", f"tcp/127.0.0.1:{free_port()}"]
    proc = zygote.spawn(argv, log=str(log))
    with pytest.raises(subprocess.TimeoutExpired):
        proc.wait(2.0)
    assert proc.poll() is None
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(15) == 0, log.read_text()[-2000:]
    text = log.read_text()
    assert "[charger] service up" in text and "service down" in text
    proc.kill()  # a reaped child is never signalled again (its pid may be someone else's)


def test_only_a_request_with_the_zygotes_environment_is_forked(
    zygote: Preforker, capsys: pytest.CaptureFixture[str]
) -> None:
    """Another environment (here the hash seed, which a running interpreter cannot take) is
    started as usual, and said once, naming the variable."""
    assert zygote.matches(zygote.env)
    assert capsys.readouterr().err == ""
    other = {**zygote.env, "PYTHONHASHSEED": "123"}
    assert not zygote.matches(other) and not zygote.matches(other)
    err = capsys.readouterr().err
    assert err.count("warm starts:") == 1 and "PYTHONHASHSEED" in err, err


def test_a_stack_forks_its_processes_from_the_zygote_and_stops_them(tmp_path: Path) -> None:
    """Its processes fork when the stack's environment is the zygote's (pytest changes its own
    environment from test to test: this zygote is made in the test)."""
    env = stack_env()
    with (
        Preforker(env, preload=service_modules(["charger"])) as zygote,
        Stack(
            sim_wiring(),
            services=["charger"],
            service_args={"charger": ["--clock", "wall"]},  # no simulator here
            log_dir=tmp_path,
            prefork=zygote,
        ) as stack,
    ):
        assert isinstance(stack.procs["charger"], ForkedProcess)
        assert stack.wait_alive(60) == []
        assert stack.dead() == {}
    assert stack.procs["charger"].poll() == 0
    assert "service up" in (tmp_path / "charger.log").read_text()


def test_a_stack_whose_zygote_is_gone_starts_its_processes_as_usual(tmp_path: Path) -> None:
    env = stack_env()
    zygote = Preforker(env, preload=service_modules([]))
    zygote.close()
    with Stack(
        sim_wiring(),
        services=["charger"],
        service_args={"charger": ["--clock", "wall"]},
        log_dir=tmp_path,
        prefork=zygote,
    ) as stack:
        assert isinstance(stack.procs["charger"], subprocess.Popen)
        assert stack.wait_alive(60) == []


NS_LAST_PID = Path("/proc/sys/kernel/ns_last_pid")


def test_a_child_given_an_earlier_childs_pid_is_not_taken_for_exited(
    zygote: Preforker, tmp_path: Path
) -> None:
    """The kernel hands a reaped child's pid to a later process. A 500-trial Monte Carlo run
    (stop 37) forked a trial's process with the pid of one that had exited, read it as exited
    at once with that one's status 0 ("service 'sim' exited with status 0 during start-up"),
    tore the stack down under it and lost 42 minutes of trials. Here the kernel is asked for
    the reuse (``ns_last_pid``, as checkpoint/restore tools do); the second child exits 2, and
    that, not the first one's 0, must be its status."""
    try:
        NS_LAST_PID.write_text(NS_LAST_PID.read_text())
    except OSError as exc:
        pytest.skip(f"cannot choose the next pid here ({exc}): needs root")
    for _ in range(50):  # another process may take the pid between the write and the fork
        first = zygote.spawn(["--version"], log=str(tmp_path / "first.log"))
        assert first.wait(30) == 0
        NS_LAST_PID.write_text(str(first.pid - 1))
        second = zygote.spawn(["no-such-command"], log=str(tmp_path / "second.log"))
        if second.pid == first.pid:
            break
        assert second.wait(30) == 2
    else:
        pytest.skip("the kernel never gave the pid again")
    assert second.wait(30) == 2 and first.poll() == 0
    assert "unknown command" in (tmp_path / "second.log").read_text()


def test_an_exit_is_the_childs_that_held_the_pid_then(zygote: Preforker) -> None:
    """The bookkeeping alone: the same pid twice, each exit to its own child."""
    children = Children()
    old = children.started(ForkedProcess(zygote, 4242, ["swarmdock"]))
    children.exited(4242, 0)
    new = children.started(ForkedProcess(zygote, 4242, ["swarmdock"]))
    assert (old.exit_code, new.exit_code) == (0, None)
    children.exited(4242, 3)
    children.exited(4242, 5)  # said again (or a pid not ours): nothing to record
    assert (old.exit_code, new.exit_code) == (0, 3)


def test_a_stack_whose_picked_port_is_taken_before_its_router_binds_takes_another(
    tmp_path: Path,
) -> None:
    """The port a stack picks is free when picked, and may be another connection's by the time
    its router binds it (trials start eight at a time): the router takes another port and the
    stack comes up on it. A port given by the caller is never changed."""
    import socket

    stack = Stack(
        sim_wiring(),
        services=["charger"],
        service_args={"charger": ["--clock", "wall"]},
        log_dir=tmp_path,
    )
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", stack.port))
        taken.listen()
        picked = stack.port
        with stack:
            assert stack.port != picked and stack.endpoint.endswith(f":{stack.port}")
            assert stack.wait_alive(60) == []
        given = Stack(sim_wiring(), services=["charger"], port=picked)
        with pytest.raises(SwarmdockError, match="Address already in use"):
            given.start()
