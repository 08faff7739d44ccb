"""The mission API: high-level missions for one aPad, spoken only over Zenoh.

    with MissionClient.connect("tcp/127.0.0.1:7447", vehicle_id="apad1") as mission:
        result = mission.dock("amussel1", dock_index=0, timeout_s=300)
        mission.wait_for_charge("amussel1", soc=0.6, timeout_s=600)
        mission.undock(0)

Timeouts are in seconds of the swarm clock (simulated seconds when the simulator runs).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from types import TracebackType

from swarmdock.runtime.bus import Bus
from swarmdock.runtime.clock import Clock
from swarmdock.runtime.connect import connect, swarm_clock
from swarmdock.runtime.errors import BusError
from swarmdock.schemas import messages as m
from swarmdock.schemas.errors import SwarmdockError
from swarmdock.schemas.keys import Keys
from swarmdock.schemas.vehicle import DOCK_INDICES
from swarmdock.tools.errors import ToolError


class MissionError(ToolError):
    """A mission step was refused or did not finish; ``code`` is the docking service's reply."""

    def __init__(self, message: str, code: m.ReplyCode | None = None) -> None:
        super().__init__(message)
        self.code = code


@dataclass
class AttemptResult:
    amussel_id: str
    dock_index: int
    outcome: str  # docked | failed | timeout | refused
    duration_s: float
    retries: int
    message: str
    #: the aMussel the dock board reports in the dock once latched (may differ from the one
    #: asked for when another floated in first); None when the board names none
    captured_amussel_id: str | None = None


class MissionClient:
    def __init__(self, bus: Bus, keys: Keys, clock: Clock, *, owns_bus: bool = False) -> None:
        self.bus, self.keys, self.clock = bus, keys, clock
        self._owns_bus = owns_bus
        self.events = bus.subscribe(m.DockingEvent, keys.docking_event(), latest_only=False)
        self.state_in = bus.subscribe(m.DockingState, keys.docking_state(), latest_only=True)
        self.mussels = bus.subscribe(m.AMusselStatus, keys.amussel_status_all(), latest_only=False)
        self.mussel_status: dict[str, m.AMusselStatus] = {}
        self.charge_in = bus.subscribe(m.ChargeStatus, keys.charge_status_all(), latest_only=False)
        self.dock_status: dict[int, m.ChargeStatus] = {}
        self.last_state: m.DockingState | None = None
        self.sender = f"{keys.vehicle_id}/mission"
        self.log: list[m.DockingEvent] = []

    @classmethod
    def connect(
        cls,
        endpoint: str,
        *,
        vehicle_id: str = "apad1",
        namespace: str = "swarmdock",
        sim_clock: bool = True,
    ) -> MissionClient:
        bus = connect(endpoint)
        keys = Keys(namespace, vehicle_id)
        clock = swarm_clock(bus, keys, "auto" if sim_clock else "wall", timeout_s=3.0)
        return cls(bus, keys, clock, owns_bus=True)

    def close(self) -> None:
        if self._owns_bus:
            self.bus.close()
            return
        for inbox in (self.events, self.state_in, self.mussels, self.charge_in):
            self.bus.unsubscribe(inbox)  # on a session it shares: its own subscriptions only

    def __enter__(self) -> MissionClient:
        return self

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # --- requests ---------------------------------------------------------------------------
    def request(
        self,
        action: m.DockingAction,
        *,
        dock_index: int | None = None,
        amussel_id: str | None = None,
        target: tuple[float, float, float] | None = None,
    ) -> m.DockingReply:
        """One docking command; ``target`` is (north_m, east_m, tolerance_m) for goto."""
        now = self.clock.now_ns()
        north, east, tolerance = target if target else (None, None, 0.5)
        cmd = m.DockingCommand(
            sender_id=self.sender,
            capture_ns=now,
            publish_ns=now,
            action=action,
            dock_index=dock_index,
            amussel_id=amussel_id,
            north_m=north,
            east_m=east,
            tolerance_m=tolerance,
        )
        try:
            return self.bus.request(self.keys.docking_command(), m.DockingReply, cmd, timeout_s=5.0)
        except BusError as exc:
            raise MissionError(str(exc)) from None

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        """Wait until the docking service answers commands (its liveliness comes up before its
        queryable, and a loaded machine can take seconds in between)."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.status()
                return
            except MissionError:
                if time.monotonic() > deadline:
                    raise

    def status(self) -> m.DockingState:
        reply = self.request(m.DockingAction.STATUS)
        if reply.state is None:
            raise MissionError("status reply without state")
        return reply.state

    def abort(self) -> m.DockingReply:
        return self.request(m.DockingAction.ABORT)

    # --- waiting ----------------------------------------------------------------------------
    def _pump(self) -> list[m.DockingEvent]:
        new = [e.message for e in self.events.take()]
        self.log.extend(new)
        for s in self.mussels.take():
            self.mussel_status[s.message.amussel_id] = s.message
        for c in self.charge_in.take():
            self.dock_status[c.message.dock_index] = c.message
        got = self.state_in.latest()
        if got is not None:
            self.last_state = got.message
        return new

    #: wall seconds without the swarm clock moving, or without a docking state, before a wait
    #: says the vehicle cannot act (instead of waiting out its whole timeout)
    STALL_WALL_S = 10.0
    #: swarm seconds in a row of SAFE_STOP before a wait gives up with the stop's reason
    SAFE_STOP_LIMIT_S = 60.0

    def wait_until(self, done: Callable[[list[m.DockingEvent]], bool], timeout_s: float) -> bool:
        """Wait for ``done`` (True), the timeout (False), or raise :class:`MissionError` at once
        when the vehicle cannot act: the swarm clock stopped, the docking service fell silent,
        or the vehicle has held a safe stop too long."""
        deadline = self.clock.now_ns() + int(timeout_s * 1e9)
        wall_limit = time.monotonic() + timeout_s * 20 + 30  # never hang if the clock stops
        last_t, last_t_wall = self.clock.now_ns(), time.monotonic()
        last_state_wall = time.monotonic()
        stop_since: int | None = None
        while self.clock.now_ns() < deadline and time.monotonic() < wall_limit:
            self.bus.wait(0.1)
            before = self.last_state
            if done(self._pump()):
                return True
            now, wall = self.clock.now_ns(), time.monotonic()
            if now != last_t:
                last_t, last_t_wall = now, wall
            elif wall - last_t_wall > self.STALL_WALL_S:
                raise MissionError(
                    f"the swarm clock has not moved for {self.STALL_WALL_S:.0f} s "
                    "(is the simulator running?)",
                    m.ReplyCode.UNSAFE,
                )
            if self.last_state is not before:
                last_state_wall = wall
            elif wall - last_state_wall > self.STALL_WALL_S:
                raise MissionError(
                    f"no docking state for {self.STALL_WALL_S:.0f} s "
                    "(is the docking service running?)",
                    m.ReplyCode.UNSAFE,
                )
            st = self.last_state
            if st is not None and st.phase == m.DockingPhase.SAFE_STOP:
                stop_since = stop_since if stop_since is not None else now
                if (now - stop_since) * 1e-9 > self.SAFE_STOP_LIMIT_S:
                    raise MissionError(
                        f"the vehicle has been in safe stop for {self.SAFE_STOP_LIMIT_S:.0f} s: "
                        f"{st.reason}",
                        m.ReplyCode.UNSAFE,
                    )
            else:
                stop_since = None
        return False

    # --- missions ---------------------------------------------------------------------------
    def dock(self, amussel_id: str, dock_index: int, *, timeout_s: float = 300.0) -> AttemptResult:
        """Dock one aMussel at one dock and wait for the outcome."""
        self._pump()
        t0 = self.clock.now_ns()
        reply = self.request(m.DockingAction.DOCK, dock_index=dock_index, amussel_id=amussel_id)
        if not reply.ok:
            return AttemptResult(
                amussel_id, dock_index, "refused", 0.0, 0, f"{reply.code.value}: {reply.message}"
            )
        outcome: list[m.DockingEvent] = []

        def finished(new: list[m.DockingEvent]) -> bool:
            outcome.extend(e for e in new if e.kind in _OUTCOMES)
            return bool(outcome)

        done = self.wait_until(finished, timeout_s)
        dur = (self.clock.now_ns() - t0) * 1e-9
        retries = self.last_state.retries if self.last_state else 0
        if not done:
            self.abort()
            return AttemptResult(
                amussel_id, dock_index, "timeout", dur, retries, f"no outcome within {timeout_s} s"
            )
        e = outcome[0]
        retries = sum(
            1 for x in self.log if x.kind == m.DockingEventKind.GRASP_FAILED and x.publish_ns >= t0
        )
        kind = "docked" if e.kind == m.DockingEventKind.DOCKED else "failed"
        captured = None
        if kind == "docked":
            self.wait_until(lambda _new: self._board_names(dock_index), 2.0)
            board = self.dock_status.get(dock_index)
            captured = board.amussel_id if board is not None else None
        return AttemptResult(
            amussel_id, dock_index, kind, e.duration_s or dur, retries, e.message, captured
        )

    def dock_stepped(
        self,
        amussel_id: str,
        dock_index: int,
        step: Callable[[float], None],
        *,
        timeout_s: float = 300.0,
        chunk_s: float = 1.0,
    ) -> AttemptResult:
        """Dock on a simulator that advances only when asked (lockstep): ``step(seconds)``
        returns once the world and every service have got that far. The outcome is read from
        the docking events alone, so one seed gives one result."""
        self._pump()
        first = len(self.log)
        reply = self.request(m.DockingAction.DOCK, dock_index=dock_index, amussel_id=amussel_id)
        if not reply.ok:
            return AttemptResult(
                amussel_id, dock_index, "refused", 0.0, 0, f"{reply.code.value}: {reply.message}"
            )
        elapsed_s = 0.0
        outcome: m.DockingEvent | None = None
        while outcome is None and elapsed_s < timeout_s - 1e-9:
            chunk = min(chunk_s, timeout_s - elapsed_s)
            step(chunk)
            elapsed_s += chunk
            self._pump()
            outcome = next((e for e in self.log[first:] if e.kind in _OUTCOMES), None)
        retries = sum(1 for e in self.log[first:] if e.kind == m.DockingEventKind.GRASP_FAILED)
        if outcome is None:
            self.abort()
            return AttemptResult(
                amussel_id,
                dock_index,
                "timeout",
                timeout_s,
                retries,
                f"no outcome within {timeout_s} s",
            )
        kind = "docked" if outcome.kind == m.DockingEventKind.DOCKED else "failed"
        return AttemptResult(
            amussel_id,
            dock_index,
            kind,
            outcome.duration_s or elapsed_s,
            retries,
            outcome.message,
            self.dock_status[dock_index].amussel_id if dock_index in self.dock_status else None,
        )

    def _board_names(self, dock_index: int) -> bool:
        board = self.dock_status.get(dock_index)
        return board is not None and board.amussel_id is not None

    def undock(self, dock_index: int, *, timeout_s: float = 60.0) -> AttemptResult:
        self._pump()
        t0 = self.clock.now_ns()
        reply = self.request(m.DockingAction.UNDOCK, dock_index=dock_index)
        if not reply.ok:
            return AttemptResult(
                "", dock_index, "refused", 0.0, 0, f"{reply.code.value}: {reply.message}"
            )
        ok = self.wait_until(
            lambda new: any(e.kind == m.DockingEventKind.UNDOCKED for e in new), timeout_s
        )
        return AttemptResult(
            "",
            dock_index,
            "undocked" if ok else "timeout",
            (self.clock.now_ns() - t0) * 1e-9,
            0,
            "",
        )

    def go_to(
        self, north_m: float, east_m: float, *, tolerance_m: float = 0.5, timeout_s: float = 600.0
    ) -> AttemptResult:
        """Drive to a point of the mission's local frame (GPS) and wait until there."""
        self._pump()
        t0 = self.clock.now_ns()
        reply = self.request(m.DockingAction.GOTO, target=(north_m, east_m, tolerance_m))
        if not reply.ok:
            return AttemptResult("", 0, "refused", 0.0, 0, f"{reply.code.value}: {reply.message}")
        ok = self.wait_until(
            lambda new: any(e.kind == m.DockingEventKind.ARRIVED for e in new), timeout_s
        )
        return AttemptResult(
            "", 0, "arrived" if ok else "timeout", (self.clock.now_ns() - t0) * 1e-9, 0, ""
        )

    def fill_all_docks(
        self,
        amussel_ids: Sequence[str],
        *,
        timeout_s: float = 300.0,
        progress: Callable[[AttemptResult], None] | None = None,
    ) -> list[AttemptResult]:
        """Dock the given aMussels into docks 0, 1, 2, 3 in turn."""
        results = []
        for dock, mid in zip(DOCK_INDICES, amussel_ids, strict=False):
            r = self.dock(mid, dock, timeout_s=timeout_s)
            results.append(r)
            if progress:
                progress(r)
        return results

    def wait_for_charge(self, amussel_id: str, *, soc: float, timeout_s: float) -> bool:
        def charged(_new: list[m.DockingEvent]) -> bool:
            st = self.mussel_status.get(amussel_id)
            return st is not None and st.battery_soc >= soc

        return self.wait_until(charged, timeout_s)

    def wait_s(self, duration_s: float) -> None:
        self.wait_until(lambda _new: False, duration_s)


_OUTCOMES = (
    m.DockingEventKind.DOCKED,
    m.DockingEventKind.ATTEMPT_FAILED,
    m.DockingEventKind.ABORTED,
)


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock mission",
        description="Send a mission command to a running aPad and wait for the outcome. Exit "
        "0 when it was done, 2 when it was refused, did not finish, or no router answers at "
        "--connect.",
    )
    parser.add_argument("action", choices=["dock", "undock", "goto", "abort", "status"])
    parser.add_argument("--north", type=float, help="goto: metres north in the mission frame")
    parser.add_argument("--east", type=float, help="goto: metres east in the mission frame")
    parser.add_argument("--dock", type=int, dest="dock_index", help="dock index 0..3")
    parser.add_argument("--amussel", help="aMussel id (dock)")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447")
    parser.add_argument("--vehicle", default="apad1")
    parser.add_argument("--namespace", default="swarmdock")
    parser.add_argument("--timeout", type=float, default=300.0, help="seconds of swarm time")
    args = parser.parse_args(argv)
    try:
        with MissionClient.connect(
            args.connect, vehicle_id=args.vehicle, namespace=args.namespace
        ) as mc:
            if args.action == "status":
                print(mc.status().model_dump_json(indent=2))
            elif args.action == "abort":
                print(mc.abort().message)
            elif args.action == "dock":
                if args.dock_index is None or not args.amussel:
                    parser.error("dock needs --dock and --amussel")
                print(
                    json.dumps(
                        asdict(mc.dock(args.amussel, args.dock_index, timeout_s=args.timeout))
                    )
                )
            elif args.action == "goto":
                if args.north is None or args.east is None:
                    parser.error("goto needs --north and --east")
                print(json.dumps(asdict(mc.go_to(args.north, args.east, timeout_s=args.timeout))))
            else:
                if args.dock_index is None:
                    parser.error("undock needs --dock")
                print(json.dumps(asdict(mc.undock(args.dock_index, timeout_s=args.timeout))))
    except SwarmdockError as exc:  # refused, not finished, or no router at --connect
        print(f"swarmdock mission: {exc}", file=sys.stderr)
        return 2
    return 0
