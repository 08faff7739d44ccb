"""``swarmdock docking``: the docking state machine and guidance as a service.

Publishes a velocity command every cycle (zero unless the machine moves the vehicle), latch and
pan commands, state and events; answers dock / undock / abort / status requests.
"""

from __future__ import annotations

import threading

from swarmdock.runtime.service import Runtime, ServiceSpec
from swarmdock.schemas import messages as m
from swarmdock.schemas.codec import decode
from swarmdock.schemas.errors import DecodeError, KeyError_
from swarmdock.schemas.keys import dock_from_key
from swarmdock.schemas.vehicle import DOCK_INDICES
from swarmdock.services.docking.config import DockingSettings
from swarmdock.services.docking.fsm import DockingMachine, Inputs, Outputs
from swarmdock.services.docking.store import StateStore


class DockingService:
    def __init__(self, settings: DockingSettings, rt: Runtime) -> None:
        self.s, self.rt = settings, rt
        k, bus = rt.keys, rt.bus
        self.machine = DockingMachine(settings.machine)
        self.lock = threading.Lock()
        self.track_in = bus.subscribe(m.Track, k.track(), latest_only=True)
        # the loop steps on each new track and at its rate; the rest it reads when it steps
        self.charge_in = bus.subscribe(
            m.ChargeStatus, k.charge_status_all(), latest_only=False, wakes=False
        )
        self.pan_in = bus.subscribe(m.PanState, k.pan_state(), latest_only=True, wakes=False)
        self.imu_in = bus.subscribe(m.ImuSample, k.imu(), latest_only=True, wakes=False)
        self.gps_in = bus.subscribe(m.GpsFix, k.gps(), latest_only=True, wakes=False)
        self.imu: m.ImuSample | None = None
        self.gps: m.GpsFix | None = None
        # where each aMussel says it is: the attempt's tells it apart from others in view
        self.amussels_in = bus.subscribe(
            m.AMusselStatus, k.amussel_status_all(), latest_only=False, wakes=False
        )
        self.amussel_fix: dict[str, tuple[float, float, int]] = {}
        self.align_in = bus.subscribe(
            m.PanAlignment, k.pan_alignment(), latest_only=True, wakes=False
        )
        self.water_in = bus.subscribe(
            m.WaterConditionReport, k.water_condition(), latest_only=True, wakes=False
        )
        self.alignment: m.PanAlignment | None = None
        self.degraded: tuple[str, ...] = ()
        self.seen_alive: set[str] = set()
        self.condition = m.WaterCondition.CALM
        self.alive = bus.watch_alive(k.alive_all())
        self.vel_pub = bus.publisher(k.velocity_cmd(), latest_only=True, local_first=True)
        self.latch_pubs = [bus.publisher(k.latch_cmd(i), latest_only=False) for i in DOCK_INDICES]
        self.pan_pub = bus.publisher(k.pan_cmd(), latest_only=False)
        self.event_pub = bus.publisher(k.docking_event(), latest_only=False)
        self.state_pub = bus.publisher(k.docking_state(), latest_only=True)
        self.track: m.Track | None = None
        self.pan: m.PanState | None = None
        self.charge: dict[int, m.ChargeStatus] = {}
        self.last_pan_cmd: tuple[int, float] | None = None
        self.store = StateStore(settings.state_path) if settings.state_path else None
        if self.store is not None:
            snap = self.store.load()
            if snap is not None:
                why = self.machine.restore(snap, rt.now_ns() * 1e-9)
                rt.log.warning(
                    "restored state",
                    extra={"fields": {"occupied": snap.get("occupied"), "ended": why}},
                )
        bus.serve(k.docking_command(), self.on_command)

    def on_command(self, payload: bytes) -> m.DockingReply:
        try:
            cmd = decode(m.DockingCommand, payload)
        except DecodeError as exc:
            return m.DockingReply(
                **self.rt.stamp(), ok=False, code=m.ReplyCode.BAD_REQUEST, message=str(exc)
            )
        with self.lock:
            reply = self.machine.command(
                cmd.action,
                dock_index=cmd.dock_index,
                amussel_id=cmd.amussel_id,
                target=(cmd.north_m, cmd.east_m, cmd.tolerance_m)
                if cmd.north_m is not None and cmd.east_m is not None
                else None,
                now_s=self.rt.now_ns() * 1e-9,
            )
            state = self.state()
        self.rt.log.info(
            "command",
            extra={
                "fields": {
                    "action": cmd.action.value,
                    "dock": cmd.dock_index,
                    "ok": reply.ok,
                    "reply": reply.message,
                }
            },
        )
        return m.DockingReply(
            **self.rt.stamp(), ok=reply.ok, code=reply.code, message=reply.message, state=state
        )

    def state(self) -> m.DockingState:
        mc = self.machine
        a = mc.attempt
        return m.DockingState(
            **self.rt.stamp(),
            phase=mc.phase,
            dock_index=a.dock_index if a else mc.undock_dock,
            target_amussel_id=a.amussel_id if a else None,
            attempt=a.attempt if a else 0,
            retries=a.retries if a else 0,
            condition=mc.condition,
            occupied_docks={str(d): mid for d, mid in mc.occupied.items()},
            reason=mc.reason[:300],
            aligning=self.s.align and mc.phase == m.DockingPhase.PAN,
        )

    def gather(self, now_ns: int) -> Inputs:
        got = self.track_in.latest()
        if got is not None:
            self.track = got.message
        got_pan = self.pan_in.latest()
        if got_pan is not None:
            self.pan = got_pan.message
        for c in self.charge_in.take():
            if dock_from_key(c.key) == c.message.dock_index:
                self.charge[c.message.dock_index] = c.message
        got_gps = self.gps_in.latest()
        if got_gps is not None:
            self.gps = got_gps.message
        got_imu = self.imu_in.latest()
        if got_imu is not None:
            self.imu = got_imu.message
        got_align = self.align_in.latest()
        if got_align is not None and self.s.align:
            self.alignment = got_align.message
        got_water = self.water_in.latest()
        if got_water is not None:
            self.condition = got_water.message.condition
        for st in self.amussels_in.take():
            a = st.message
            if a.north_m is not None and a.east_m is not None:
                self.amussel_fix[a.amussel_id] = (a.north_m, a.east_m, a.capture_ns)
        alive = self.alive_here()
        missing = tuple(s for s in self.s.upstream if s not in alive)
        self.seen_alive |= alive
        degraded = tuple(
            s for s in self.s.optional_upstream if s in self.seen_alive and s not in alive
        )
        if degraded != self.degraded:
            if degraded:
                self.rt.log.warning(
                    "optional service(s) gone: carrying on without them",
                    extra={"fields": {"gone": list(degraded)}},
                )
            else:
                self.rt.log.info("optional services back")
            self.degraded = degraded
            self.rt.detail["degraded"] = list(degraded)
        return Inputs(
            now_ns,
            self.track,
            dict(self.charge),
            self.pan,
            self.alignment,
            missing,
            self.condition,
            gps=self.gps,
            imu=self.imu,
            target_fix=self.amussel_fix.get(attempt.amussel_id)
            if (attempt := self.machine.attempt)
            else None,
        )

    def alive_here(self) -> set[str]:
        """Services of this vehicle whose liveliness token is up."""
        keys, out = self.rt.keys, set()
        for token in self.alive.alive():
            try:
                vehicle_id, service = keys.parse_alive(token)
            except KeyError_:
                continue  # not one of ours: never counts as alive
            if vehicle_id == keys.vehicle_id:
                out.add(service)
        return out

    def publish(self, out: Outputs) -> None:
        rt = self.rt
        self.vel_pub.put(
            m.VelocityCommand(
                **rt.stamp(),
                surge_mps=out.surge_mps,
                sway_mps=out.sway_mps,
                yaw_rate_radps=out.yaw_rate_radps,
                cause_capture_ns=out.cause_capture_ns,
                reason=out.reason[:200],
            )
        )
        for dock, action in out.latch:
            self.latch_pubs[dock].put(m.LatchCommand(**rt.stamp(), dock_index=dock, action=action))
        if out.pan is not None and out.pan != self.last_pan_cmd:
            self.pan_pub.put(
                m.PanCommand(**rt.stamp(), dock_index=out.pan[0], fine_offset_rad=out.pan[1])
            )
            self.last_pan_cmd = out.pan
        a = self.machine.attempt
        for ev in out.events:
            rt.log.info(f"event {ev.kind.value}: {ev.message}")
            self.event_pub.put(
                m.DockingEvent(
                    **rt.stamp(),
                    kind=ev.kind,
                    phase=self.machine.phase,
                    dock_index=ev.dock_index
                    if ev.dock_index is not None
                    else (a.dock_index if a else None),
                    amussel_id=ev.amussel_id or (a.amussel_id if a else None),
                    attempt=a.attempt if a else 0,
                    message=ev.message[:500],
                    duration_s=ev.duration_s,
                )
            )
        self.state_pub.put(self.state())
        if self.store is not None:
            self.store.save(self.machine.snapshot(), self.rt.now_ns())

    def run(self) -> None:
        """Step on every new track (low latency from frame to command) and at least at
        ``rate_hz`` on the clock (so watchdogs and timers run when tracks stop)."""
        period_ns = int(1e9 / self.s.rate_hz)
        next_ns = self.rt.now_ns()
        while not self.rt.stop.is_set():
            self.rt.bus.wait(0.01)
            now_ns = self.rt.now_ns()
            if now_ns < next_ns - 2 * period_ns:
                next_ns = now_ns  # the swarm clock started a new epoch (simulator restarted)
            if self.track_in.pending() == 0 and now_ns < next_ns:
                continue
            next_ns = max(next_ns + period_ns, now_ns) if now_ns >= next_ns else next_ns
            with self.lock:
                try:
                    out = self.machine.step(self.gather(now_ns))
                except Exception as exc:  # the machine failed: stop the vehicle, say why
                    self.rt.log.exception("state machine error")
                    out = self.machine.fail_safe(now_ns * 1e-9, f"state machine error: {exc}")
                self.publish(out)
            self.rt.detail["phase"] = self.machine.phase.value
        with self.lock:  # leaving: one last zero command
            self.publish(Outputs(reason="docking service stopping"))


def main(settings: DockingSettings, rt: Runtime) -> None:
    DockingService(settings, rt).run()


SPEC = ServiceSpec(
    "docking",
    DockingSettings,
    main,
    description="Docking state machine (Search, Approach, Grasp, Idle, "
    "undock, retries) with visual-servoing guidance, pan "
    "fine-alignment and a safe stop on stale inputs.",
)


def entry(argv: list[str]) -> int:
    return SPEC.entry(argv)
