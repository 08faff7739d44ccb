"""A lab for the multi-process swarm tests and ``swarmdock faults``: routers joined through a TCP link that can be cut
(a real byte-forwarding proxy, so a partition is a real one: the link closes and Zenoh sees it),
broker and aMussel service processes, and a stand-in for the aPads' docking services and GPS
(the real docking service needs the full simulator; the broker talks to it only through the
mission API, which this answers as the swarm-level world does)."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from swarmdock.runtime.bus import Bus, open_session
from swarmdock.runtime.settings import ZenohSettings
from swarmdock.schemas import messages as m
from swarmdock.schemas.codec import decode
from swarmdock.schemas.keys import Keys
from swarmdock.tools.launcher import free_port


class CutLink:
    """A TCP forwarder from a local port to ``target_port``; :meth:`cut` closes every
    connection and refuses new ones until :meth:`heal`."""

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self.port = free_port()
        self._server = socket.create_server(("127.0.0.1", self.port))
        self._server.settimeout(0.2)
        self._open = True
        self._conns: list[socket.socket] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        threading.Thread(target=self._accept, daemon=True).start()

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self._server.accept()
            except OSError:
                continue
            if not self._open:
                client.close()
                continue
            try:
                upstream = socket.create_connection(("127.0.0.1", self.target_port), timeout=2)
            except OSError:
                client.close()
                continue
            with self._lock:
                self._conns += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while True:
                data = src.recv(65536)
                if not data:
                    break
                dst.sendall(data)
        for s in (src, dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)

    def cut(self) -> None:
        self._open = False
        with self._lock:
            conns, self._conns = self._conns, []
        for s in conns:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()

    def heal(self) -> None:
        self._open = True

    def close(self) -> None:
        self.cut()
        self._stop.set()
        self._server.close()


NO_GOSSIP = {"scouting/gossip/enabled": "false"}  # links go only where the test says


def router(connect: list[str] | None = None) -> tuple[Bus, str]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = Bus(
        open_session(
            ZenohSettings(mode="router", listen=[endpoint], connect=connect or [], extra=NO_GOSSIP)
        )
    )
    return bus, endpoint


def client(endpoint: str) -> Bus:
    return Bus(open_session(ZenohSettings(mode="client", connect=[endpoint], extra=NO_GOSSIP)))


def spawn(
    service: str,
    endpoint: str,
    vehicle: str,
    ns: str,
    log: Path,
    *,
    wrap: tuple[str, ...] = (),
    **sets: Any,
) -> subprocess.Popen[bytes]:
    """``service`` as a client of ``endpoint``, each setting JSON-encoded; ``wrap`` goes before
    the command (``ip netns exec <host>``: the process runs on another host)."""
    cmd = [
        *wrap,
        sys.executable,
        "-m",
        "swarmdock.tools",
        service,
        "--mode",
        "client",
        "--connect",
        endpoint,
        "--namespace",
        ns,
        "--vehicle",
        vehicle,
        "--set",
        f"zenoh.extra={json.dumps(NO_GOSSIP)}",
    ]
    for k, v in sets.items():
        cmd += ["--set", f"{k}={json.dumps(v)}"]
    out = open(log, "ab")  # noqa: SIM115 - the process owns it
    return subprocess.Popen(
        cmd, stdout=out, stderr=subprocess.STDOUT, env={**os.environ, "RERUN_ANALYTICS": "0"}
    )


def kill(proc: subprocess.Popen[bytes], sig: int = 9) -> None:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


def wait_for(what: str, cond: Callable[[], Any], timeout_s: float = 30.0) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = cond()
        if got:
            return got
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def alive(bus: Bus, ns: str, service: str = "broker") -> set[str]:
    try:
        replies = bus.session.liveliness().get(f"{ns}/@alive/*/{service}", timeout=1.0)
        return {str(r.ok.key_expr).split("/")[2] for r in replies if r.ok is not None}
    except Exception:
        return set()


def table(bus: Bus, ns: str, vehicle: str) -> dict[str, m.RequestEvent]:
    try:
        t = bus.request(Keys(ns, vehicle).requests(), m.RequestTable, timeout_s=2.0)
    except Exception:
        return {}
    return {e.request_id: e for e in t.requests}


def state_of(bus: Bus, ns: str, vehicle: str, rid: str) -> m.RequestState | None:
    """One broker's state of one request (None: unknown to it, or no answer)."""
    e = table(bus, ns, vehicle).get(rid)
    return e.state if e is not None else None


def status(bus: Bus, ns: str, vehicle: str) -> m.ServiceStatus:
    return bus.request(Keys(ns, vehicle).service_status("broker"), m.ServiceStatus, timeout_s=3.0)


def claim(bus: Bus, ns: str, vehicle: str, request_id: str) -> m.ClaimReply:
    cmd = m.ClaimCommand(sender_id="operator", capture_ns=0, publish_ns=0, request_id=request_id)
    return bus.request(Keys(ns, vehicle).claim_cmd(), m.ClaimReply, cmd, timeout_s=10.0)


def request(bus: Bus, ns: str, amussel: str, rid: str, soc: float = 0.2) -> m.DockingRequest:
    req = m.DockingRequest(
        sender_id=f"{amussel}/agent",
        capture_ns=time.time_ns(),
        publish_ns=time.time_ns(),
        request_id=rid,
        amussel_id=amussel,
        battery_soc=soc,
        north_m=10.0,
        east_m=10.0,
        hours_to_empty=5.0,
    )
    # an advanced publisher with history: a broker that joins later still gets it
    bus.publisher(Keys(ns, "apad1").docking_request(amussel), latest_only=False, history=1).put(req)
    return req


class Vehicles:
    """Stand-in for the docking services and GPS of several aPads, and one aMussel's status:
    a goto arrives and a dock command docks after ``dock_s`` each; the docked aMussel charges to
    full in ``charge_s``. ``late_s``: after an undock, statuses of the docked aMussel keep
    arriving this long (sent before the undock, delivered after it, as over a slow link)."""

    def __init__(
        self,
        bus: Bus,
        ns: str,
        amussel: str,
        *,
        dock_s: float = 0.3,
        charge_s: float = 1.0,
        apads: tuple[str, ...] = ("apad1", "apad2"),
        late_s: float = 0.0,
    ) -> None:
        self.bus, self.ns, self.amussel = bus, ns, amussel
        self.keys = Keys(ns, "apad1")
        self.commands: list[tuple[str, m.DockingCommand]] = []
        self.gps_for: set[str] = set()
        self.docked: tuple[str, int, float] | None = None  # (aPad, dock, since)
        self.dock_s, self.charge_s, self.late_s = dock_s, charge_s, late_s
        self._late: tuple[float, tuple[str, int, float]] | None = None  # (until, docked)
        self._pending: list[tuple[float, str, int]] = []
        self._arrive: list[tuple[float, str]] = []  # a goto's arrival (no motion modelled)
        self._stop = threading.Event()
        for a in apads:
            bus.serve(Keys(ns, a).docking_command(), self._on_command)
        self._t = threading.Thread(target=self._loop, daemon=True)
        self._t.start()

    def _stamp(self, sender: str) -> dict[str, Any]:
        t = time.time_ns()
        return {"sender_id": sender, "capture_ns": t, "publish_ns": t}

    def _on_command(self, payload: bytes) -> m.DockingReply:
        cmd = decode(m.DockingCommand, payload)
        apad = cmd.sender_id.split("/")[0]
        self.commands.append((apad, cmd))
        ok, why = True, ""
        if cmd.action == m.DockingAction.DOCK:
            if self.docked is not None:
                ok, why = False, f"{self.amussel} is already docked to {self.docked[0]}"
            else:
                self._pending.append((time.monotonic() + self.dock_s, apad, cmd.dock_index or 0))
        elif cmd.action == m.DockingAction.GOTO:
            self._arrive.append((time.monotonic() + self.dock_s, apad))
        elif cmd.action == m.DockingAction.UNDOCK and self.docked and self.docked[0] == apad:
            self.bus.put(
                self.keys.docking_event(vehicle_id=apad),
                m.DockingEvent(
                    **self._stamp(f"{apad}/docking"),
                    kind=m.DockingEventKind.UNDOCKED,
                    phase=m.DockingPhase.IDLE,
                    dock_index=self.docked[1],
                    amussel_id=self.amussel,
                ),
            )
            if self.late_s > 0:
                self._late = (time.monotonic() + self.late_s, self.docked)
            self.docked = None
        return m.DockingReply(
            **self._stamp(f"{apad}/docking"),
            ok=ok,
            code=m.ReplyCode.OK if ok else m.ReplyCode.BUSY,
            message=why,
        )

    def _loop(self) -> None:
        while not self._stop.wait(0.1):
            try:
                self._once()
            except Exception:  # the test is tearing the buses down
                return

    def _once(self) -> None:
        if True:
            now = time.monotonic()
            for due, apad in list(self._arrive):
                if due <= now:
                    self._arrive.remove((due, apad))
                    self.bus.put(
                        self.keys.docking_event(vehicle_id=apad),
                        m.DockingEvent(
                            **self._stamp(f"{apad}/docking"),
                            kind=m.DockingEventKind.ARRIVED,
                            phase=m.DockingPhase.GOTO,
                        ),
                    )
            for due, apad, dock in list(self._pending):
                if due <= now:
                    self._pending.remove((due, apad, dock))
                    self.docked = (apad, dock, now)
                    self.bus.put(
                        self.keys.docking_event(vehicle_id=apad),
                        m.DockingEvent(
                            **self._stamp(f"{apad}/docking"),
                            kind=m.DockingEventKind.DOCKED,
                            phase=m.DockingPhase.GRASP,
                            dock_index=dock,
                            amussel_id=self.amussel,
                        ),
                    )
            for apad in list(self.gps_for):
                self.bus.put(
                    self.keys.gps(vehicle_id=apad),
                    m.GpsFix(**self._stamp(f"{apad}/motion"), north_m=0.0, east_m=0.0, std_m=0.02),
                )
            soc = 0.2
            docked_to = None
            seen = self.docked
            if seen is None and self._late is not None and now < self._late[0]:
                seen = self._late[1]  # a status from before the undock, late
            if seen is not None:
                apad, dock, since = seen
                docked_to = apad
                soc = min(1.0, 0.2 + 0.8 * (now - since) / self.charge_s)
                self.bus.put(
                    self.keys.charge_status(dock, vehicle_id=apad),
                    m.ChargeStatus(
                        **self._stamp(f"{apad}/charger"),
                        dock_index=dock,
                        latch=m.LatchState.CLOSED,
                        charging=soc < 1.0,
                        coil_voltage_v=12.0,
                        coil_current_a=0.5,
                        amussel_id=self.amussel,
                    ),
                )
            self.bus.put(
                self.keys.amussel_status(self.amussel),
                m.AMusselStatus(
                    **self._stamp(f"{self.amussel}/agent"),
                    amussel_id=self.amussel,
                    mode=m.AMusselMode.DOCKED if docked_to else m.AMusselMode.SURFACE,
                    battery_soc=soc,
                    battery_voltage_v=3.8,
                    north_m=10.0,
                    east_m=10.0,
                    docked_to=docked_to,
                    charging=docked_to is not None,
                    hours_to_empty=5.0,
                ),
            )

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
