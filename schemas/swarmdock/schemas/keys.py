"""The key-expression catalogue: the only place where swarmdock key expressions are spelled.

Every key starts with the swarm namespace (default ``swarmdock``). Vehicle, aMussel and service
ids are validated (``[A-Za-z0-9_-]``, no key-expression syntax can be smuggled in); dock indices
are 0..3. Liveliness tokens live under a ``@alive`` chunk, which wildcards never match, so a
subscriber to ``<ns>/**`` data never sees them.

:data:`CATALOGUE` describes every key family (schema, publisher, subscribers, delivery) and is
rendered into ``schemas/README.md`` by ``swarmdock schemas --write``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import StrEnum

from swarmdock.schemas import messages as m
from swarmdock.schemas.errors import KeyError_
from swarmdock.schemas.vehicle import DOCK_COUNT, DOCK_INDICES

_ID = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


def check_id(value: str, what: str = "id") -> str:
    """Return ``value`` if it is a valid id chunk, else raise :class:`KeyError_`."""
    if not isinstance(value, str) or not _ID.match(value):
        raise KeyError_(f"invalid {what} {value!r}: use 1-64 of [A-Za-z0-9_-]")
    return value


def check_dock(dock_index: int) -> int:
    if (
        not isinstance(dock_index, int)
        or isinstance(dock_index, bool)
        or dock_index not in DOCK_INDICES
    ):
        raise KeyError_(f"invalid dock index {dock_index!r}: must be 0..{DOCK_COUNT - 1}")
    return dock_index


class Delivery(StrEnum):
    LATEST = "latest-only"  # DROP congestion control, ring of 1 at the receiver
    LOSSLESS = "lossless"  # BLOCK congestion control, reliable, FIFO at the receiver
    QUERY = "request/reply"
    LIVELINESS = "liveliness"


@dataclass(frozen=True, slots=True)
class Keys:
    """Key builder for one swarm namespace and (optionally) one vehicle."""

    namespace: str = "swarmdock"
    vehicle_id: str = "apad1"

    def __post_init__(self) -> None:
        check_id(self.namespace, "namespace")
        check_id(self.vehicle_id, "vehicle id")

    def _v(self, vehicle_id: str | None) -> str:
        return f"{self.namespace}/apad/{check_id(vehicle_id or self.vehicle_id, 'vehicle id')}"

    # --- perception -------------------------------------------------------------------------
    def frame(self, channel: str = "rgb", *, vehicle_id: str | None = None) -> str:
        if channel not in ("rgb", "ir"):
            raise KeyError_(f"invalid camera channel {channel!r}: rgb or ir")
        return f"{self._v(vehicle_id)}/camera/{channel}"

    def frame_jpeg(self, channel: str = "rgb", *, vehicle_id: str | None = None) -> str:
        """The camera's JPEG copy, for consumers off the vehicle (shore dashboard, recordings)."""
        return f"{self.frame(channel, vehicle_id=vehicle_id)}/jpeg"

    def detection(self, source: str, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/detection/{m.DetectionSource(source).value}"

    def track(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/track"

    # --- docking ----------------------------------------------------------------------------
    def docking_state(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/docking/state"

    def docking_event(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/docking/event"

    def docking_command(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/docking/command"

    # --- actuators and hardware state -------------------------------------------------------
    def velocity_cmd(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/cmd/velocity"

    def latch_cmd(self, dock_index: int, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/cmd/latch/{check_dock(dock_index)}"

    def latch_cmd_all(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/cmd/latch/*"

    def pan_cmd(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/cmd/pan"

    def pan_state(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/pan/state"

    def pan_alignment(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/pan/alignment"

    def water_condition(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/water/condition"

    def charge_status(self, dock_index: int, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/dock/{check_dock(dock_index)}/charge"

    def dock_energy(self, dock_index: int, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/dock/{check_dock(dock_index)}/energy"

    def dock_energy_all(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/dock/*/energy"

    def charge_status_all(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/dock/*/charge"

    def imu(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/imu"

    def gps(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/gps"

    # --- services ---------------------------------------------------------------------------
    def heartbeat(self, service: str, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/service/{check_id(service, 'service')}/heartbeat"

    def service_status(self, service: str, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/service/{check_id(service, 'service')}/status"

    def alive(self, service: str, *, vehicle_id: str | None = None) -> str:
        vid = check_id(vehicle_id or self.vehicle_id, "vehicle id")
        return f"{self.namespace}/@alive/{vid}/{check_id(service, 'service')}"

    def alive_all(self) -> str:
        return f"{self.namespace}/@alive/**"

    def parse_alive(self, key: str) -> tuple[str, str]:
        """``(vehicle_id, service)`` of a liveliness token key of this namespace; raises
        :class:`KeyError_` for anything else (a foreign or malformed token)."""
        parts = key.split("/")
        if len(parts) != 4 or parts[0] != self.namespace or parts[1] != "@alive":
            raise KeyError_(f"not a liveliness token of {self.namespace!r}: {key!r}")
        return check_id(parts[2], "vehicle id"), check_id(parts[3], "service")

    # --- aMussels and the swarm -------------------------------------------------------------
    def amussel_status(self, amussel_id: str) -> str:
        return f"{self.namespace}/amussel/{check_id(amussel_id, 'aMussel id')}/status"

    def amussel_status_all(self) -> str:
        return f"{self.namespace}/amussel/*/status"

    def docking_request(self, amussel_id: str) -> str:
        return f"{self.namespace}/amussel/{check_id(amussel_id, 'aMussel id')}/request"

    def docking_request_all(self) -> str:
        return f"{self.namespace}/amussel/*/request"

    def datalog_chunk(self, amussel_id: str) -> str:
        return f"{self.namespace}/amussel/{check_id(amussel_id, 'aMussel id')}/datalog"

    def datalog_ack(self, amussel_id: str) -> str:
        return f"{self.namespace}/amussel/{check_id(amussel_id, 'aMussel id')}/datalog/ack"

    def request_event(self, request_id: str) -> str:
        return f"{self.namespace}/swarm/request/{check_id(request_id, 'request id')}"

    def request_event_all(self) -> str:
        return f"{self.namespace}/swarm/request/*"

    def apad_status(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/broker/apad"

    def apad_status_all(self) -> str:
        return f"{self.namespace}/apad/*/broker/apad"

    def vote(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/broker/vote"

    def vote_all(self) -> str:
        return f"{self.namespace}/apad/*/broker/vote"

    def requests(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/broker/requests"

    def claim_cmd(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/broker/claim"

    def step_sync(self, *, vehicle_id: str | None = None) -> str:
        return f"{self._v(vehicle_id)}/broker/step"

    def step_sync_all(self) -> str:
        return f"{self.namespace}/apad/*/broker/step"

    # --- clock -------------------------------------------------------------------------------
    def clock(self) -> str:
        return f"{self.namespace}/clock"

    def sim_world(self, *, vehicle_id: str | None = None) -> str:
        return f"{self.namespace}/sim/{check_id(vehicle_id or self.vehicle_id, 'vehicle id')}/world"

    def sim_step(self, *, vehicle_id: str | None = None) -> str:
        vid = check_id(vehicle_id or self.vehicle_id, "vehicle id")
        return f"{self.namespace}/sim/{vid}/step"

    def sim_lockstep(self, service: str, *, vehicle_id: str | None = None) -> str:
        vid = check_id(vehicle_id or self.vehicle_id, "vehicle id")
        return f"{self.namespace}/sim/{vid}/lockstep/{check_id(service, 'service')}"

    def sim_lockstep_all(self, *, vehicle_id: str | None = None) -> str:
        vid = check_id(vehicle_id or self.vehicle_id, "vehicle id")
        return f"{self.namespace}/sim/{vid}/lockstep/*"

    def sim_velocity(self, *, vehicle_id: str | None = None) -> str:
        vid = check_id(vehicle_id or self.vehicle_id, "vehicle id")
        return f"{self.namespace}/sim/{vid}/hw/velocity"

    def sim_latch(self, dock_index: int, *, vehicle_id: str | None = None) -> str:
        vid = check_id(vehicle_id or self.vehicle_id, "vehicle id")
        return f"{self.namespace}/sim/{vid}/hw/latch/{check_dock(dock_index)}"

    def sim_latch_all(self, *, vehicle_id: str | None = None) -> str:
        vid = check_id(vehicle_id or self.vehicle_id, "vehicle id")
        return f"{self.namespace}/sim/{vid}/hw/latch/*"

    def sim_pan(self, *, vehicle_id: str | None = None) -> str:
        vid = check_id(vehicle_id or self.vehicle_id, "vehicle id")
        return f"{self.namespace}/sim/{vid}/hw/pan"

    def sim_imu(self, *, vehicle_id: str | None = None) -> str:
        vid = check_id(vehicle_id or self.vehicle_id, "vehicle id")
        return f"{self.namespace}/sim/{vid}/hw/imu"

    def sim_gps(self, *, vehicle_id: str | None = None) -> str:
        vid = check_id(vehicle_id or self.vehicle_id, "vehicle id")
        return f"{self.namespace}/sim/{vid}/hw/gps"

    def sim_dock(self, dock_index: int, *, vehicle_id: str | None = None) -> str:
        vid = check_id(vehicle_id or self.vehicle_id, "vehicle id")
        return f"{self.namespace}/sim/{vid}/hw/dock/{check_dock(dock_index)}"

    def sim_dock_all(self, *, vehicle_id: str | None = None) -> str:
        vid = check_id(vehicle_id or self.vehicle_id, "vehicle id")
        return f"{self.namespace}/sim/{vid}/hw/dock/*"


def dock_from_key(key: str) -> int:
    """The dock index in a ``.../<dock>/...`` or ``.../<dock>`` key (charge, latch keys)."""
    for chunk in reversed(key.split("/")):
        if chunk.isdigit():
            return check_dock(int(chunk))
    raise KeyError_(f"no dock index in key {key!r}")


@dataclass(frozen=True, slots=True)
class KeySpec:
    key: str
    schema: str
    publisher: str
    subscribers: str
    delivery: Delivery


_K = Keys("NSX", "VHX")  # placeholder ids, only to render the documentation table


def _doc(key: str) -> str:
    return key.replace("NSX", "<ns>").replace("VHX", "<vehicle>")


CATALOGUE: tuple[KeySpec, ...] = (
    KeySpec(
        _doc(_K.frame("rgb")),
        "FrameHeader (attachment) + JPEG (payload; raw BGR8 in Zenoh shared memory with the "
        "camera's `encoding=raw`)",
        "camera",
        "hue, nn, align",
        Delivery.LATEST,
    ),
    KeySpec(
        _doc(_K.frame("ir")),
        "FrameHeader (attachment) + JPEG (payload; raw MONO8 with `encoding=raw`)",
        "camera (IR mode)",
        "hue (IR mode)",
        Delivery.LATEST,
    ),
    KeySpec(
        _doc(_K.frame_jpeg("rgb")),
        "FrameHeader (attachment) + JPEG (payload)",
        "camera (only while a subscriber matches)",
        "dashboard, recordings (off the vehicle)",
        Delivery.LATEST,
    ),
    KeySpec(
        _doc(_K.frame_jpeg("ir")),
        "FrameHeader (attachment) + JPEG (payload)",
        "camera (IR mode, only while a subscriber matches)",
        "dashboard, recordings",
        Delivery.LATEST,
    ),
    KeySpec(_doc(_K.detection("hue")), "Detection", "hue", "fusion, dashboard", Delivery.LATEST),
    KeySpec(_doc(_K.detection("ir")), "Detection", "hue (IR mode)", "fusion", Delivery.LATEST),
    KeySpec(_doc(_K.detection("nn")), "Detection", "nn", "fusion, dashboard", Delivery.LATEST),
    KeySpec(_doc(_K.track()), "Track", "fusion", "docking, dashboard", Delivery.LATEST),
    KeySpec(
        _doc(_K.docking_state()),
        "DockingState",
        "docking",
        "mission, scheduler, dashboard, align (`aligning`: measures only then)",
        Delivery.LATEST,
    ),
    KeySpec(
        _doc(_K.docking_event()),
        "DockingEvent",
        "docking",
        "mission, broker, dashboard",
        Delivery.LOSSLESS,
    ),
    KeySpec(
        _doc(_K.docking_command()),
        "DockingCommand -> DockingReply",
        "docking (queryable)",
        "mission API, broker, CLI",
        Delivery.QUERY,
    ),
    KeySpec(
        _doc(_K.velocity_cmd()), "VelocityCommand", "docking", "motion, dashboard", Delivery.LATEST
    ),
    KeySpec(
        _doc(_K.latch_cmd(0)).replace("/0", "/<dock>"),
        "LatchCommand",
        "docking",
        "charger",
        Delivery.LOSSLESS,
    ),
    KeySpec(_doc(_K.pan_cmd()), "PanCommand", "docking", "camera (pan)", Delivery.LOSSLESS),
    KeySpec(
        _doc(_K.pan_state()), "PanState", "camera (pan)", "fusion, align, docking", Delivery.LATEST
    ),
    KeySpec(
        _doc(_K.pan_alignment()), "PanAlignment", "align", "docking, dashboard", Delivery.LATEST
    ),
    KeySpec(
        _doc(_K.water_condition()),
        "WaterConditionReport",
        "motion",
        "docking, fusion, dashboard",
        Delivery.LATEST,
    ),
    KeySpec(
        _doc(_K.charge_status(0)).replace("/0/", "/<dock>/"),
        "ChargeStatus",
        "charger",
        "docking, fusion, broker, dashboard",
        Delivery.LATEST,
    ),
    KeySpec(
        _doc(_K.dock_energy(0)).replace("/0/", "/<dock>/"),
        "DockEnergy",
        "charger (monitor)",
        "dashboard, operator",
        Delivery.LATEST,
    ),
    KeySpec(
        _doc(_K.imu()),
        "ImuSample",
        "motion",
        "docking (goto heading), fusion (wave pitch)",
        Delivery.LATEST,
    ),
    KeySpec(
        _doc(_K.gps()),
        "GpsFix",
        "motion",
        "docking (goto), broker, dashboard",
        Delivery.LATEST,
    ),
    KeySpec(
        _doc(_K.heartbeat("svc")).replace("/svc/", "/<service>/"),
        "Heartbeat",
        "every service",
        "dashboard",
        Delivery.LATEST,
    ),
    KeySpec(
        _doc(_K.service_status("svc")).replace("/svc/", "/<service>/"),
        "(empty) -> ServiceStatus",
        "every service (queryable)",
        "CLI, dashboard",
        Delivery.QUERY,
    ),
    KeySpec(
        "<ns>/@alive/<vehicle>/<service>",
        "(liveliness token)",
        "every service",
        "docking (upstream watch), motion (commander watch), launcher, dashboard",
        Delivery.LIVELINESS,
    ),
    KeySpec(
        "<ns>/amussel/<amussel>/status",
        "AMusselStatus",
        "sim, amussel agent",
        "broker, charger (monitor), docking (the target's bearing), dashboard",
        Delivery.LATEST,
    ),
    KeySpec(
        "<ns>/amussel/<amussel>/request",
        "DockingRequest",
        "amussel agent",
        "broker",
        Delivery.LOSSLESS,
    ),
    KeySpec(
        "<ns>/amussel/<amussel>/datalog",
        "DataLogChunk",
        "amussel agent; broker (forwarding stored logs to the shore)",
        "broker (data sink; the shore's takes forwarded logs)",
        Delivery.LOSSLESS,
    ),
    KeySpec(
        "<ns>/amussel/<amussel>/datalog/ack",
        "DataLogAck",
        "broker (data sink)",
        "amussel agent; broker (forwarding)",
        Delivery.LOSSLESS,
    ),
    KeySpec(
        "<ns>/swarm/request/<request>",
        "RequestEvent (history: the newest per request)",
        "broker (the claim holder, or any broker for open / expired)",
        "broker, dashboard, bench",
        Delivery.LOSSLESS,
    ),
    KeySpec(
        _doc(_K.apad_status()),
        "ApadStatus (once per `rate_hz` period, and at once when the free docks, the job or "
        "the queue change)",
        "broker",
        "broker (scheduler), dashboard",
        Delivery.LATEST,
    ),
    KeySpec(
        _doc(_K.vote()),
        "VoteAsk -> VoteReply",
        "broker (queryable, every voter)",
        "broker (candidate)",
        Delivery.QUERY,
    ),
    KeySpec(
        _doc(_K.requests()),
        "(empty) -> RequestTable",
        "broker (queryable)",
        "CLI, dashboard, tests",
        Delivery.QUERY,
    ),
    KeySpec(
        _doc(_K.claim_cmd()),
        "ClaimCommand -> ClaimReply",
        "broker (queryable)",
        "operator CLI, tests",
        Delivery.QUERY,
    ),
    KeySpec(
        _doc(_K.step_sync()),
        "StepSync -> StepDone",
        "broker (queryable, lockstep swarm sim)",
        "swarm sim",
        Delivery.QUERY,
    ),
    KeySpec("<ns>/clock", "ClockTick", "sim", "every service (sim clock)", Delivery.LATEST),
    KeySpec(
        _doc(_K.sim_world()),
        "SimWorldState",
        "sim",
        "camera (sim driver), dashboard",
        Delivery.LATEST,
    ),
    KeySpec(
        _doc(_K.sim_step()),
        "SimStepRequest -> ClockTick",
        "sim (queryable, stepped mode)",
        "tests, benchmarks, tools",
        Delivery.QUERY,
    ),
    KeySpec(
        _doc(_K.sim_lockstep("SVC")).replace("SVC", "<service>"),
        "LockstepReport",
        "every service (lockstep simulation)",
        "sim (lockstep barrier)",
        Delivery.LOSSLESS,
    ),
    KeySpec(
        _doc(_K.sim_velocity()), "VelocityCommand", "motion (sim driver)", "sim", Delivery.LATEST
    ),
    KeySpec(
        _doc(_K.sim_latch(0)).replace("/0", "/<dock>"),
        "LatchCommand",
        "charger (sim driver)",
        "sim",
        Delivery.LOSSLESS,
    ),
    KeySpec(_doc(_K.sim_pan()), "PanCommand", "camera (sim driver)", "sim", Delivery.LOSSLESS),
    KeySpec(_doc(_K.sim_imu()), "ImuSample", "sim", "motion (sim driver)", Delivery.LATEST),
    KeySpec(_doc(_K.sim_gps()), "GpsFix", "sim", "motion (sim driver)", Delivery.LATEST),
    KeySpec(
        _doc(_K.sim_dock(0)).replace("/0", "/<dock>"),
        "ChargeStatus",
        "sim",
        "charger (sim driver)",
        Delivery.LATEST,
    ),
)


def catalogue_markdown() -> str:
    rows = [
        "| key expression | schema | publisher | subscribers | delivery |",
        "| --- | --- | --- | --- | --- |",
    ]
    for spec in CATALOGUE:
        rows.append(
            f"| `{spec.key}` | {spec.schema} | {spec.publisher} | {spec.subscribers} | "
            f"{spec.delivery.value} |"
        )
    return "\n".join(rows) + "\n"
