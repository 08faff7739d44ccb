"""Every message swarmdock exchanges over Zenoh, as strict pydantic v2 models.

Conventions (the wire contract, also in the exported JSON Schemas under ``schemas/json``):

* Every message carries ``schema_version``, ``sender_id`` (``<vehicle>/<service>``),
  ``capture_ns`` (when the measured thing happened, on the swarm clock) and ``publish_ns``
  (when this message was sent, on the swarm clock). Times are integer nanoseconds.
* Unknown fields are rejected, numbers are range-checked, and NaN/inf are refused.
* Normalised image coordinates: origin at the image centre, each axis in [-1, 1],
  (-1, -1) bottom-left, (1, 1) top-right, in the world-upright orientation.
* Body frame: x forward (bow), y starboard, z down; yaw rate positive clockwise seen from above.
* Payload encoding: UTF-8 JSON of the model. Frames are the exception: the Zenoh payload is the
  encoded image (JPEG by default) and the attachment is the JSON of :class:`FrameHeader`.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field

from swarmdock.schemas.vehicle import DOCK_COUNT

SCHEMA_VERSION: Literal[1] = 1

Norm = Annotated[float, Field(ge=-1.0, le=1.0)]
Unit = Annotated[float, Field(ge=0.0, le=1.0)]
DockIndex = Annotated[int, Field(ge=0, le=DOCK_COUNT - 1)]
#: nanoseconds; an int64 at most (what clocks, Zenoh and SQLite hold: 2^80 is a forgery)
StampNs = Annotated[int, Field(ge=0, le=2**63 - 1)]
Id = Annotated[str, Field(pattern=r"^[A-Za-z0-9_\-]{1,64}$")]
SenderId = Annotated[str, Field(pattern=r"^[A-Za-z0-9_\-]{1,64}(/[A-Za-z0-9_\-]{1,64})?$")]


class Message(BaseModel):
    """Base of every wire message: version, sender and the two timestamps."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, allow_inf_nan=False, strict=False, validate_default=True
    )
    schema_version: Literal[1] = SCHEMA_VERSION
    sender_id: SenderId
    capture_ns: StampNs
    publish_ns: StampNs

    #: key family in :mod:`swarmdock.schemas.keys` this model travels on (documentation only)
    topic: ClassVar[str] = ""
    #: the largest encoded message a subscriber reads (larger ones are dropped unread, counted
    #: with the reason): the key's own limit, as each key carries one model. Commands and
    #: protocol steps are a few hundred bytes; tables, logs and statuses can be large
    max_bytes: ClassVar[int] = 256 * 1024


# ---------------------------------------------------------------------------------------------
# Perception
# ---------------------------------------------------------------------------------------------


class ImageEncoding(StrEnum):
    JPEG = "jpeg"
    BGR8 = "bgr8"
    MONO8 = "mono8"


class Mounting(StrEnum):
    """How the raw frame must be rotated to become world-upright."""

    UPRIGHT = "upright"
    CW90 = "cw90"  # rotate the raw frame 90 deg clockwise to get it upright (raw left = world up)
    CCW90 = "ccw90"


class HorizonLine(BaseModel):
    """A horizon in a world-upright frame: ``y = y_centre_px + slope * (x - width_px / 2)``."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    y_centre_px: Annotated[float, Field(ge=-16384.0, le=16384.0)]
    slope: Annotated[float, Field(ge=-1.0, le=1.0)]
    width_px: Annotated[int, Field(gt=0, le=8192)]
    #: image strips whose vote lies on the line
    agreeing: Annotated[int, Field(ge=0, le=256)]


class FrameHeader(Message):
    """Header of one camera frame; the image bytes travel as the Zenoh payload."""

    camera_id: Id
    seq: Annotated[int, Field(ge=0)]
    channel: Literal["rgb", "ir"]
    encoding: ImageEncoding
    width_px: Annotated[int, Field(gt=0, le=8192)]
    height_px: Annotated[int, Field(gt=0, le=8192)]
    mounting: Mounting
    pan_angle_rad: Annotated[float, Field(ge=-7.0, le=7.0)]
    pan_moving: bool
    dock_index: DockIndex
    #: a recording's frame number (0-based) and media time, when the source is a file
    source_index: Annotated[int, Field(ge=0)] | None = None
    media_time_s: Annotated[float, Field(ge=0.0)] | None = None
    #: the horizon the camera found in this frame, estimated once for every consumer (the
    #: detectors' ROIs): ``horizon_estimated`` false when the camera made no estimate (each
    #: consumer then makes its own); true with ``horizon`` None when no horizon stands out
    horizon_estimated: bool = False
    horizon: HorizonLine | None = None


class BoxNorm(BaseModel):
    """Axis-aligned box in normalised world-upright image coordinates."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    x_min: Norm
    y_min: Norm
    x_max: Norm
    y_max: Norm


class DetectionSource(StrEnum):
    HUE = "hue"
    NN = "nn"
    IR = "ir"


class Detection(Message):
    """One detector's answer for one frame. ``capture_ns`` is the frame's capture time."""

    source: DetectionSource
    frame_seq: Annotated[int, Field(ge=0)]
    detected: bool
    ex_norm: Norm = 0.0
    ey_norm: Norm = 0.0
    box: BoxNorm | None = None
    score: Unit = 0.0
    pan_moving: bool = False
    processing_s: Annotated[float, Field(ge=0.0, le=60.0)] = 0.0


class Track(Message):
    """Fused output of the tracking filter. ``valid`` false means: do not steer on it."""

    valid: bool
    ex_norm: Norm = 0.0
    ey_norm: Norm = 0.0
    vx_norm_per_s: Annotated[float, Field(ge=-100.0, le=100.0)] = 0.0
    vy_norm_per_s: Annotated[float, Field(ge=-100.0, le=100.0)] = 0.0
    var_x: Annotated[float, Field(ge=0.0, le=1e6)] = 0.0
    var_y: Annotated[float, Field(ge=0.0, le=1e6)] = 0.0
    sources: list[DetectionSource] = Field(default_factory=list, max_length=3)
    consecutive_frames: Annotated[int, Field(ge=0)] = 0
    since_measurement_s: Annotated[float, Field(ge=0.0)] = 0.0
    reason: str = Field(default="", max_length=200)


# ---------------------------------------------------------------------------------------------
# Docking
# ---------------------------------------------------------------------------------------------


class DockingPhase(StrEnum):
    IDLE = "idle"  # holding position, nothing to do or docked aMussels charging
    PAN = "pan"  # turning / fine-aligning the camera to the chosen dock
    SEARCH = "search"
    APPROACH = "approach"
    GRASP = "grasp"  # latch closing, waiting for the charging rising edge
    BACKOFF = "backoff"  # failed grasp: open and back away before retrying
    UNDOCK = "undock"
    GOTO = "goto"  # driving to a point of the mission's local frame (GPS)
    SAFE_STOP = "safe_stop"  # an input went stale: zero speed references until it returns


class WaterCondition(StrEnum):
    CALM = "calm"
    TURBULENT = "turbulent"


class DockingState(Message):
    phase: DockingPhase
    dock_index: DockIndex | None = None
    target_amussel_id: Id | None = None
    attempt: Annotated[int, Field(ge=0)] = 0
    retries: Annotated[int, Field(ge=0)] = 0
    condition: WaterCondition = WaterCondition.CALM
    occupied_docks: dict[str, Id] = Field(default_factory=dict)
    reason: str = Field(default="", max_length=300)
    #: whether docking now takes the align service's fine-alignment (its pan phase, with
    #: alignment on): the align service's SIFT runs only then. None: not said (measure as if so)
    aligning: bool | None = None


class DockingEventKind(StrEnum):
    PHASE_CHANGED = "phase_changed"
    ATTEMPT_STARTED = "attempt_started"
    TARGET_FOUND = "target_found"
    TARGET_LOST = "target_lost"
    #: a target seen where the aMussel asked for cannot be (by its reported position): not taken
    TARGET_REJECTED = "target_rejected"
    LATCH_CLOSED = "latch_closed"
    DOCKED = "docked"
    GRASP_FAILED = "grasp_failed"
    ATTEMPT_FAILED = "attempt_failed"
    UNDOCKED = "undocked"
    CONDITION_CHANGED = "condition_changed"
    SAFE_STOP = "safe_stop"
    ABORTED = "aborted"
    ARRIVED = "arrived"


class DockingEvent(Message):
    kind: DockingEventKind
    phase: DockingPhase
    dock_index: DockIndex | None = None
    amussel_id: Id | None = None
    attempt: Annotated[int, Field(ge=0)] = 0
    message: str = Field(default="", max_length=500)
    duration_s: Annotated[float, Field(ge=0.0)] | None = None


class VelocityCommand(Message):
    """Speed references for the aPad's low-level surge / sway / yaw-rate controllers."""

    max_bytes: ClassVar[int] = 4 * 1024

    surge_mps: Annotated[float, Field(ge=-2.0, le=2.0)]
    sway_mps: Annotated[float, Field(ge=-2.0, le=2.0)]
    yaw_rate_radps: Annotated[float, Field(ge=-3.0, le=3.0)]
    #: the frame that caused this command (for latency measurement); 0 when none
    cause_capture_ns: StampNs = 0
    reason: str = Field(default="", max_length=200)


class LatchAction(StrEnum):
    OPEN = "open"
    CLOSE = "close"


class LatchCommand(Message):
    max_bytes: ClassVar[int] = 4 * 1024
    dock_index: DockIndex
    action: LatchAction


class PanCommand(Message):
    """Turn the camera to look over ``dock_index``, plus a fine-alignment offset."""

    max_bytes: ClassVar[int] = 4 * 1024

    dock_index: DockIndex
    fine_offset_rad: Annotated[float, Field(ge=-0.5, le=0.5)] = 0.0


class PanState(Message):
    angle_rad: Annotated[float, Field(ge=-7.0, le=7.0)]
    target_angle_rad: Annotated[float, Field(ge=-7.0, le=7.0)]
    dock_index: DockIndex
    moving: bool
    #: pan commands applied so far (a new command re-opens the fine-alignment window even when
    #: it asks for the angle the pan already holds)
    commands: Annotated[int, Field(ge=0)] = 0


class LatchState(StrEnum):
    OPEN = "open"
    CLOSING = "closing"
    CLOSED = "closed"
    OPENING = "opening"
    FAULT = "fault"


class ChargeStatus(Message):
    """State of one dock's latch and coils, from the dock board."""

    dock_index: DockIndex
    latch: LatchState
    charging: bool
    coil_voltage_v: Annotated[float, Field(ge=0.0, le=60.0)] = 0.0
    coil_current_a: Annotated[float, Field(ge=0.0, le=20.0)] = 0.0
    amussel_id: Id | None = None


class DockAlarm(StrEnum):
    CHARGING_STOPPED = "charging_stopped"
    NO_CURRENT = "no_current"
    BATTERY_NOT_RISING = "battery_not_rising"


class DockEnergy(Message):
    """The charger monitor's view of one dock: edges, energy delivered, the docked aMussel's own
    battery report, alarms."""

    dock_index: DockIndex
    charging: bool
    latched: bool
    edge: Literal["rising", "falling"] | None = None
    power_w: Annotated[float, Field(ge=0.0, le=1200.0)] = 0.0
    energy_wh: Annotated[float, Field(ge=0.0, le=1e7)] = 0.0
    session_energy_wh: Annotated[float, Field(ge=0.0, le=1e7)] = 0.0
    amussel_id: Id | None = None
    amussel_soc: Unit | None = None
    alarms: list[DockAlarm] = Field(default_factory=list, max_length=8)


class ImuSample(Message):
    roll_rad: Annotated[float, Field(ge=-3.2, le=3.2)]
    pitch_rad: Annotated[float, Field(ge=-3.2, le=3.2)]
    yaw_rad: Annotated[float, Field(ge=-7.0, le=7.0)]
    roll_rate_radps: Annotated[float, Field(ge=-50.0, le=50.0)]
    pitch_rate_radps: Annotated[float, Field(ge=-50.0, le=50.0)]
    yaw_rate_radps: Annotated[float, Field(ge=-50.0, le=50.0)]
    accel_x_mps2: Annotated[float, Field(ge=-200.0, le=200.0)]
    accel_y_mps2: Annotated[float, Field(ge=-200.0, le=200.0)]
    accel_z_mps2: Annotated[float, Field(ge=-200.0, le=200.0)]


class GpsFix(Message):
    north_m: float
    east_m: float
    std_m: Annotated[float, Field(ge=0.0, le=1000.0)]
    rtk: bool = False


# ---------------------------------------------------------------------------------------------
# aMussels and the swarm
# ---------------------------------------------------------------------------------------------


class AMusselMode(StrEnum):
    SURFACE = "surface"
    SINK = "sink"
    HOVER = "hover"
    DOCKED = "docked"


class AMusselStatus(Message):
    amussel_id: Id
    mode: AMusselMode
    battery_soc: Unit
    battery_voltage_v: Annotated[float, Field(ge=0.0, le=30.0)]
    north_m: float | None = None
    east_m: float | None = None
    docked_to: Id | None = None
    charging: bool = False
    #: at the aMussel's predicted consumption, hours until the battery is empty
    hours_to_empty: Annotated[float, Field(ge=0.0, le=1e5)] | None = None
    data_backlog_bytes: Annotated[int, Field(ge=0)] = 0


class DockingRequest(Message):
    """An aMussel asks to be docked (to charge and/or upload its data)."""

    request_id: Id
    amussel_id: Id
    battery_soc: Unit
    north_m: float | None = None
    east_m: float | None = None
    data_backlog_bytes: Annotated[int, Field(ge=0)] = 0
    reason: Literal["low_battery", "data_upload", "scheduled"] = "low_battery"
    hours_to_empty: Annotated[float, Field(ge=0.0, le=1e5)] | None = None
    #: 0 (can wait) .. 1 (empty within the hour), from the aMussel's own prediction
    urgency: Unit = 0.0
    #: how long the request stands unserved before it expires (a dead aMussel's last request
    #: stands that long too)
    ttl_s: Annotated[float, Field(gt=0.0, le=30 * 86400.0)] = 3 * 86400.0
    #: the aMussel's station, where a relocating aPad lets it go after charging
    home_north_m: Annotated[float, Field(ge=-1e6, le=1e6)] | None = None
    home_east_m: Annotated[float, Field(ge=-1e6, le=1e6)] | None = None


class RequestState(StrEnum):
    """A docking request's life (docs/swarm.md): open -> claimed -> approaching -> docked ->
    charging -> released (-> relocated); or expired / cancelled / failed with a reason. A failed
    attempt goes back to open with the next claim epoch."""

    OPEN = "open"
    CLAIMED = "claimed"  # one aPad dock holds the quorum lease
    APPROACHING = "approaching"  # that aPad is driving / docking to it
    DOCKED = "docked"  # latched and charging confirmed
    CHARGING = "charging"
    RELEASED = "released"  # served: let go where it was
    RELOCATED = "relocated"  # served: carried to a point and let go there
    EXPIRED = "expired"  # nobody served it within its time to live
    CANCELLED = "cancelled"  # the aMussel (or an operator) withdrew it
    FAILED = "failed"  # the attempt failed; the request is open again (next epoch)


#: states after which a request never changes again
TERMINAL_STATES = frozenset(
    {RequestState.RELEASED, RequestState.RELOCATED, RequestState.EXPIRED, RequestState.CANCELLED}
)


class RequestEvent(Message):
    """One transition of one docking request, and (as the newest one) its current state.
    ``epoch`` numbers the claims of one request; a higher epoch supersedes a lower one."""

    request_id: Id
    amussel_id: Id
    state: RequestState
    epoch: Annotated[int, Field(ge=0)] = 0
    apad_id: Id | None = None
    dock_index: DockIndex | None = None
    battery_soc: Unit | None = None
    energy_wh: Annotated[float, Field(ge=0.0, le=1e6)] = 0.0
    reason: str = Field(default="", max_length=300)


class VoteAsk(Message):
    """A broker asks every broker of the swarm for its vote on one request (a quorum lease):
    to claim, to renew a claim it holds, or to give it back (``release``)."""

    max_bytes: ClassVar[int] = 4 * 1024

    request_id: Id
    amussel_id: Id
    candidate: Id  # the asking aPad
    dock_index: DockIndex | None = None
    epoch: Annotated[int, Field(ge=0)]
    lease_s: Annotated[float, Field(gt=0.0, le=3600.0)]
    release: bool = False


class VoteReply(Message):
    max_bytes: ClassVar[int] = 4 * 1024
    voter: Id
    request_id: Id
    granted: bool
    holder: Id | None = None  # who holds this voter's vote now
    epoch: Annotated[int, Field(ge=0)] = 0
    lease_left_s: Annotated[float, Field(ge=0.0, le=3600.0)] = 0.0
    reason: str = Field(default="", max_length=300)


class ApadStatus(Message):
    """What an aPad's broker tells the swarm about its vehicle, for the schedulers."""

    apad_id: Id
    north_m: float | None = None
    east_m: float | None = None
    free_docks: list[DockIndex] = Field(default_factory=list, max_length=DOCK_COUNT)
    energy_wh: Annotated[float, Field(ge=0.0, le=1e6)] = 0.0
    busy_request: Id | None = None
    queue: list[Id] = Field(default_factory=list, max_length=64)


class RequestTable(Message):
    """A broker's answer to ``requests``: the current state of every request it knows, and the
    aMussels' own requests (positions, batteries) as last heard."""

    max_bytes: ClassVar[int] = 2 * 1024 * 1024

    broker: Id
    requests: list[RequestEvent] = Field(default_factory=list, max_length=100_000)
    asks: list[DockingRequest] = Field(default_factory=list, max_length=100_000)


class ClaimCommand(Message):
    """Ask a broker to claim one request for its aPad now (an operator, a shore scheduler)."""

    max_bytes: ClassVar[int] = 4 * 1024

    request_id: Id
    dock_index: DockIndex | None = None


class ClaimReply(Message):
    ok: bool
    request_id: Id
    epoch: Annotated[int, Field(ge=0)] = 0
    votes: Annotated[int, Field(ge=0)] = 0
    needed: Annotated[int, Field(ge=0)] = 0
    reason: str = Field(default="", max_length=1000)


class StepSync(Message):
    """Lockstep swarm simulation: the world asks each broker to finish its work up to
    ``sim_time_ns`` before the world advances."""

    sim_time_ns: StampNs


class StepDone(Message):
    max_bytes: ClassVar[int] = 4 * 1024
    broker: Id
    sim_time_ns: StampNs


class DataLogChunk(Message):
    max_bytes: ClassVar[int] = 2 * 1024 * 1024
    amussel_id: Id
    log_id: Id
    chunk_index: Annotated[int, Field(ge=0)]
    chunk_count: Annotated[int, Field(ge=1)]
    #: the aPad whose store takes it (the one the aMussel is docked to)
    to_apad: Id
    data_b64: str = Field(max_length=1_400_000)
    crc32: Annotated[int, Field(ge=0, le=0xFFFFFFFF)]


class DataLogAck(Message):
    max_bytes: ClassVar[int] = 4 * 1024
    apad_id: Id
    amussel_id: Id
    log_id: Id
    chunk_index: Annotated[int, Field(ge=0)]
    ok: bool
    reason: str = Field(default="", max_length=300)


# ---------------------------------------------------------------------------------------------
# Service health and time
# ---------------------------------------------------------------------------------------------


class ServiceState(StrEnum):
    STARTING = "starting"
    RUNNING = "running"
    DEGRADED = "degraded"
    STOPPING = "stopping"


class Heartbeat(Message):
    max_bytes: ClassVar[int] = 4 * 1024
    service: Id
    seq: Annotated[int, Field(ge=0)]
    state: ServiceState


class PanAlignment(Message):
    """Where the dock's fixed parts are in a frame taken with the pan at rest (capture_ns is the
    frame's): the fine correction for the pan, measured by the align service."""

    dock_index: DockIndex
    found: bool
    offset_px: Annotated[float, Field(ge=-4096.0, le=4096.0)] = 0.0
    offset_rad: Annotated[float, Field(ge=-1.6, le=1.6)] = 0.0
    matches: Annotated[int, Field(ge=0)] = 0


class WaterConditionReport(Message):
    """The water condition the IMU's owner classifies from the wave motion (hysteresis)."""

    condition: WaterCondition
    #: RMS roll / pitch rate over the window
    level_radps: Annotated[float, Field(ge=0.0, le=100.0)]


class DeclarationKind(StrEnum):
    PUBLISHER = "publisher"
    SUBSCRIBER = "subscriber"
    QUERYABLE = "queryable"
    QUERIER = "querier"
    LIVELINESS = "liveliness"
    LIVELINESS_WATCH = "liveliness-watch"


class Declaration(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    kind: DeclarationKind
    key: str = Field(max_length=512)


class ServiceStatus(Message):
    max_bytes: ClassVar[int] = 2 * 1024 * 1024
    service: Id
    vehicle_id: Id
    state: ServiceState
    uptime_s: Annotated[float, Field(ge=0.0)]
    pid: Annotated[int, Field(ge=0)]
    received: dict[str, int] = Field(default_factory=dict)
    rejected: dict[str, int] = Field(default_factory=dict)
    last_error: str = Field(default="", max_length=1000)
    detail: dict[str, Any] = Field(default_factory=dict)
    #: what the service declared on the bus (checked against the wiring file by a test)
    declared: list[Declaration] = Field(default_factory=list)


class ClockTick(Message):
    """The swarm clock, published by the simulator (or not at all, on wall time)."""

    max_bytes: ClassVar[int] = 4 * 1024

    sim_time_ns: StampNs
    speed: Annotated[float, Field(gt=0.0, le=1000.0)]
    paused: bool = False


class SimStepRequest(Message):
    """Stepped simulation: advance the world (and the swarm clock) by ``duration_s``."""

    max_bytes: ClassVar[int] = 4 * 1024

    duration_s: Annotated[float, Field(gt=0.0, le=3600.0)]


class LockstepReport(Message):
    """Lockstep simulation: one service of the loop says it has done its work for the swarm
    clock's ``sim_time_ns`` (every thread of it waits), what it has put and what has reached it
    (cumulative counts per concrete key), and when it next has work. The simulator advances the
    world only once every service has said so and no message is still on its way."""

    max_bytes: ClassVar[int] = 64 * 1024
    service: Id
    sim_time_ns: StampNs
    #: the earliest clock time a thread of it sleeps until (None: it waits for messages only)
    next_ns: StampNs | None = None
    #: messages that arrived during this step, held until the next one, for a service that
    #: wakes on messages (it wants the next step soon)
    pending: Annotated[int, Field(ge=0)] = 0
    #: every thread of it sleeps on the clock until ``next_ns``: nothing but that tick wakes it,
    #: so the report holds for every step before then (no report is said for each of them)
    asleep: bool = False
    sent: dict[str, Annotated[int, Field(ge=0)]] = Field(default_factory=dict, max_length=500)
    #: per subscription (its key expression): arrivals per concrete key
    arrived: dict[str, dict[str, Annotated[int, Field(ge=0)]]] = Field(
        default_factory=dict, max_length=100
    )


# ---------------------------------------------------------------------------------------------
# Request / reply: docking commands (the mission API)
# ---------------------------------------------------------------------------------------------


class DockingAction(StrEnum):
    DOCK = "dock"
    UNDOCK = "undock"
    ABORT = "abort"
    STATUS = "status"
    GOTO = "goto"


class DockingCommand(Message):
    max_bytes: ClassVar[int] = 4 * 1024
    action: DockingAction
    dock_index: DockIndex | None = None
    amussel_id: Id | None = None
    #: goto: the target in the mission's local frame, and how close counts as there
    north_m: Annotated[float, Field(ge=-1e6, le=1e6)] | None = None
    east_m: Annotated[float, Field(ge=-1e6, le=1e6)] | None = None
    tolerance_m: Annotated[float, Field(gt=0.0, le=100.0)] = 0.5


class ReplyCode(StrEnum):
    OK = "ok"
    BUSY = "busy"
    DOCK_OCCUPIED = "dock_occupied"
    DOCK_EMPTY = "dock_empty"
    BAD_REQUEST = "bad_request"
    UNSAFE = "unsafe"
    INTERNAL = "internal"


class DockingReply(Message):
    ok: bool
    code: ReplyCode
    message: str = Field(default="", max_length=500)
    state: DockingState | None = None


# ---------------------------------------------------------------------------------------------
# Simulator: ground truth and the simulated hardware's own wire
# ---------------------------------------------------------------------------------------------


class BodyPose(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    north_m: float
    east_m: float
    down_m: float = 0.0
    yaw_rad: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0


class SimAMussel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    amussel_id: Id
    pose: BodyPose
    mode: AMusselMode
    docked_dock: DockIndex | None = None
    battery_soc: Unit


class SimDistractor(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    kind: Literal["debris", "lily_pad"]
    north_m: float
    east_m: float
    radius_m: Annotated[float, Field(gt=0.0, le=5.0)]
    hue_deg: Annotated[float, Field(ge=0.0, le=360.0)]


class SimWorldState(Message):
    """Ground truth of the simulated world; what the simulated camera renders."""

    max_bytes: ClassVar[int] = 2 * 1024 * 1024

    apad_id: Id
    apad: BodyPose
    pan_angle_rad: float
    pan_moving: bool
    pan_dock_index: DockIndex
    amussels: list[SimAMussel] = Field(max_length=256)
    distractors: list[SimDistractor] = Field(default_factory=list, max_length=256)
    wave_height_m: Annotated[float, Field(ge=0.0, le=10.0)]
    wave_period_s: Annotated[float, Field(gt=0.0, le=60.0)]
    sun_elevation_rad: Annotated[float, Field(ge=-0.5, le=1.6)]
    seed: Annotated[int, Field(ge=0)]
    sim_time_ns: StampNs


ALL_MESSAGES: tuple[type[Message], ...] = (
    FrameHeader,
    Detection,
    Track,
    DockingState,
    DockingEvent,
    VelocityCommand,
    LatchCommand,
    PanCommand,
    PanState,
    PanAlignment,
    WaterConditionReport,
    ChargeStatus,
    DockEnergy,
    ImuSample,
    GpsFix,
    AMusselStatus,
    DockingRequest,
    RequestEvent,
    VoteAsk,
    VoteReply,
    ApadStatus,
    RequestTable,
    ClaimCommand,
    ClaimReply,
    StepSync,
    StepDone,
    DataLogChunk,
    DataLogAck,
    Heartbeat,
    ServiceStatus,
    ClockTick,
    SimStepRequest,
    LockstepReport,
    DockingCommand,
    DockingReply,
    SimWorldState,
)


def field_bounds(model: type[BaseModel], field: str) -> tuple[float | None, float | None]:
    """The (lower, upper) bounds a model puts on a numeric field (None: unbounded), so drivers
    can check a reading against the same range the message will (one source of truth)."""
    lo: float | None = None
    hi: float | None = None
    for c in model.model_fields[field].metadata:
        for name in ("ge", "gt"):
            if getattr(c, name, None) is not None:
                lo = float(getattr(c, name))
        for name in ("le", "lt"):
            if getattr(c, name, None) is not None:
                hi = float(getattr(c, name))
    return lo, hi
