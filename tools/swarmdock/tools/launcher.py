"""Start a whole vehicle's services as separate processes around an embedded Zenoh router.

The router is a Zenoh session in ``router`` mode inside the launcher process (nothing to install
or start by hand); every service is a client of it. Children die with the launcher (Linux
``PR_SET_PDEATHSIG``), and stopping sends SIGTERM, then SIGKILL to any that linger, so no stray
process is ever left behind.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from swarmdock.runtime import settings as settings_mod
from swarmdock.runtime.bus import Bus
from swarmdock.runtime.clock import Clock
from swarmdock.runtime.connect import connect, swarm_clock
from swarmdock.runtime.errors import BusError, ClockError
from swarmdock.runtime.log import setup
from swarmdock.runtime.settings import TlsSettings, ZenohSettings
from swarmdock.schemas.errors import KeyError_, SwarmdockError
from swarmdock.schemas.keys import Keys
from swarmdock.schemas.messages import ServiceState, ServiceStatus
from swarmdock.tools import wiring as wiring_mod
from swarmdock.tools.cli import COMMANDS
from swarmdock.tools.errors import StackError, WiringError
from swarmdock.tools.mission import MissionClient, MissionError
from swarmdock.tools.prefork import ForkedProcess, Preforker, PreforkError, die_with_parent
from swarmdock.tools.wiring import Wiring

#: the shore identity the launcher's mission client uses in secure mode
OPERATOR = "operator"


def sim_wiring() -> Wiring:
    """The simulated aPad (``vehicles/apad-sim.toml``)."""
    return wiring_mod.load(wiring_mod.SIM_WIRING)


def real_wiring() -> Wiring:
    """The real aPad (``vehicles/apad-real.toml``): no simulator, wall clock, real drivers."""
    return wiring_mod.load(wiring_mod.REAL_WIRING)


def on_wall_clocks(wiring: Wiring, sim_args: list[str]) -> tuple[Wiring, list[str]]:
    """The simulated vehicle as the real one runs: every service on its own wall clock, the
    simulator stamping its world in wall time (real time only: the simulator refuses
    otherwise)."""
    return wiring.model_copy(update={"clock": "wall"}), [*sim_args, "--set", "world_epoch=wall"]


#: routers tried on ports picked afresh before a stack gives up (see :meth:`Stack.start`)
PORT_ATTEMPTS = 5


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class RestartPolicy:
    """When to restart a service that exited: after ``initial_s``, doubling up to ``max_s`` for
    each exit in a row; give up after ``max_restarts`` exits within ``window_s`` (a service that
    keeps dying is reported, not restarted forever)."""

    initial_s: float = 1.0
    max_s: float = 30.0
    window_s: float = 120.0
    max_restarts: int = 5
    exits: dict[str, list[float]] = field(default_factory=dict)

    def on_exit(self, service: str, now_s: float) -> float | None:
        """Seconds to wait before restarting ``service`` (None: give up)."""
        recent = [t for t in self.exits.get(service, []) if now_s - t <= self.window_s]
        recent.append(now_s)
        self.exits[service] = recent
        if len(recent) > self.max_restarts:
            return None
        return min(self.max_s, self.initial_s * 2.0 ** (len(recent) - 1))


#: what every service process of a stack gets in its environment beside the caller's
STACK_ENV = {"RERUN_ANALYTICS": "0"}


def stack_env(extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """A stack's service processes' environment: the caller's, :data:`STACK_ENV`, ``extra``."""
    return {**os.environ, **STACK_ENV, **(extra or {})}


class Stack:
    """An embedded router plus one process per service of a wiring file (or some of them)."""

    def __init__(
        self,
        wiring: Wiring,
        *,
        services: Sequence[str] | None = None,
        namespace: str = "swarmdock",
        vehicle_id: str = "apad1",
        port: int = 0,
        service_args: dict[str, list[str]] | None = None,
        secure: Path | None = None,
        state_dir: Path | None = None,
        common_args: Sequence[str] = (),
        log_dir: Path | None = None,
        env: dict[str, str] | None = None,
        listen: Sequence[str] = (),
        join: Sequence[str] = (),
        voters: Sequence[str] = (),
        config: Path | None = None,
        prefork: Preforker | None = None,
        logs_kept: bool = True,
    ) -> None:
        self.wiring = wiring
        #: whether ``log_dir`` outlives the stack (an error names its files only then)
        self.logs_kept = logs_kept
        #: warm starts: processes forked from an interpreter that has imported the services
        #: (when the environment is the zygote's; others start as usual)
        self.prefork = prefork
        #: more endpoints for the vehicle's router (e.g. tcp/0.0.0.0:7447 for the WiFi) and
        #: other vehicles' / the shore's routers to join (router to router, as over WiFi)
        self.listen_extra = list(listen)
        self.join = list(join)
        unknown = [s for s in services or () if s not in wiring.services]
        if unknown:
            raise WiringError(
                f"{wiring.name} has no service {', '.join(unknown)} "
                f"(it has {', '.join(wiring.services)})"
            )
        self.services = list(services or wiring.services)
        self.keys = Keys(namespace, vehicle_id)
        self.port = port or free_port()
        #: the port was picked here (free a moment ago): the router may take another one
        self._picked_port = not port
        #: a certificate folder (scripts/make-certs): TLS with mutual authentication for every
        #: link, and the router's access control generated from the wiring
        self.secure = secure
        self.endpoint = f"{'tls' if secure else 'tcp'}/127.0.0.1:{self.port}"
        if secure is not None:
            names = [wiring_mod.identity(vehicle_id, n) for n in ["router", *self.services]] + [
                OPERATOR
            ]
            missing = [n for n in names if not (secure / f"{n}.pem").is_file()]
            if missing or not (secure / "ca.pem").is_file():
                raise WiringError(
                    f"{secure}: no certificate for {', '.join(missing) or 'the CA'}; create them "
                    f"with scripts/make-certs {secure} {' '.join(names)}"
                )
        self.clock = wiring.clock
        #: a vehicle file (``[services.<name>]`` sections) every service reads; what it sets
        #: replaces the wiring's settings for that service
        self.config = config
        self.sections = vehicle_sections(config) if config is not None else {}
        self.service_args = wiring.service_args(
            skip={k: v.keys() for k, v in self.sections.items()}
        )
        #: where services keep what must survive a restart (docking's SQLite file)
        self.state_dir = state_dir
        if state_dir is not None and "docking" in wiring.services:
            path = state_dir / f"docking-{vehicle_id}.sqlite"
            self.service_args["docking"] = [
                *self.service_args.get("docking", []),
                "--set",
                f"state_path={path}",
            ]
        if state_dir is not None and "broker" in wiring.services:
            self.service_args["broker"] = [
                *self.service_args.get("broker", []),
                "--set",
                f'ledger="{state_dir / f"broker-{vehicle_id}.sqlite"}"',
            ]
        #: the swarm's voters (vehicle ids): their routers are members in a secure router's ACL
        self.voters = list(voters)
        if voters and "broker" in wiring.services:
            self.service_args["broker"] = [
                *self.service_args.get("broker", []),
                "--set",
                json_assignment("voters", list(voters)),
            ]
        for name, extra in (service_args or {}).items():  # later --set wins
            self.service_args[name] = [*self.service_args.get(name, []), *extra]
        self.common_args = list(common_args)
        self.log_dir = log_dir
        self.env = env
        self.procs: dict[str, subprocess.Popen[bytes] | ForkedProcess] = {}
        self.restarts: dict[str, int] = {}
        self._restart_at: dict[str, float] = {}
        self._logs: list[IO[bytes]] = []
        self.bus: Bus | None = None

    @property
    def units(self) -> dict[str, list[str]]:
        """The processes, in start order: a service alone, or the services its wiring groups
        into one process (``process = "<name>"``)."""
        out: dict[str, list[str]] = {}
        for service in self.services:
            out.setdefault(self.wiring.services[service].process or service, []).append(service)
        return out

    def unit_of(self, service: str) -> str:
        return self.wiring.services[service].process or service

    def unit_command(self, unit: str) -> list[str]:
        services = self.units[unit]
        if len(services) == 1 and services[0] == unit:
            return [sys.executable, "-m", "swarmdock.tools", *self.command(unit)]
        argv = [sys.executable, "-m", "swarmdock.tools", "host"]
        for i, service in enumerate(services):
            argv += (["--"] if i else []) + self.command(service)
        return argv

    def command(self, service: str) -> list[str]:
        """``service`` and its arguments (the program name is the unit's)."""
        return [
            service,
            "--mode",
            "client",
            "--connect",
            self.endpoint,
            "--namespace",
            self.keys.namespace,
            "--vehicle",
            self.keys.vehicle_id,
            "--clock",
            self.wiring.services[service].clock or self.clock,
            *self.common_args,
            *(["--config", str(self.config)] if self.config is not None else []),
            *self._tls_args(service),
            *self.service_args.get(service, []),
        ]

    def tls(self, name: str) -> TlsSettings | None:
        """The TLS identity ``name`` (a service, "router" or the operator) in secure mode."""
        if self.secure is None:
            return None
        cn = name if name == OPERATOR else wiring_mod.identity(self.keys.vehicle_id, name)
        return TlsSettings(
            root_ca=self.secure / "ca.pem",
            certificate=self.secure / f"{cn}.pem",
            private_key=self.secure / f"{cn}.key",
        )

    def _tls_args(self, service: str) -> list[str]:
        t = self.tls(service)
        if t is None:
            return []
        return [
            a
            for field in ("root_ca", "certificate", "private_key")
            for a in ("--set", f"zenoh.tls.{field}={getattr(t, field)}")
        ]

    def start(self) -> None:
        acl = None
        if self.secure is not None:
            acl = self.secure / f"acl-{self.keys.vehicle_id}.json"
            doc = wiring_mod.access_control(
                self.wiring,
                namespace=self.keys.namespace,
                vehicle_id=self.keys.vehicle_id,
                operators=[OPERATOR],
                # the swarm's other members' routers may bring the swarm protocol in
                members=[f"{v}-router" for v in self.voters if v != self.keys.vehicle_id],
            )
            acl.write_text(json.dumps(doc, indent=2) + "\n")
        self.bus = bus = self._open_router(acl)
        self.watch = bus.watch_alive(self.keys.alive_all())
        for unit in self.units:
            self._spawn(unit)

    def _open_router(self, acl: Path | None) -> Bus:
        def router() -> ZenohSettings:
            return ZenohSettings(
                mode="router",
                listen=[self.endpoint, *self.listen_extra],
                connect=self.join,
                tls=self.tls("router"),
                access_control=acl,
            )

        for _ in range(PORT_ATTEMPTS - 1):
            try:
                return connect(zenoh=router())
            except BusError as exc:
                # a port found free when the stack was made can be taken before the router
                # binds it (by another connection's own port: trials run eight at a time)
                taken = "Address already in use" in str(exc) and f":{self.port}" in str(exc)
                if not (self._picked_port and taken):
                    raise
                self.port = free_port()
                self.endpoint = self.endpoint.rsplit(":", 1)[0] + f":{self.port}"
        return connect(zenoh=router())

    def _spawn(self, service: str) -> None:
        env = stack_env(self.env)
        argv = self.unit_command(service)
        if self.prefork is not None and self.prefork.matches(env):
            log = None
            if self.log_dir is not None:
                self.log_dir.mkdir(parents=True, exist_ok=True)
                log = str(self.log_dir / f"{service}.log")
            with contextlib.suppress(PreforkError):  # gone under us: started as usual below
                self.procs[service] = self.prefork.spawn(argv[3:], log=log)
                return
        out: Any = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            out = open(self.log_dir / f"{service}.log", "ab")  # noqa: SIM115 - closed in stop()
            self._logs.append(out)
        self.procs[service] = subprocess.Popen(
            argv,
            stdout=out,
            stderr=subprocess.STDOUT if out else None,
            preexec_fn=die_with_parent,
            env=env,
        )

    def restart(self, service: str, timeout_s: float = 8.0) -> None:
        """Stop ``service``'s process if it still runs (SIGTERM, then SIGKILL) and start it
        again (a hosted service restarts with the others of its process)."""
        service = self.unit_of(service) if service in self.wiring.services else service
        proc = self.procs[service]
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self._spawn(service)
        self.restarts[service] = self.restarts.get(service, 0) + 1

    def supervise(self, policy: RestartPolicy, now_s: float) -> list[str]:
        """Restart services that exited (after the policy's back-off); return what happened,
        one line each. A service the policy gives up on raises :class:`StackError`."""
        said = []
        for service, code in self.dead().items():
            if service in self._restart_at:
                if now_s >= self._restart_at[service]:
                    del self._restart_at[service]
                    self.restart(service)
                    said.append(f"restarted {service} (restart {self.restarts[service]})")
                continue
            wait_s = policy.on_exit(service, now_s)
            if wait_s is None:
                raise StackError(
                    f"service {service!r} exited with status {code} "
                    f"{policy.max_restarts + 1} times within {policy.window_s:.0f} s: giving up"
                )
            self._restart_at[service] = now_s + wait_s
            said.append(f"{service} exited with status {code}: restarting in {wait_s:.0f} s")
        return said

    def wait_alive(self, timeout_s: float = 60.0) -> list[str]:
        """Wait until every service holds its liveliness token; return those still missing."""
        deadline = time.monotonic() + timeout_s
        missing = list(self.services)
        while missing and time.monotonic() < deadline:
            for service in list(missing):
                if self.watch.wait_for(self.keys.alive(service), present=True, timeout_s=0.05):
                    missing.remove(service)
                elif self.procs[self.unit_of(service)].poll() is not None:
                    unit = self.unit_of(service)
                    raise StackError(
                        f"service {service!r} exited with status "
                        f"{self.procs[unit].returncode} during start-up"
                        + (
                            f" (see {self.log_dir / (unit + '.log')})"
                            if self.log_dir and self.logs_kept
                            else ""
                        )
                    )
        return missing

    def mission(
        self,
        *,
        clock_timeout_s: float = 10.0,
        clock: Clock | None = None,
        on_router: bool = False,
    ) -> MissionClient:
        """A mission client on its own session to this stack's router, on the swarm clock.

        ``clock``: the mission's clock instead (a lockstep trial sets it from its step
        replies, so the swarm clock's ~40 ticks a simulated second need not reach it);
        ``on_router``: on the router's own session in this process, not a session of its own
        (whose link to the router carried each message a second time); plain stacks only, a
        secure one's access control names the operator's session."""
        if on_router and (self.secure is not None or self.bus is None):
            raise ValueError(
                "a mission on the router's session: only on a started, plain stack (a secure "
                "one's access control would be bypassed)"
            )
        bus = (
            self.bus
            if on_router and self.bus is not None
            else connect(
                zenoh=ZenohSettings(mode="client", connect=[self.endpoint], tls=self.tls(OPERATOR))
            )
        )
        try:
            if clock is None:
                clock = swarm_clock(bus, self.keys, self.clock, timeout_s=clock_timeout_s)
        except ClockError:
            if not on_router:
                bus.close()
            raise
        mission = MissionClient(bus, self.keys, clock, owns_bus=not on_router)
        if "docking" in self.services:
            try:
                mission.wait_ready()
            except MissionError:
                mission.close()
                raise
        return mission

    def dead(self) -> dict[str, int]:
        return {n: code for n, p in self.procs.items() if (code := p.poll()) is not None}

    def stop(self, timeout_s: float = 8.0) -> dict[str, int]:
        """SIGTERM every service, SIGKILL the ones still there after ``timeout_s``."""
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        codes: dict[str, int] = {}
        for name, proc in self.procs.items():
            try:
                codes[name] = proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                codes[name] = proc.wait()
        for f in self._logs:
            f.close()
        if self.bus is not None:
            self.bus.close()
            self.bus = None
        return codes

    def __enter__(self) -> Stack:
        try:
            self.start()
        except BaseException:
            # __exit__ is not called when __enter__ raises: without this, a start that failed
            # half-way (a log folder it cannot create, a bad TLS file) left its router's session
            # and the services already spawned running, and the caller's process never exited
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


#: settings fields that pick a simulated driver, per hardware service
SIM_DRIVER_FIELDS = {
    "camera": ("driver", "pan_driver"),
    "motion": ("driver",),
    "charger": ("driver",),
}


def vehicle_sections(config: Path) -> dict[str, dict[str, Any]]:
    """The ``[services.<name>]`` sections of a vehicle file (``StackError`` if it is not one)."""
    try:
        return wiring_mod.vehicle_file(config)[1]
    except WiringError as exc:
        raise StackError(str(exc)) from None


def effective_settings(stack: Stack, service: str) -> Any:
    """What ``service`` will run with under ``stack`` (defaults < vehicle file < wiring
    settings < the stack's arguments), checked by the service's own settings model."""
    module, _, _ = COMMANDS[service].target.partition(":")
    model = importlib.import_module(module).SPEC.model
    args = stack.service_args.get(service, [])
    assignments = [args[i + 1] for i in range(len(args) - 1) if args[i] == "--set"]
    return settings_mod.load(
        model,
        file=stack.config,
        environ={},
        overrides=settings_mod.from_assignments(assignments),
        service=service,
    )


def check_vehicle(stack: Stack, *, real: bool, allow_sim_drivers: bool) -> list[str]:
    """Problems that must stop ``up`` before anything starts: a vehicle-file section no service
    of the wiring reads, settings a service would refuse, simulated drivers on a real vehicle."""
    problems = []
    if stack.config is not None:
        extra = sorted(set(stack.sections) - set(stack.wiring.services))
        if extra:
            problems.append(
                f"{stack.config}: [services.{extra[0]}]: no such service in {stack.wiring.name} "
                f"(it has {', '.join(stack.wiring.services)})"
            )
    for service in stack.services:
        if stack.config is None and not (real and service in SIM_DRIVER_FIELDS):
            continue
        try:
            settings = effective_settings(stack, service)
        except SwarmdockError as exc:
            problems.append(f"{service}: {exc}")
            continue
        for name in SIM_DRIVER_FIELDS.get(service, ()) if real else ():
            if getattr(settings, name, None) == "sim" and not allow_sim_drivers:
                problems.append(
                    f"{service}: {name}=sim on a real vehicle (the simulator's twin, not the "
                    "hardware); set the real driver, or pass --allow-sim-drivers"
                )
    return problems


def json_assignment(field: str, value: object) -> str:
    return f"{field}={json.dumps(value)}"


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock up",
        description="Start one vehicle's services, each its own process, around an embedded "
        "Zenoh router on 127.0.0.1. Ctrl-C stops them all.",
    )
    parser.add_argument(
        "--real",
        action="store_true",
        help="real hardware: the apad-real wiring (no simulator, wall clock, serial drivers)",
    )
    parser.add_argument(
        "--wiring",
        type=Path,
        help="a vehicle wiring file (default: the shipped apad-sim.toml, or apad-real.toml "
        "with --real); see `swarmdock wiring --help`",
    )
    parser.add_argument(
        "--services",
        nargs="+",
        metavar="NAME",
        help="start only these services of the wiring (default: all of them)",
    )
    parser.add_argument(
        "--secure",
        type=Path,
        metavar="CERTDIR",
        help="TLS with mutual authentication on every link and the router's access control "
        "generated from the wiring; CERTDIR holds ca.pem and <vehicle>-<service>.pem/.key for "
        "the router and each service (scripts/make-certs makes a test set)",
    )
    parser.add_argument(
        "--state-dir",
        type=Path,
        help="where services keep what must survive a restart (docking: dock occupancy, the "
        "attempt); default ./state with --real, none for the simulated vehicle",
    )
    parser.add_argument(
        "--restart",
        choices=("on-failure", "never"),
        default="on-failure",
        help="restart a service that exits, with back-off 1, 2, 4 ... 30 s, giving up after 5 "
        "exits in 120 s (default); never: stop the whole stack instead",
    )
    parser.add_argument(
        "--config",
        type=Path,
        metavar="VEHICLE.toml",
        help="a vehicle file: shared settings (vehicle_id, zenoh, ...) at the top and one "
        "[services.<name>] section per service (drivers, ports, camera mounting, calibration); "
        "every service reads it, and its values replace the wiring's. Checked before anything "
        "starts (exit 2 naming the problem)",
    )
    parser.add_argument(
        "--allow-sim-drivers",
        action="store_true",
        help="with --real: start even if a hardware service would use a simulated driver",
    )
    parser.add_argument(
        "--dashboard",
        nargs="?",
        type=int,
        const=9090,
        metavar="WEB_PORT",
        help="also start the operator dashboard, live: rerun's web viewer on WEB_PORT (default "
        "9090; the dashboard logs the URL to open), fed by gRPC on --dashboard-grpc-port",
    )
    parser.add_argument(
        "--dashboard-grpc-port",
        type=int,
        default=9876,
        metavar="PORT",
        help="the dashboard's gRPC port, for `rerun --connect` (default 9876)",
    )
    parser.add_argument("--port", type=int, default=7447, help="router TCP port (default 7447)")
    parser.add_argument(
        "--vehicle", help="vehicle id (default: the vehicle file's vehicle_id, else apad1)"
    )
    parser.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="another endpoint for this vehicle's router, e.g. tcp/0.0.0.0:7447 to be reached "
        "over the WiFi (repeatable; the default listens on 127.0.0.1 only)",
    )
    parser.add_argument(
        "--join",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="connect this vehicle's router to another vehicle's or the shore's router "
        "(repeatable): the swarm's routers joined as over WiFi",
    )
    parser.add_argument(
        "--swarm",
        metavar="ID,ID,...",
        help="the swarm's voters for the broker's claim quorum (the aPads' vehicle ids, "
        "optionally shore); default: this vehicle alone",
    )
    parser.add_argument("--namespace", default="swarmdock", help="swarm namespace")
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="simulation speed factor (sim only; default real time)",
    )
    parser.add_argument(
        "--wall-clock",
        action="store_true",
        help="the simulated vehicle with every service on its own wall clock, as on the real "
        "aPad: the simulator stamps its world in wall time and nobody follows the swarm "
        "clock's ticks (real time only: not with --speed, --real or --apads)",
    )
    parser.add_argument(
        "--apads",
        type=int,
        default=1,
        metavar="N",
        help="N > 1: a simulated swarm for development instead: N aPads on one water (apad1 .. "
        "apadN, each its own stack and router), plus the shore (voting broker, aMussels' "
        "agents), routers meshed as over WiFi; the shore router listens on --port",
    )
    args = parser.parse_args(argv)
    if args.wall_clock and (args.real or args.apads > 1 or args.speed != 1.0):
        parser.error(
            "--wall-clock runs one simulated vehicle in real time: not with --real, "
            "--apads or a --speed other than 1"
        )
    log = setup("launcher")
    if args.apads > 1:
        if args.dashboard is not None:
            parser.error("--dashboard starts one vehicle's dashboard; not with --apads")
        return _fleet_up(args, log)
    path = args.wiring or (wiring_mod.REAL_WIRING if args.real else wiring_mod.SIM_WIRING)
    try:
        vehicle = args.vehicle
        if vehicle is None and args.config is not None:
            doc = settings_mod.read_file(args.config)
            vehicle = str(doc.get("vehicle_id", "apad1"))
        wiring = wiring_mod.load(path)
        sim_args = ["--speed", str(args.speed)]
        if args.wall_clock:
            wiring, sim_args = on_wall_clocks(wiring, sim_args)
        if args.dashboard is not None:
            wiring = wiring_mod.with_dashboard(
                wiring, web_port=args.dashboard, grpc_port=args.dashboard_grpc_port
            )
        stack = Stack(
            wiring,
            services=[*args.services, *(["dashboard"] if args.dashboard is not None else [])]
            if args.services
            else None,
            namespace=args.namespace,
            vehicle_id=vehicle or "apad1",
            port=args.port,
            service_args={"sim": sim_args},
            secure=args.secure,
            state_dir=args.state_dir or (Path("state") if args.real else None),
            listen=args.listen,
            join=args.join,
            voters=[v for v in (args.swarm or "").split(",") if v],
            config=args.config,
        )
        problems = check_vehicle(stack, real=args.real, allow_sim_drivers=args.allow_sim_drivers)
    except SwarmdockError as exc:
        print(f"swarmdock up: {exc}", file=sys.stderr)
        return 2
    if problems:
        for line in problems:
            print(f"swarmdock up: {line}", file=sys.stderr)
        return 2
    services = stack.services
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    stack.start()
    log.info(
        f"router on {', '.join([stack.endpoint, *stack.listen_extra])}"
        + (f", joined to {', '.join(stack.join)}" if stack.join else "")
        + f"; starting {', '.join(services)}"
    )
    policy, status = RestartPolicy(), 0
    try:
        missing = stack.wait_alive(60.0)
        if missing:
            log.error(f"not alive after 60 s: {', '.join(missing)}")
            status = 1
        else:
            log.info("all services alive; Ctrl-C to stop")
        while not status and not stop.wait(0.5):
            if args.restart == "never":
                dead = stack.dead()
                if dead:
                    log.error(f"service(s) exited: {dead}; stopping the stack")
                    status = 1
                continue
            for line in stack.supervise(policy, time.monotonic()):
                (log.info if line.startswith("restarted") else log.warning)(line)
    except SwarmdockError as exc:
        log.error(str(exc))
        status = 1
    finally:
        codes = stack.stop()
        log.info(f"stopped: {codes}")
    return status


def _fleet_up(args: argparse.Namespace, log: Any) -> int:
    from swarmdock.tools.fleet import Fleet  # the fleet builds on this module's Stack

    try:
        fleet = Fleet(
            args.apads,
            namespace=args.namespace,
            speed=args.speed,
            state_dir=args.state_dir,
            shore_port=args.port,
        )
    except WiringError as exc:
        print(f"swarmdock up: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    status = 0
    policies = {id(st): RestartPolicy() for st in fleet.stacks}
    try:
        fleet.start()
        log.info(f"fleet: {fleet.describe()}")
        missing = fleet.wait_alive(120.0)
        if missing:
            log.error(f"not alive after 120 s: {', '.join(missing)}")
            status = 1
        else:
            log.info(f"all services alive; tools connect to {fleet.endpoint}; Ctrl-C to stop")
        while not status and not stop.wait(0.5):
            for st in fleet.stacks:
                for line in st.supervise(policies[id(st)], time.monotonic()):
                    who = st.keys.vehicle_id
                    (log.info if line.startswith("restarted") else log.warning)(f"{who}: {line}")
    except SwarmdockError as exc:
        log.error(str(exc))
        status = 1
    finally:
        log.info(f"stopped: {fleet.stop()}")
    return status


def status_entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock status",
        description="List the live services of a swarm and ask each for its status: one line "
        "each (state, uptime, pid, messages rejected), with --detail what each says of its own "
        "work (frames, caps found, valid track cycles, the IMU check, the mounting check, cpus "
        "and nice, ...), with --json all of it as one JSON list. Exit 0 when the router "
        "answered (even with no service alive), 1 when no router answers at --connect.",
    )
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="router endpoint")
    parser.add_argument("--namespace", default="swarmdock")
    parser.add_argument(
        "--service",
        action="append",
        metavar="NAME",
        help="only this service (repeat for more); default: every live one",
    )
    parser.add_argument(
        "--detail", action="store_true", help="each service's own figures under its line"
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="one JSON list: vehicle, service and the whole status reply (or the error)",
    )
    args = parser.parse_args(argv)
    try:
        bus = connect(args.connect)
    except SwarmdockError as exc:
        print(f"swarmdock status: {exc} (is a vehicle up? `swarmdock up`)", file=sys.stderr)
        return 1
    rows: list[dict[str, Any]] = []
    try:
        watch = bus.watch_alive(Keys(args.namespace).alive_all())
        time.sleep(0.5)  # liveliness history arrives asynchronously
        keys = Keys(args.namespace)
        for token in sorted(watch.alive()):
            try:
                vehicle, service = keys.parse_alive(token)
            except KeyError_ as exc:
                if not args.json:
                    print(f"?          {token}: {exc}")
                continue
            if args.service and service not in args.service:
                continue
            try:
                st = bus.request(
                    Keys(args.namespace, vehicle).service_status(service),
                    ServiceStatus,
                    timeout_s=1.0,
                )
            except Exception as exc:
                rows.append({"vehicle": vehicle, "service": service, "error": str(exc)})
                if not args.json:
                    print(f"{vehicle:<10} {service:<10} alive, no status: {exc}")
                continue
            rows.append({"vehicle": vehicle, "service": service, "status": st.model_dump()})
            if args.json:
                continue
            print(
                f"{vehicle:<10} {service:<10} {st.state.value:<9} up {st.uptime_s:7.1f} s  "
                f"pid {st.pid}  rejected {sum(st.rejected.values())}"
            )
            if args.detail:
                if st.last_error:
                    print(f"{'':21} last_error: {st.last_error}")
                for k, v in sorted(st.detail.items()):
                    shown = v if isinstance(v, str) else json.dumps(v, default=str)
                    print(f"{'':21} {k}: {shown}")
        if args.json:
            print(json.dumps(rows, indent=2, default=str))
        if not watch.alive():
            print(f"no live services under {args.namespace!r} at {args.connect}", file=sys.stderr)
        elif args.service and not rows:
            print(f"none of {', '.join(args.service)} is alive at {args.connect}", file=sys.stderr)
    finally:
        bus.close()
    return 0


def health_entry(argv: list[str]) -> int:
    """``swarmdock health SERVICE``: exit 0 when the service answers its status as running, 1
    otherwise (a container health check; the bus settings come as for any service)."""
    from swarmdock.runtime.settings import ServiceSettings

    parser = argparse.ArgumentParser(
        prog="swarmdock health",
        description="Ask one service of this vehicle for its status: exit 0 when it is running, "
        "1 when it does not answer or is not running, 2 on bad settings (for health checks).",
    )
    parser.add_argument("service", help="service name, e.g. docking")
    parser.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for a reply")
    settings_mod.add_common_flags(parser)
    args = parser.parse_args(argv)
    try:
        settings = settings_mod.load(
            ServiceSettings,
            file=args.config,
            overrides=settings_mod.overrides_from_args(args),
            service=args.service,
        )
        keys = Keys(settings.namespace, settings.vehicle_id)
        key = keys.service_status(args.service)
    except SwarmdockError as exc:
        print(f"swarmdock health: {exc}", file=sys.stderr)
        return 2
    try:
        bus = connect(zenoh=settings.zenoh)
    except SwarmdockError as exc:
        print(f"swarmdock health: {exc}", file=sys.stderr)
        return 1
    try:
        st = bus.request(key, ServiceStatus, timeout_s=args.timeout)
    except SwarmdockError as exc:
        print(f"swarmdock health: {args.service}: {exc}", file=sys.stderr)
        return 1
    finally:
        bus.close()
    print(
        f"{args.service} {st.state.value}, up {st.uptime_s:.0f} s, rejected {sum(st.rejected.values())}"
    )
    return 0 if st.state == ServiceState.RUNNING else 1
