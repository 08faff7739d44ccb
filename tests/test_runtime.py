from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmdock.runtime import settings as settings_mod
from swarmdock.runtime.bus import Bus, open_session
from swarmdock.runtime.clock import ManualClock
from swarmdock.runtime.errors import SettingsError
from swarmdock.runtime.service import Runtime
from swarmdock.runtime.settings import ZenohSettings
from swarmdock.schemas import messages as m
from swarmdock.schemas.codec import decode
from swarmdock.schemas.errors import DecodeError
from swarmdock.schemas.keys import Keys
from swarmdock.services.motion.config import MotionSettings
from swarmdock.services.motion.main import main as motion_main
from swarmdock.tools.launcher import free_port

from .conftest import client_settings, fuzz_examples, wait_for


def put_raw(bus: Bus, key: str, payload: bytes) -> None:
    """Put raw bytes as an attacker would, but with BLOCK congestion control: under DROP a
    loaded machine's Zenoh drops a message whose fragments do not fit the send queue within
    a millisecond, and the test would wait for a payload that never left."""
    bus.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)


STAMP = {"sender_id": "apad1/test", "capture_ns": 1, "publish_ns": 1}


def test_settings_precedence_defaults_file_env_cli(tmp_path: Path) -> None:
    f = tmp_path / "s.toml"
    f.write_text(
        'rate_hz = 5.0\ncommand_timeout_s = 0.7\nvehicle_id = "fromfile"\n[zenoh]\nmode = "client"\n'
    )
    env = {
        "SWARMDOCK_COMMAND_TIMEOUT_S": "0.9",
        "SWARMDOCK_VEHICLE_ID": "fromenv",
        "SWARMDOCK_UNRELATED": "ignored",
    }
    s = settings_mod.load(
        MotionSettings,
        file=f,
        environ=env,
        overrides=settings_mod.from_assignments(["vehicle_id=fromcli"]),
    )
    assert s.rate_hz == 5.0  # file over default
    assert s.command_timeout_s == 0.9  # env over file
    assert s.vehicle_id == "fromcli"  # command line over env
    assert s.zenoh.mode == "client"
    assert s.imu_rate_hz == 20.0  # default


def test_settings_errors_name_the_field(tmp_path: Path) -> None:
    with pytest.raises(SettingsError, match="rate_hz"):
        settings_mod.load(MotionSettings, environ={"SWARMDOCK_RATE_HZ": "-1"})
    bad = tmp_path / "bad.toml"
    bad.write_text("rate_hz = [")
    with pytest.raises(SettingsError, match=r"bad\.toml"):
        settings_mod.load(MotionSettings, file=bad, environ={})
    with pytest.raises(SettingsError, match="vehicle_id"):
        settings_mod.load(MotionSettings, environ={}, overrides={"vehicle_id": "a/b"})


def test_lossless_fifo_delivers_everything_and_latest_only_keeps_the_newest(make_bus: Any) -> None:
    a, b = make_bus(), make_bus()
    fifo = b.subscribe(m.Heartbeat, "t/fifo", latest_only=False)
    ring = b.subscribe(m.Heartbeat, "t/ring", latest_only=True)
    pub_fifo = a.publisher("t/fifo", latest_only=False)
    pub_ring = a.publisher("t/ring", latest_only=True)
    probe = a.publisher("t/fifo", latest_only=False)
    assert wait_for(
        lambda: (
            probe.put(m.Heartbeat(**STAMP, service="probe", seq=0, state=m.ServiceState.RUNNING))
            or fifo.pending() > 0
        ),
        5,
    )
    fifo.take()
    for i in range(500):
        hb = m.Heartbeat(**STAMP, service="x", seq=i, state=m.ServiceState.RUNNING)
        pub_fifo.put(hb)
        pub_ring.put(hb)
    got: list[int] = []
    assert wait_for(
        lambda: (
            bool(got.extend(r.message.seq for r in fifo.take() if r.message.service == "x"))
            or len(got) >= 500
        ),
        10,
    )
    assert got == list(range(500))
    assert wait_for(lambda: ring.pending() == 1 and ring._queue[-1][1].find(b'"seq":499') > 0, 5)
    taken = ring.take()
    assert [r.message.seq for r in taken] == [499]


def test_peer_to_peer_sessions_talk_directly() -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    a = Bus(open_session(ZenohSettings(mode="peer", listen=[ep])))
    b = Bus(open_session(ZenohSettings(mode="peer", connect=[ep])))
    try:
        inbox = b.subscribe(m.Heartbeat, "p2p/x", latest_only=False)
        pub = a.publisher("p2p/x", latest_only=False)
        hb = m.Heartbeat(**STAMP, service="x", seq=1, state=m.ServiceState.RUNNING)
        assert wait_for(lambda: pub.put(hb) or inbox.pending() > 0, 5)
        assert inbox.take()[0].message == hb
    finally:
        b.close()
        a.close()


def spawn_service(service: str, router: str, vehicle: str) -> subprocess.Popen[str]:
    """A service as its own process, a client of the test's router."""
    cmd = [
        sys.executable,
        "-m",
        "swarmdock.tools",
        service,
        "--mode",
        "client",
        "--connect",
        router,
        "--vehicle",
        vehicle,
    ]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_liveliness_follows_a_service_process(router: str, make_bus: Any) -> None:
    watcher = make_bus()
    keys = Keys("swarmdock", "apad7")
    watch = watcher.watch_alive(keys.alive_all())
    proc = spawn_service("motion", router, "apad7")
    try:
        assert watch.wait_for(keys.alive("motion"), present=True, timeout_s=30), proc.stderr
        status = watcher.request(keys.service_status("motion"), m.ServiceStatus, timeout_s=5)
        assert status.service == "motion" and status.pid == proc.pid
        os.kill(proc.pid, signal.SIGKILL)  # no goodbye: the TCP link closes
        assert watch.wait_for(keys.alive("motion"), present=False, timeout_s=15)
    finally:
        proc.kill()
        proc.wait()


def test_sigterm_shuts_a_service_down_cleanly(router: str, make_bus: Any) -> None:
    watcher = make_bus()
    keys = Keys("swarmdock", "apad8")
    watch = watcher.watch_alive(keys.alive_all())
    proc = spawn_service("charger", router, "apad8")
    assert watch.wait_for(keys.alive("charger"), present=True, timeout_s=30)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=15)
    assert proc.returncode == 0, err
    assert "service down" in err
    assert watch.wait_for(keys.alive("charger"), present=False, timeout_s=5)


def test_manual_clock_drives_waits() -> None:
    import threading

    clock = ManualClock(0)
    stop = threading.Event()
    woke = threading.Event()

    def waiter() -> None:
        if clock.sleep_until_ns(5_000, stop):
            woke.set()

    t = threading.Thread(target=waiter)
    t.start()
    clock.set_ns(4_000)
    assert not woke.wait(0.1)
    clock.set_ns(5_000)
    assert woke.wait(2)
    t.join()


# -- a running service under malformed input ----------------------------------------------


@pytest.fixture(scope="module")
def motion_service() -> Any:
    from swarmdock.runtime.settings import ZenohSettings as Z

    from .conftest import ServiceThread

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router_bus = Bus(open_session(Z(mode="router", listen=[endpoint])))
    svc = ServiceThread(
        "motion", client_settings(MotionSettings, endpoint, vehicle_id="fuzz"), motion_main
    )
    key = svc.rt.keys.velocity_cmd()
    # routes are set up asynchronously: probe until the service hears us
    assert wait_for(
        lambda: put_raw(router_bus, key, b"{}") or svc.rt.bus.counters.received[key] > 0, 10
    )
    # probes still on their way would be turned down during a test, their error its last: a
    # fence after them (one publisher's puts arrive in order), turned down with its own name
    put_raw(router_bus, key, b"[1]")
    assert wait_for(lambda: "Input should be an object" in svc.rt.bus.counters.last_error, 10)
    yield router_bus, svc
    svc.stop()
    router_bus.close()


@settings(
    max_examples=fuzz_examples(40),
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    deadline=None,
)
@given(
    payload=st.one_of(
        st.binary(max_size=300),
        st.dictionaries(st.text(max_size=8), st.integers() | st.text(max_size=8), max_size=6).map(
            lambda d: json.dumps(d).encode()
        ),
        st.floats().map(
            lambda x: json.dumps(
                {**STAMP, "surge_mps": x, "sway_mps": 0, "yaw_rate_radps": 0}
            ).encode()
        ),
    )
)
def test_a_running_service_rejects_malformed_commands_and_keeps_going(
    motion_service: Any, payload: bytes
) -> None:
    router_bus, svc = motion_service
    rt: Runtime = svc.rt
    key = rt.keys.velocity_cmd()
    try:  # the oracle: what the contract says of this payload
        decode(m.VelocityCommand, payload)
        valid = True
    except DecodeError:
        valid = False
    received, rejected = rt.bus.counters.received[key], rt.bus.counters.rejected[key]
    put_raw(router_bus, key, payload)
    assert wait_for(lambda: rt.bus.counters.received[key] > received, 5)
    # a malformed payload is counted as rejected (with its reason), a valid one is not
    assert rt.bus.counters.rejected[key] == rejected + (0 if valid else 1)
    if not valid:
        assert rt.bus.counters.last_error.startswith(key)
    assert svc.thread.is_alive()
    status = router_bus.request(rt.keys.service_status("motion"), m.ServiceStatus, timeout_s=5)
    assert status.state == m.ServiceState.RUNNING


def test_the_sim_clock_refuses_a_forged_jump_and_follows_a_restart() -> None:
    import threading

    from swarmdock.runtime.clock import BusClock

    s = 1_000_000_000
    clock = BusClock(max_jump_s=5.0)
    for t in range(0, 200, 20):
        clock.offer(100 * s + t * 1_000_000, 1.0)
    assert clock.now_ns() == 100 * s + 180_000_000
    clock.offer(1100 * s, 1.0)  # one forged tick 1000 s ahead
    assert clock.now_ns() < 101 * s and clock.refused_jumps == 1
    clock.offer(100 * s + 200_000_000, 1.0)  # the real ticks go on: the jump is forgotten
    assert clock.now_ns() == 100 * s + 200_000_000
    clock.offer(1100 * s, 1.0)
    clock.offer(1100 * s + 20_000_000, 1.0)  # a timeline that really jumped: followed
    assert clock.now_ns() == 1100 * s + 20_000_000
    # the simulator restarts at t = 0: after a run of consistent ticks the clock follows it,
    # and a sleeper waiting for a time of the old epoch wakes instead of waiting ~1100 s
    stop, woke = threading.Event(), threading.Event()

    def sleeper() -> None:
        clock.sleep_until_ns(1101 * s, stop)
        woke.set()

    th = threading.Thread(target=sleeper, daemon=True)
    th.start()
    for i in range(BusClock.RESTART_TICKS - 1):
        clock.offer(i * 20_000_000, 1.0)
        assert clock.now_ns() > 1000 * s  # not yet: a few stray old ticks never reset it
    clock.offer(BusClock.RESTART_TICKS * 20_000_000, 1.0)
    assert clock.now_ns() == BusClock.RESTART_TICKS * 20_000_000 and clock.epoch == 1
    assert woke.wait(2.0)
    stop.set()


def test_a_running_service_rejects_messages_from_the_far_future(motion_service: Any) -> None:
    import time

    router_bus, svc = motion_service
    rt: Runtime = svc.rt
    key = rt.keys.velocity_cmd()
    ahead_ns = time.time_ns() + 3600 * 1_000_000_000  # an hour ahead of the wall clock
    forged = {**STAMP, "capture_ns": ahead_ns, "publish_ns": ahead_ns}
    payload = json.dumps({**forged, "surge_mps": 1.5, "sway_mps": 0.0, "yaw_rate_radps": 0.0})
    received, rejected = rt.bus.counters.received[key], rt.bus.counters.rejected[key]
    put_raw(router_bus, key, payload.encode())
    # wait for the rejection itself: a late message of an earlier test may be counted first
    # (and for its count as received, which the bus makes last, after the verdict)
    assert wait_for(
        lambda: (
            rt.bus.counters.rejected[key] > rejected and rt.bus.counters.received[key] > received
        ),
        5,
    )
    assert "s in the future of this clock" in rt.bus.counters.last_error


def test_a_stamp_no_clock_can_hold_is_refused_by_name(motion_service: Any) -> None:
    router_bus, svc = motion_service
    rt: Runtime = svc.rt
    key = rt.keys.velocity_cmd()
    huge = {**STAMP, "capture_ns": 2**80, "publish_ns": 2**80}
    payload = json.dumps({**huge, "surge_mps": 1.5, "sway_mps": 0.0, "yaw_rate_radps": 0.0})
    rejected = rt.bus.counters.rejected[key]
    put_raw(router_bus, key, payload.encode())
    assert wait_for(lambda: rt.bus.counters.rejected[key] > rejected, 5)
    assert "capture_ns" in rt.bus.counters.last_error


def test_an_oversized_payload_is_dropped_unread(motion_service: Any) -> None:
    router_bus, svc = motion_service
    rt: Runtime = svc.rt
    key = rt.keys.velocity_cmd()
    rejected = rt.bus.counters.rejected[key]
    put_raw(router_bus, key, b"{" + b" " * (3 * 1024 * 1024) + b"}")  # 3 MB for a command
    assert wait_for(lambda: rt.bus.counters.rejected[key] > rejected, 15)
    assert "over the limit" in rt.bus.counters.last_error
    assert svc.thread.is_alive()


def test_a_subscription_undeclared_takes_no_more_and_the_others_go_on(make_bus: Any) -> None:
    """A client sharing a session (the bench's mission on the router's) leaves it as it found
    it: its subscriptions undeclared, the session's own still served."""
    from swarmdock.schemas import messages as m

    pub, sub = make_bus(), make_bus()
    mine = sub.subscribe(m.ClockTick, "t/unsub/a", latest_only=False)
    theirs = sub.subscribe(m.ClockTick, "t/unsub/a", latest_only=False)
    tick = pub.publisher("t/unsub/a", latest_only=False)
    stamp = {"sender_id": "t/x", "capture_ns": 0, "publish_ns": 0}
    got: list[Any] = []
    assert wait_for(
        lambda: (
            tick.put(m.ClockTick(**stamp, sim_time_ns=1, speed=1.0))
            or bool(got.extend(mine.take()))
            or bool(got)
        ),
        10,
    )
    sub.unsubscribe(mine)
    sub.unsubscribe(mine)  # twice: nothing more to do
    tick.put(m.ClockTick(**stamp, sim_time_ns=2, speed=1.0))
    later: list[int] = []
    assert wait_for(
        lambda: bool(later.extend(r.message.sim_time_ns for r in theirs.take())) or 2 in later,
        10,
    )
    # the one put after it was undeclared never reached it (earlier ones may still be queued)
    assert 2 not in [r.message.sim_time_ns for r in mine.take()]


def test_each_key_has_its_own_payload_limit(make_bus: Any) -> None:
    """A command key takes a few KB, a data-log key megabytes: 10 KB is too much for the one,
    fine for the other (a large command is dropped before it costs a decode)."""
    from swarmdock.runtime.bus import Bus
    from swarmdock.schemas import messages as m

    pub, sub = make_bus(), make_bus()
    assert isinstance(sub, Bus)
    cmds = sub.subscribe(m.VelocityCommand, "t/limit/cmd", latest_only=False)
    logs = sub.subscribe(m.DataLogChunk, "t/limit/log", latest_only=False)
    padded = b"{" + b" " * 10_000 + b"}"  # 10 KB, and not a valid message either way

    def put_until(key: str, arrived: Callable[[], bool]) -> bool:
        """A subscription reaches the router a moment after it is declared, and a put before
        that reaches nobody: put again until it has arrived."""

        def again() -> bool:
            if arrived():
                return True
            put_raw(pub, key, padded)
            return False

        return wait_for(again, 10, step_s=0.1)

    assert put_until("t/limit/cmd", lambda: sub.counters.rejected["t/limit/cmd"] > 0)
    assert "over the limit of 4096" in sub.counters.last_error
    # under its limit: read (and refused then, as no valid chunk)
    assert put_until("t/limit/log", lambda: len(logs._queue) > 0)
    assert logs.take() == [] and sub.counters.rejected["t/limit/log"] >= 1
    assert "DataLogChunk" in sub.counters.last_error
    assert cmds.take() == []


def test_the_health_command_says_running_or_not(motion_service: Any) -> None:
    _router_bus, svc = motion_service
    endpoint = svc.rt.settings.zenoh.connect[0]

    def health(service: str) -> subprocess.CompletedProcess[str]:
        cmd = [sys.executable, "-m", "swarmdock.tools", "health", service, "--mode", "client"]
        cmd += ["--connect", endpoint, "--vehicle", "fuzz", "--timeout", "2"]
        return subprocess.run(
            cmd,
            capture_output=True,
            text=True,
            timeout=60,
        )

    ok = health("motion")
    assert ok.returncode == 0 and ok.stdout.startswith("motion running"), ok.stderr
    missing = health("docking")
    assert missing.returncode == 1 and "no reply" in missing.stderr


def test_a_publisher_knows_whether_anyone_listens(make_bus: Any) -> None:
    """Work only a subscriber needs (the camera's JPEG copy) waits for one: ``matching`` is
    false until a subscriber on the key exists, and false again once it is gone."""
    pub, sub = make_bus(), make_bus()
    out = pub.publisher("t/matching/jpeg", latest_only=True)
    assert not out.matching()
    inbox = sub.session.declare_subscriber("t/matching/jpeg", lambda _sample: None)
    assert wait_for(out.matching, 10)
    inbox.undeclare()
    assert wait_for(lambda: not out.matching(), 10)


def test_only_a_waking_inbox_ends_the_loops_wait(make_bus: Any) -> None:
    """A status the service reads on its own period (``wakes=False``: a dock board at 10 Hz)
    does not end the loop's ``wait``; a message it acts on does, at once."""
    import threading
    import time

    pub, svc = make_bus(), make_bus()
    quiet = svc.subscribe(m.Heartbeat, "t/wakes/quiet", latest_only=False, wakes=False)
    loud = svc.subscribe(m.Heartbeat, "t/wakes/loud", latest_only=False)
    beat = m.Heartbeat(**STAMP, service="test", seq=0, state=m.ServiceState.RUNNING)
    for inbox, key in ((quiet, "t/wakes/quiet"), (loud, "t/wakes/loud")):
        out = pub.publisher(key, latest_only=False)
        assert wait_for(out.matching, 10)
        threading.Timer(0.3, out.put, (beat,)).start()
        # the quiet one sleeps the whole 3 s; the loud one's 30 s end at its arrival (a loaded
        # machine may take seconds to deliver it: a shorter bound failed now and then in CI)
        timeout_s = 3.0 if inbox is quiet else 30.0
        t0 = time.monotonic()
        svc.wait(timeout_s)
        waited = time.monotonic() - t0
        assert wait_for(lambda inbox=inbox: inbox.pending() > 0, 10)  # it arrived either way
        if inbox is quiet:
            assert waited >= 2.9, waited  # slept through it
        else:
            assert waited < 25.0, waited  # woken by it


def test_a_bus_closes_while_another_thread_is_publishing_on_it(make_bus: Any) -> None:
    """A service stops (its bus closes) while a thread of its own still puts. Undeclaring a
    publisher that a put holds raised ``RuntimeError: Already borrowed`` (zenoh-python), so
    close failed and left the session open: 40 of 40 tries before stop 48, and once in the
    suite's teardown. Now close waits the put out, and the thread's later puts are dropped."""
    import threading
    import time

    listener = make_bus()
    inbox = listener.subscribe(m.Heartbeat, "t/closing", latest_only=False)
    beat = m.Heartbeat(**STAMP, service="test", seq=0, state=m.ServiceState.RUNNING)
    for _ in range(3):
        bus = make_bus()
        out = bus.publisher("t/closing", latest_only=False)
        assert wait_for(out.matching, 10)
        stop, errors = threading.Event(), []

        def spin(out: Any = out, stop: threading.Event = stop, errors: list[str] = errors) -> None:
            while not stop.is_set():
                try:
                    out.put(beat)
                except Exception as exc:  # whatever it was, the test reports it
                    errors.append(repr(exc))
                    return

        thread = threading.Thread(target=spin)
        thread.start()
        assert wait_for(lambda: inbox.pending() > 0, 10)  # the puts are flowing
        time.sleep(0.02)
        bus.close()  # raised before
        assert bus.session.is_closed()
        time.sleep(0.02)  # the thread goes on putting on the closed bus
        stop.set()
        thread.join(10)
        assert not thread.is_alive() and errors == []
        inbox.take()  # the next round's puts are its own


def test_services_of_one_process_share_a_session_and_leave_it_one_by_one(router: str) -> None:
    """Composition: buses with the same Zenoh settings share one session (what one publishes
    reaches the other inside it); a bus that closes undeclares only its own entities, so the
    others keep talking; other settings (another identity) get a session of their own."""
    from swarmdock.runtime.connect import SharedSessions, connect

    settings = ZenohSettings(mode="client", connect=[router])
    shared = SharedSessions()
    hue, fusion, docking = (connect(zenoh=settings, shared=shared) for _ in range(3))
    # another identity's settings (here only another lease) make another session
    another = settings.model_copy(update={"extra": {"transport/link/tx/lease": "10001"}})
    other = connect(zenoh=another, shared=shared)
    try:
        assert hue.session is fusion.session is docking.session is not other.session
        assert len(shared) == 2
        inbox = fusion.subscribe(m.Heartbeat, "t/shared/hb", latest_only=False)
        far = other.subscribe(m.Heartbeat, "t/shared/far", latest_only=False)
        out = hue.publisher("t/shared/hb", latest_only=False)
        out_far = hue.publisher("t/shared/far", latest_only=False)
        assert wait_for(out_far.matching, 10)  # the other session's subscription came round
        beat = m.Heartbeat(**STAMP, service="hue", seq=1, state=m.ServiceState.RUNNING)
        out.put(beat)
        out_far.put(beat)
        assert wait_for(lambda: inbox.pending() == 1 and far.pending() == 1, 10)
        hue.close()  # the publisher leaves: its declaration goes, the session stays
        assert not hue.session.is_closed()
        late = docking.publisher("t/shared/hb", latest_only=False)
        late.put(beat.model_copy(update={"seq": 2}))
        assert wait_for(lambda: inbox.pending() == 2, 10)
        assert [r.message.seq for r in inbox.take()] == [1, 2]
    finally:
        for bus in (hue, fusion, docking, other):
            bus.close()
        shared.close()
    assert hue.session.is_closed() and other.session.is_closed()


def test_a_local_first_publisher_reaches_each_subscriber_once_in_the_session_and_beyond(
    router: str,
) -> None:
    """``local_first`` on a shared session: two publishers (the session's own subscribers, then
    everyone else's) and still one copy of each message and of each raw frame (in shared
    memory) for a subscriber in the session and one in another session; on a session of its
    own it is one publisher as before."""
    import time

    import numpy as np

    from swarmdock.runtime.connect import SharedSessions, connect
    from swarmdock.runtime.frames import decode_image

    from .conftest import frame_header

    settings = ZenohSettings(mode="client", connect=[router])
    shared = SharedSessions()
    hue, fusion = (connect(zenoh=settings, shared=shared) for _ in range(2))
    far = connect(zenoh=settings)  # another process's, as the network's
    try:
        near_in = fusion.subscribe(m.Heartbeat, "t/lf/hb", latest_only=False)
        far_in = far.subscribe(m.Heartbeat, "t/lf/hb", latest_only=False)
        near_frames = fusion.subscribe(m.FrameHeader, "t/lf/rgb", latest_only=False, frames=True)
        far_frames = far.subscribe(m.FrameHeader, "t/lf/rgb", latest_only=False, frames=True)
        # declared after the others on the same link: once it hears, they have come round
        far_probe = far.subscribe(m.Heartbeat, "t/lf/probe", latest_only=False)
        out = hue.publisher("t/lf/hb", latest_only=False, local_first=True)
        frames = hue.publisher("t/lf/rgb", latest_only=False, local_first=True, shared_memory=True)
        probe = hue.publisher("t/lf/probe", latest_only=False)
        beat = m.Heartbeat(**STAMP, service="hue", seq=0, state=m.ServiceState.RUNNING)
        assert wait_for(lambda: (probe.put(beat), far_probe.pending() > 0)[1], 10)
        for seq in range(1, 6):
            out.put(beat.model_copy(update={"seq": seq}))
        image = np.arange(480 * 640 * 3, dtype=np.uint32).astype(np.uint8).reshape(480, 640, 3)
        header = frame_header(encoding=m.ImageEncoding.BGR8, seq=7)
        frames.put_frame(header, image.tobytes())
        assert wait_for(lambda: near_in.pending() >= 5 and far_in.pending() >= 5, 10)
        assert wait_for(lambda: near_frames.pending() >= 1 and far_frames.pending() >= 1, 10)
        time.sleep(0.3)  # a duplicate, were there one, has had time to come
        assert [r.message.seq for r in near_in.take()] == [1, 2, 3, 4, 5]
        assert [r.message.seq for r in far_in.take()] == [1, 2, 3, 4, 5]
        for inbox in (near_frames, far_frames):
            got = inbox.take()
            assert len(got) == 1 and got[0].message.seq == 7
            assert np.array_equal(decode_image(got[0].message, got[0].payload), image)
        alone = far.publisher("t/lf/alone", latest_only=True, local_first=True)
        assert alone._local is None  # its session is its own: nothing to reach first
    finally:
        for bus in (hue, fusion, far):
            bus.close()
        shared.close()


def test_a_service_thread_takes_its_niceness_and_its_threads_inherit_it() -> None:
    """``nice``: the calling thread's own (Linux schedules threads), not the process's."""
    import logging
    import threading

    from swarmdock.runtime.service import set_thread_nice

    seen: dict[str, int] = {}

    def service() -> None:
        assert set_thread_nice(7, logging.getLogger("test"))
        seen["service"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
        child = threading.Thread(
            target=lambda: seen.update(
                child=os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
            )
        )
        child.start()
        child.join()

    before = os.getpriority(os.PRIO_PROCESS, 0)
    t = threading.Thread(target=service)
    t.start()
    t.join()
    assert seen == {"service": 7, "child": 7}
    assert os.getpriority(os.PRIO_PROCESS, 0) == before  # the main thread is untouched


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs to pin to one")
def test_a_service_runs_on_the_cpus_it_is_given_and_its_threads_with_it(
    router: str, run_service: Any
) -> None:
    """``cpus``: the service's thread and the threads it starts run only there (Zenoh's own
    too when its session is the process's first: not so in this test process); a CPU the host
    lacks is said and the service runs unpinned."""
    import threading

    def idle(_settings: Any, rt: Runtime) -> None:
        rt.stop.wait()

    cpu = max(os.sched_getaffinity(0))
    before = os.sched_getaffinity(0)
    pinned = run_service("hue", client_settings(MotionSettings, router, cpus=[cpu]), idle)
    assert pinned.rt is not None and pinned.rt.detail["cpus"] == [cpu]
    # the threads it started (its own, its heartbeat, its status queries) are there
    mine = threading.get_native_id()
    others = [
        int(t)
        for t in os.listdir(f"/proc/{os.getpid()}/task")
        if int(t) != mine and os.sched_getaffinity(int(t)) == {cpu}
    ]
    assert len(others) >= 3, others
    assert os.sched_getaffinity(0) == before  # the caller's thread is untouched
    lacking = run_service("nn", client_settings(MotionSettings, router, cpus=[4096]), idle)
    assert lacking.rt is not None and lacking.rt.detail["cpus"] == sorted(before)
    with pytest.raises(ValueError, match="0 or more"):
        MotionSettings(cpus=[-1])
