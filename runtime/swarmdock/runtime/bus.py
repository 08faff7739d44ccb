"""The bus: a thin typed layer over one ``zenoh.Session``.

Back-pressure is chosen per stream, never implied:

* ``latest_only=True``: the publisher uses DROP congestion control and the receiving
  :class:`Inbox` keeps only the newest sample (frames, tracks, states). A slow subscriber never
  accumulates lag.
* ``latest_only=False``: the publisher uses BLOCK congestion control with reliable transport and
  the inbox is an unbounded FIFO (requests, commands, events, data logs): nothing is lost.

Zenoh callbacks only copy the sample's bytes into the inbox and wake the service's loop; decoding
and validation happen on the service's own thread when it takes messages, so a malformed payload
is logged (with its reason) and dropped there and can never kill a Zenoh thread or the service.
"""

from __future__ import annotations

import collections
import ctypes
import ctypes.util
import json
import logging
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import zenoh
import zenoh.ext
import zenoh.handlers
import zenoh.shm

from swarmdock.runtime.clock import BusClock
from swarmdock.runtime.errors import BusError
from swarmdock.runtime.lockstep import IDLE_WAIT_S, Counts, Reporter, step_of
from swarmdock.runtime.log import kv
from swarmdock.runtime.settings import ZenohSettings
from swarmdock.schemas.codec import decode, encode
from swarmdock.schemas.errors import DecodeError
from swarmdock.schemas.messages import (
    Declaration,
    DeclarationKind,
    FrameHeader,
    ImageEncoding,
    Message,
)

M = TypeVar("M", bound=Message)
R = TypeVar("R", bound=Message)

_log = logging.getLogger("swarmdock.bus")


def zenoh_config(settings: ZenohSettings) -> zenoh.Config:
    conf = zenoh.Config()
    try:
        conf.insert_json5("mode", f'"{settings.mode}"')
        conf.insert_json5(
            "scouting/multicast/enabled", "true" if settings.multicast_scouting else "false"
        )
        # the advanced publishers and subscribers (history, miss detection) need timestamps
        conf.insert_json5("timestamping/enabled", "{router: true, peer: true, client: true}")
        # no message larger than the largest any key takes is reassembled (Zenoh's default is
        # 1 GiB, and its buffers stayed grown after a 50 MB message: +60-115 MB a service)
        conf.insert_json5("transport/link/rx/max_message_size", str(MAX_WIRE_BYTES))
        if settings.connect:
            conf.insert_json5("connect/endpoints", _json_list(settings.connect))
        if settings.listen:
            conf.insert_json5("listen/endpoints", _json_list(settings.listen))
        if settings.tls is not None:
            conf.insert_json5("transport/link/tls", json.dumps(tls_config(settings)))
        if settings.access_control is not None:
            try:
                doc = json.loads(settings.access_control.read_text())
            except (OSError, ValueError) as exc:
                raise BusError(f"access_control {settings.access_control}: {exc}") from None
            conf.insert_json5("access_control", json.dumps(doc))
        for path, value in settings.extra.items():
            conf.insert_json5(path, value)
    except zenoh.ZError as exc:
        raise BusError(f"invalid Zenoh configuration: {exc}") from None
    return conf


def tls_config(settings: ZenohSettings) -> dict[str, Any]:
    """Zenoh's transport/link/tls section for one identity (the same certificate whether this
    program listens or connects)."""
    assert settings.tls is not None
    t = settings.tls
    cert, key = str(t.certificate), str(t.private_key)
    return {
        "root_ca_certificate": str(t.root_ca),
        "enable_mtls": t.mtls,
        "listen_certificate": cert,
        "listen_private_key": key,
        "connect_certificate": cert,
        "connect_private_key": key,
        # vehicles reach each other by address over WiFi: the CA and mTLS are what is checked
        "verify_name_on_connect": False,
    }


def _json_list(items: list[str]) -> str:
    return "[" + ",".join(f'"{e}"' for e in items) + "]"


def open_session(settings: ZenohSettings) -> zenoh.Session:
    zenoh.try_init_log_from_env()  # type: ignore[no-untyped-call]
    try:
        return zenoh.open(zenoh_config(settings))
    except zenoh.ZError as exc:
        raise BusError(
            f"cannot open Zenoh session (mode={settings.mode}, connect={settings.connect}, "
            f"listen={settings.listen}): {exc}"
        ) from None


@dataclass
class Counters:
    """Per-key counts of received and rejected payloads, reported by the status queryable."""

    received: collections.Counter[str] = field(default_factory=collections.Counter)
    rejected: collections.Counter[str] = field(default_factory=collections.Counter)
    last_error: str = ""
    # Zenoh's threads and the service loop count the same key: ``c[k] += 1`` is a read and a
    # write, and two of them at once lose one
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def reject(self, key: str, why: str) -> None:
        with self._lock:
            self.rejected[key] += 1
            self.last_error = why

    def receive(self, key: str) -> None:
        with self._lock:
            self.received[key] += 1


class Waker:
    """Wakes a service loop when any of its inboxes receives something."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._flag = False

    def notify(self) -> None:
        with self._cond:
            self._flag = True
            self._cond.notify_all()

    def notify_after(self, change: Callable[[], None]) -> None:
        """``change()`` and the wake-up as one step (lockstep: the clock moves and the loop
        wakes together, so the loop cannot begin to wait at the new time without seeing it)."""
        with self._cond:
            change()
            self._flag = True
            self._cond.notify_all()

    def wait(self, timeout_s: float, lockstep: Reporter | None = None) -> bool:
        with self._cond:
            if not self._flag:
                if lockstep is not None:
                    lockstep.wait_begins(None)
                    timeout_s = max(timeout_s, IDLE_WAIT_S)  # a tick or a message wakes it
                self._cond.wait(timeout_s)
                if lockstep is not None:
                    lockstep.wait_ends()
            woke, self._flag = self._flag, False
            return woke


@dataclass(frozen=True, slots=True)
class Received(Generic[M]):
    key: str
    message: M
    #: the raw payload, for frames (the message is then the header): bytes, or Zenoh's own
    #: buffer until :attr:`payload` is first read (a frame its consumer skips, as the pan
    #: alignment skips most, is never copied out: ~0.9 MB each)
    raw: Any = b""

    @property
    def payload(self) -> bytes:
        raw = self.raw
        if isinstance(raw, bytes):
            return raw
        data: bytes = raw.to_bytes()
        object.__setattr__(self, "raw", data)  # copied once, however often it is read
        return data


#: the largest payload a subscription takes: a raw 1080p BGR frame for frames, far more than any
#: message needs otherwise (a 50 MB message is refused before it is even copied)
MAX_FRAME_BYTES = 8 * 1024 * 1024
MAX_MESSAGE_BYTES = 2 * 1024 * 1024  # a DataLogChunk carries up to 1.4 MB of base64
MAX_ATTACHMENT_BYTES = 16 * 1024
#: what Zenoh itself reassembles at most: a frame and its header, with room to spare
MAX_WIRE_BYTES = 2 * MAX_FRAME_BYTES
#: a lossless inbox holds at most this many messages; beyond, the oldest is dropped and counted
#: (bounded memory under a flood; lost data is reported, never silent)
MAX_QUEUE = 10_000


class _Trimmer:
    """Hands the memory Zenoh reassembled an oversized message in back to the system, soon
    after the message was dropped: glibc keeps freed heap in its arenas, and 5 x 50 MB on a
    command key left a service ~115 MB larger for good (glibc's ``malloc_trim``; elsewhere a
    no-op)."""

    DELAY_S = 0.5

    def __init__(self) -> None:
        name = ctypes.util.find_library("c")
        libc = ctypes.CDLL(name) if name else None
        self._trim = getattr(libc, "malloc_trim", None)
        self._lock = threading.Lock()
        self._pending = False
        self.trims = 0

    def soon(self) -> None:
        if self._trim is None:
            return
        with self._lock:
            if self._pending:
                return
            self._pending = True
        t = threading.Timer(self.DELAY_S, self._run)
        t.daemon = True
        t.start()

    def _run(self, again: bool = True) -> None:
        with self._lock:
            self._pending = False
        assert self._trim is not None
        self._trim(0)
        self.trims += 1
        if again:  # Zenoh may still be freeing the last of it: once more, a little later
            t = threading.Timer(4 * self.DELAY_S, self._run, kwargs={"again": False})
            t.daemon = True
            t.start()


TRIMMER = _Trimmer()


#: an inbox's message: concrete key, payload, attachment, and (lockstep) its step and sender
#: (key, payload: a frame's may still be Zenoh's buffer, attachment, step, sender)
_Item = tuple[str, "bytes | zenoh.ZBytes", bytes | None, int, str]


def _step_and_sender(item: _Item) -> tuple[int, str]:
    return item[3], item[4]


class Inbox(Generic[M]):
    """Messages of one subscription, validated when taken."""

    def __init__(
        self,
        model: type[M],
        key: str,
        *,
        latest_only: bool,
        waker: Waker,
        counters: Counters,
        frames: bool = False,
        too_new: Callable[[int], str] | None = None,
        counts: Counts | None = None,
        step_clock: BusClock | None = None,
        wakes: bool = True,
    ) -> None:
        self.model = model
        #: a message here wakes the service's loop and, in lockstep, asks for the next step
        #: at once (False: the service reads this inbox at its own period)
        self.wakes = wakes
        #: lockstep: the bus's counts of arrivals, and (in a service of the loop) the clock
        #: arrivals are tagged with: a message that arrives during a step is taken from the
        #: next step on
        self._counts = counts
        self._step_clock = step_clock
        self._too_new = too_new
        self.key = key
        self.latest_only = latest_only
        self._frames = frames
        self._waker = waker
        self._counters = counters
        self._queue: collections.deque[_Item] = (
            collections.deque(maxlen=1)
            if latest_only and step_clock is None
            else collections.deque()
        )
        self._lock = threading.Lock()
        self._sub: Any = None

    # called on a Zenoh thread: size check, copy and wake, nothing else
    def _on_sample(self, sample: zenoh.Sample) -> None:
        # the key's own limit (its model's), frames' images and every message under the caps
        limit = MAX_FRAME_BYTES if self._frames else min(MAX_MESSAGE_BYTES, self.model.max_bytes)
        size = len(sample.payload)
        att_size = len(sample.attachment) if sample.attachment is not None else 0
        if size > limit or att_size > MAX_ATTACHMENT_BYTES:
            self._counters.reject(
                self.key,
                f"{sample.key_expr}: payload of {size} bytes (attachment {att_size}) over the "
                f"limit of {limit} ({MAX_ATTACHMENT_BYTES}): dropped unread",
            )
            if size > 1024 * 1024:  # a big one: its reassembly buffers are worth giving back
                TRIMMER.soon()
            return
        attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
        key = str(sample.key_expr)
        # a frame's image stays in Zenoh's buffer until read (a latest-only inbox holds a few;
        # a lossless one copies at once, so that its queue never pins shared memory)
        payload: bytes | zenoh.ZBytes
        if self._frames and self.latest_only:
            payload, stamped = sample.payload, attachment or b""
        else:
            payload = data = sample.payload.to_bytes()
            stamped = (attachment or b"") if self._frames else data
        tag, sender = 0, ""
        if self._step_clock is not None:
            clock = self._step_clock
            tag, sender = step_of(
                stamped,
                clock.now_ns(),
                clock.owner,
                clock.max_jump_ns,
            )
        item = (key, payload, attachment, tag, sender)
        with self._lock:
            if not self.latest_only and len(self._queue) >= MAX_QUEUE:
                self._queue.popleft()
                self._counters.reject(
                    self.key, f"{self.key}: inbox full ({MAX_QUEUE}), oldest dropped"
                )
            if self.latest_only and self._step_clock is not None:
                # per step and sender the newest, of the last two steps (one still to be taken,
                # one held): which sender's message is "the latest" of a step never depends on
                # the order in which they arrived (see take)
                kept = [x for x in self._queue if (x[3], x[4]) != (tag, sender)]
                steps = sorted({x[3] for x in kept} | {tag})[-2:]
                self._queue.clear()
                self._queue.extend(x for x in kept if x[3] in steps)
            self._queue.append(item)
        if self._counts is not None:
            self._counts.arrival(self.key, key)
        if self.wakes or self._step_clock is not None:
            # (lockstep wakes the loop for every arrival, as it always has: the step's
            # reports are timed by it)
            self._waker.notify()

    def _decode(self, item: _Item) -> Received[M] | None:
        key, payload, attachment, _tag, _sender = item
        try:
            if self._frames:
                if attachment is None:
                    raise DecodeError(self.model.__name__, "frame without header attachment")
                message = decode(self.model, attachment)
                if len(payload) == 0:
                    raise DecodeError(self.model.__name__, "frame without image bytes")
            else:  # a message's payload is always copied on arrival
                message = decode(self.model, payload if isinstance(payload, bytes) else b"")
            why = self._too_new(message.publish_ns) if self._too_new else ""
            if why:
                raise DecodeError(self.model.__name__, why)
            return Received(key, message, payload) if self._frames else Received(key, message)
        except DecodeError as exc:
            self._counters.reject(self.key, f"{key}: {exc}")
            _log.warning("rejected payload", extra=kv(key=key, reason=str(exc)))
            return None
        finally:
            # counted last, so that a reader who sees it counted also sees its verdict
            self._counters.receive(self.key)

    def take(self) -> list[Received[M]]:
        """Everything received since the last call (latest-only: at most one), valid ones only
        (lockstep: what arrived before this step)."""
        with self._lock:
            if self._step_clock is None:
                items = list(self._queue)
                self._queue.clear()
            else:
                now = self._step_clock.now_ns()
                # in the order of their steps, and within a step by sender (each sender's own
                # in the order it put them): arrival order across senders is the machine's
                items = sorted((x for x in self._queue if x[3] < now), key=_step_and_sender)
                held = [x for x in self._queue if x[3] >= now]
                self._queue.clear()
                self._queue.extend(held)
                if self.latest_only:
                    items = items[-1:]
        return [r for r in map(self._decode, items) if r is not None]

    def latest(self) -> Received[M] | None:
        got = self.take()
        return got[-1] if got else None

    def pending(self) -> int:
        """How many :meth:`take` would return (at most)."""
        with self._lock:
            if self._step_clock is None:
                return len(self._queue)
            now = self._step_clock.now_ns()
            return sum(1 for x in self._queue if x[3] < now)

    def held(self) -> int:
        """Lockstep: messages that arrived during this step, held for the next one."""
        if self._step_clock is None or not self.wakes:
            return 0
        with self._lock:
            now = self._step_clock.now_ns()
            return sum(1 for x in self._queue if x[3] >= now)


class SharedFrames:
    """A pool of Zenoh shared memory for one publisher's raw frames (``zenoh.shm``): the image
    is written once into a buffer that consumers on this host read in place."""

    POOL_BYTES = 32 * 1024 * 1024  # a dozen 640x480 BGR frames in flight

    def __init__(self) -> None:
        self._provider: Any = None
        self.fallbacks = 0

    def buffer(self, image: bytes) -> Any:
        """A shared buffer holding ``image``, or None (no shared memory here, or the pool is
        full: the frame then travels as plain bytes, counted)."""
        try:
            if self._provider is None:
                self._provider = zenoh.shm.ShmProvider.default_backend(self.POOL_BYTES)
            try:
                buf = self._provider.alloc(len(image))
            except zenoh.ZError:
                self._provider.garbage_collect()
                buf = self._provider.alloc(len(image))
            buf[:] = image  # the one copy: Zenoh hands the buffer itself to local readers
            return buf
        except (zenoh.ZError, AttributeError, TypeError):
            self.fallbacks += 1
            return None


#: how long :meth:`Bus.close` waits for another thread's put to let go of a publisher
UNDECLARE_PATIENCE_S = 1.0


def _undeclare(entity: Any) -> None:
    """Undeclare one Zenoh entity. A put in another thread holds the publisher for as long as
    it runs, and undeclaring it then raises ``RuntimeError("Already borrowed")`` (zenoh-python's
    binding): that close used to fail, leaving the session open. Wait for the put to end."""
    deadline = time.monotonic() + UNDECLARE_PATIENCE_S
    while True:
        try:
            entity.undeclare()
            return
        except zenoh.ZError:  # already gone with its session
            return
        except RuntimeError as exc:
            if "borrow" not in str(exc) or time.monotonic() > deadline:
                _log.warning(
                    "cannot undeclare", extra=kv(entity=type(entity).__name__, reason=str(exc))
                )
                return
            time.sleep(0.001)


class Publisher(Generic[M]):
    """A typed publisher. Once its bus is closed, a put is dropped: a service's other thread
    may still be publishing while the service stops, and the message would be lost anyway."""

    def __init__(
        self,
        inner: Any,
        key: str,
        counts: Counts | None = None,
        shm: SharedFrames | None = None,
        local: Any = None,
        closed: threading.Event | None = None,
    ) -> None:
        #: ``local``: the publisher to this session's own subscribers, put first; ``inner``
        #: then goes to the others only (see :meth:`Bus.publisher`'s ``local_first``)
        self._inner = inner
        self._local = local
        self.key = key
        self._counts = counts
        self._shm = shm
        self._closed = closed

    def _gone(self) -> bool:
        """The bus is closed (its publishers undeclared, or about to be)."""
        return self._closed is not None and self._closed.is_set()

    def put(self, message: M) -> None:
        if self._gone():
            return
        if self._counts is not None:
            self._counts.put(self.key)
        data = encode(message)
        try:
            if self._local is not None:
                self._local.put(data)
            self._inner.put(data)
        except zenoh.ZError:
            if not self._gone():  # undeclared under it by the bus's close: dropped
                raise

    def put_frame(self, header: FrameHeader, image: bytes) -> None:
        """A frame: its header as the attachment, its image bytes as the payload. Raw images go
        through the bus's shared memory (a consumer on this host maps them, no socket copy);
        a consumer on another host gets the same bytes over the network."""
        if self._gone():
            return
        if self._counts is not None:
            self._counts.put(self.key)
        payload: Any = None
        if self._shm is not None and header.encoding != ImageEncoding.JPEG:
            payload = self._shm.buffer(image)
        attachment = encode(header)
        try:
            if self._local is None:
                self._inner.put(image if payload is None else payload, attachment=attachment)
                return
            # one buffer for both puts: the same shared memory reaches both
            data = zenoh.ZBytes(image if payload is None else payload)
            self._local.put(data, attachment=attachment)
            self._inner.put(data, attachment=attachment)
        except zenoh.ZError:
            if not self._gone():
                raise

    def matching(self) -> bool:
        """Whether any subscriber matches this publisher now (work only it needs can wait)."""
        try:  # (the status object itself is always truthy: its ``matching`` says)
            return any(
                bool(p.matching_status.matching)
                for p in (self._inner, self._local)
                if p is not None
            )
        except (AttributeError, zenoh.ZError):
            return True  # an advanced publisher has no status: assume someone listens


class DeferredQueries:
    """Queries a service's main loop answers itself, when it is ready (the lockstep step
    barrier): the Zenoh callback only queues the query and wakes the loop."""

    def __init__(self, waker: Waker) -> None:
        self._items: collections.deque[tuple[Any, bytes]] = collections.deque(maxlen=1000)
        self._lock = threading.Lock()
        self._waker = waker

    def _on_query(self, query: Any) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        with self._lock:
            self._items.append((query, payload))
        self._waker.notify()

    def take(self) -> list[tuple[Any, bytes]]:
        with self._lock:
            items = list(self._items)
            self._items.clear()
        return items

    @staticmethod
    def reply(query: Any, message: Message) -> None:
        try:
            query.reply(query.key_expr, encode(message))
        finally:
            query.drop()

    @staticmethod
    def reply_err(query: Any, why: str) -> None:
        try:
            query.reply_err(why.encode())
        finally:
            query.drop()


class AliveWatch:
    """The set of liveliness tokens currently alive under a key expression."""

    def __init__(self, waker: Waker) -> None:
        self._alive: set[str] = set()
        self._cond = threading.Condition()
        self._waker = waker
        self._sub: Any = None

    def _on_sample(self, sample: zenoh.Sample) -> None:
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(str(sample.key_expr))
            else:
                self._alive.discard(str(sample.key_expr))
            self._cond.notify_all()
        self._waker.notify()

    def alive(self) -> set[str]:
        with self._cond:
            return set(self._alive)

    def wait_for(self, key: str, *, present: bool, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while (key in self._alive) != present:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
            return True


QueryHandler = Callable[[bytes], Message]


class Bus:
    """Typed publish / subscribe / request-reply / liveliness over one Zenoh session."""

    def __init__(self, session: zenoh.Session, *, owns_session: bool = True) -> None:
        self.session = session
        #: False: the session is shared with other services of this process (composition),
        #: whose owner closes it; this bus undeclares only what it declared
        self.owns_session = owns_session
        self.waker = Waker()
        self.counters = Counters()
        self._declared: list[Any] = []
        #: every key this bus declared or asked, in order (the status reply carries it, and a
        #: test holds it to the wiring file)
        self.declarations: list[Declaration] = []
        # a list scan per put would be quadratic in the keys (the swarm simulator puts on
        # hundreds of per-aMussel keys)
        self._noted: set[tuple[DeclarationKind, str]] = set()
        self._queries: collections.deque[tuple[Any, QueryHandler]] = collections.deque()
        self._query_cond = threading.Condition()
        self._query_thread: threading.Thread | None = None
        self._closed = threading.Event()
        #: the clock messages are judged by (set by the runtime); a message published further
        #: ahead of it than ``max_future_s`` (x the clock's speed) is rejected, so a forged
        #: far-future stamp never counts as fresh forever
        self.clock: Any = None
        self.max_future_s = 1.0
        #: lockstep simulation: what this bus puts and receives is counted (set before the
        #: service declares anything), and a service's reporter hooks its waits
        self.counts: Counts | None = None
        self.lockstep: Reporter | None = None
        self._inboxes: list[Inbox[Any]] = []

    def _note(self, kind: DeclarationKind, key: str) -> None:
        if (kind, key) not in self._noted:
            self._noted.add((kind, key))
            self.declarations.append(Declaration(kind=kind, key=key))

    # --- publish / subscribe ---------------------------------------------------------------
    def publisher(
        self,
        key: str,
        *,
        latest_only: bool,
        history: int = 0,
        counted: bool = True,
        shared_memory: bool = False,
        local_first: bool = False,
    ) -> Publisher[Any]:
        """``history`` > 0: a ``zenoh.ext`` advanced publisher that keeps that many samples for
        late joiners and sends heartbeats so subscribers detect and recover missed samples.
        Lockstep: every publisher is reliable (the barrier waits for each message counted).
        ``local_first``: on a session shared with other services of this process, each
        message reaches them before it is sent off the process (two publishers, this
        session's and the rest's): with a subscriber elsewhere too, a put reached one in the
        session in ~60-80 us, and in ~25 us when it went to the session alone (stop 44). For the
        frame -> command path; not in lockstep, which waits for every message anyway."""
        counts = self.counts if counted else None
        local_first = local_first and not self.owns_session and self.counts is None
        if self.counts is not None:
            latest_only = False
        if history > 0:
            try:
                inner: Any = zenoh.ext.declare_advanced_publisher(
                    self.session,
                    key,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE,
                    cache=zenoh.ext.CacheConfig(history),
                    publisher_detection=True,
                    sample_miss_detection=zenoh.ext.MissDetectionConfig(
                        heartbeat=None, sporadic_heartbeat=1.0
                    ),
                )
            except zenoh.ZError as exc:
                raise BusError(f"cannot declare advanced publisher on {key!r}: {exc}") from None
            self._declared.append(inner)
            self._note(DeclarationKind.PUBLISHER, key)
            return Publisher(inner, key, counts, closed=self._closed)
        options: dict[str, Any] = dict(
            congestion_control=(
                zenoh.CongestionControl.DROP if latest_only else zenoh.CongestionControl.BLOCK
            ),
            reliability=zenoh.Reliability.BEST_EFFORT
            if latest_only
            else zenoh.Reliability.RELIABLE,
        )
        local: Any = None
        try:
            if local_first:
                local = self.session.declare_publisher(
                    key, allowed_destination=zenoh.Locality.SESSION_LOCAL, **options
                )
                self._declared.append(local)
                options["allowed_destination"] = zenoh.Locality.REMOTE
            inner = self.session.declare_publisher(key, **options)
        except zenoh.ZError as exc:
            raise BusError(f"cannot declare publisher on {key!r}: {exc}") from None
        self._declared.append(inner)
        self._note(DeclarationKind.PUBLISHER, key)
        shm = SharedFrames() if shared_memory else None
        return Publisher(inner, key, counts, shm, local, closed=self._closed)

    def subscribe(
        self,
        model: type[M],
        key: str,
        *,
        latest_only: bool,
        frames: bool = False,
        history: bool = False,
        wakes: bool = True,
    ) -> Inbox[M]:
        """``history``: a ``zenoh.ext`` advanced subscriber that fetches the history of
        advanced publishers (also those that appear later) and recovers missed samples.
        ``wakes=False``: the service reads this inbox on its own period: a message on it
        does not wake the loop's ``wait`` (until stop 32 it did: four dock boards at 10 Hz
        woke the docking loop and started 20 broker passes a second), and in lockstep a
        message held on it does not make the world stop at the next physics step."""
        inbox: Inbox[M] = Inbox(
            model,
            key,
            latest_only=latest_only,
            waker=self.waker,
            counters=self.counters,
            frames=frames,
            too_new=self._too_new,
            counts=self.counts,
            step_clock=self.clock if self.lockstep is not None else None,
            wakes=wakes,
        )
        self._inboxes.append(inbox)
        if self.counts is not None:
            self.counts.subscribed(key)
        try:
            if history:
                inbox._sub = zenoh.ext.declare_advanced_subscriber(
                    self.session,
                    key,
                    self._handler(inbox._on_sample),
                    history=zenoh.ext.HistoryConfig(detect_late_publishers=True),
                    recovery=zenoh.ext.RecoveryConfig(periodic_queries=None, heartbeat=True),
                    subscriber_detection=True,
                )
            else:
                inbox._sub = self.session.declare_subscriber(key, self._handler(inbox._on_sample))
        except zenoh.ZError as exc:
            raise BusError(f"cannot subscribe to {key!r}: {exc}") from None
        self._declared.append(inbox._sub)
        self._note(DeclarationKind.SUBSCRIBER, key)
        return inbox

    def unsubscribe(self, inbox: Inbox[Any]) -> None:
        """Undeclare one subscription of this bus (a client sharing a session leaves it as it
        found it)."""
        if inbox in self._inboxes:
            self._inboxes.remove(inbox)
        if inbox._sub is not None:
            if inbox._sub in self._declared:
                self._declared.remove(inbox._sub)
            _undeclare(inbox._sub)
            inbox._sub = None

    def _too_new(self, publish_ns: int) -> str:
        clock = self.clock
        if clock is None:
            return ""
        now = clock.now_ns()
        limit_ns = int(self.max_future_s * max(1.0, float(clock.speed)) * 1e9)
        if now > 0 and publish_ns - now > limit_ns:
            return f"published {(publish_ns - now) * 1e-9:.2f} s in the future of this clock"
        return ""

    def put(self, key: str, message: Message) -> None:
        """One lossless message on a key with no declared publisher (per-request keys)."""
        self._note(DeclarationKind.PUBLISHER, key)
        if self.counts is not None:
            self.counts.put(key)
        try:
            # session puts travel reliably unless a publisher says otherwise
            self.session.put(key, encode(message), congestion_control=zenoh.CongestionControl.BLOCK)
        except zenoh.ZError as exc:
            raise BusError(f"cannot put on {key!r}: {exc}") from None

    def will_put(self, key_expr: str) -> None:
        """Say up front (in the status' declarations, so the wiring check and the router's
        access control see it) that this bus puts on keys of ``key_expr`` as things happen."""
        self._note(DeclarationKind.PUBLISHER, key_expr)

    def will_ask(self, key_expr: str) -> None:
        self._note(DeclarationKind.QUERIER, key_expr)

    def serve_deferred(self, key: str) -> DeferredQueries:
        queue = DeferredQueries(self.waker)
        self._declared.append(self.session.declare_queryable(key, queue._on_query))
        self._note(DeclarationKind.QUERYABLE, key)
        return queue

    def subscribe_raw(self, key: str, on_payload: Callable[[bytes], None]) -> None:
        """A callback subscription for tiny, non-blocking handlers (the clock)."""
        self._note(DeclarationKind.SUBSCRIBER, key)
        self._declared.append(
            self.session.declare_subscriber(
                key, self._handler(lambda s: on_payload(s.payload.to_bytes()))
            )
        )

    def _handler(self, callback: Callable[[zenoh.Sample], None]) -> Any:
        """A subscription's callback. zenoh-python runs each callback in its own Python thread
        by default, so samples of different keys may be handled out of their order on the
        wire; in lockstep they run on Zenoh's receiving thread, in order (the clock's tick
        after the readings published before it). Every callback here only copies and wakes."""
        if self.counts is None:
            return callback
        return zenoh.handlers.Callback(callback, indirect=False)

    def wait(self, timeout_s: float) -> bool:
        """Block until any inbox or watch of this bus receives something (or the timeout)."""
        return self.waker.wait(timeout_s, self.lockstep)

    def held(self) -> int:
        """Lockstep: messages held in this bus's inboxes for the next step."""
        return sum(inbox.held() for inbox in self._inboxes)

    # --- liveliness -------------------------------------------------------------------------
    def declare_alive(self, key: str) -> None:
        self._declared.append(self.session.liveliness().declare_token(key))
        self._note(DeclarationKind.LIVELINESS, key)

    def watch_alive(self, key_expr: str) -> AliveWatch:
        watch = AliveWatch(self.waker)
        watch._sub = self.session.liveliness().declare_subscriber(
            key_expr, watch._on_sample, history=True
        )
        self._declared.append(watch._sub)
        self._note(DeclarationKind.LIVELINESS_WATCH, key_expr)
        return watch

    # --- request / reply --------------------------------------------------------------------
    def serve(self, key: str, handler: QueryHandler) -> None:
        """Answer queries on ``key`` with ``handler(payload) -> Message``, on the bus's query
        thread (never on a Zenoh thread). A handler exception becomes an error reply."""

        def on_query(query: Any) -> None:
            with self._query_cond:
                self._queries.append((query, handler))
                self._query_cond.notify()

        self._declared.append(self.session.declare_queryable(key, on_query))
        self._note(DeclarationKind.QUERYABLE, key)
        if self._query_thread is None:
            self._query_thread = threading.Thread(
                target=self._serve_loop, name="queries", daemon=True
            )
            self._query_thread.start()

    def _serve_loop(self) -> None:
        while not self._closed.is_set():
            with self._query_cond:
                while not self._queries and not self._closed.is_set():
                    self._query_cond.wait(0.5)
                if self._closed.is_set():
                    return
                query, handler = self._queries.popleft()
            payload = query.payload.to_bytes() if query.payload is not None else b""
            try:
                reply = handler(payload)
                query.reply(query.key_expr, encode(reply))
            except Exception as exc:  # the handler's error goes back to the asker
                _log.warning("query failed", extra=kv(key=str(query.key_expr), reason=str(exc)))
                query.reply_err(f"{type(exc).__name__}: {exc}".encode())
            finally:
                query.drop()

    def _get(self, key: str, payload: Message | None, timeout_s: float, *, every: bool) -> Any:
        self._note(DeclarationKind.QUERIER, key)
        extra: dict[str, Any] = {}
        if every:  # every voter / broker answers, not only the nearest one
            extra = {
                "target": zenoh.QueryTarget.ALL,
                "consolidation": zenoh.ConsolidationMode.NONE,
            }
        try:
            return self.session.get(
                key, payload=encode(payload) if payload else None, timeout=timeout_s, **extra
            )
        except zenoh.ZError as exc:
            raise BusError(f"query {key!r} failed: {exc}") from None

    def request(
        self,
        key: str,
        reply_model: type[R],
        payload: Message | None = None,
        *,
        timeout_s: float = 2.0,
    ) -> R:
        """Ask one queryable; return its reply or raise :class:`BusError` saying why not."""
        replies = self._get(key, payload, timeout_s, every=False)
        for reply in replies:
            if reply.ok is not None:
                try:
                    return decode(reply_model, reply.ok.payload.to_bytes())
                except DecodeError as exc:
                    raise BusError(f"bad reply from {key!r}: {exc}") from None
            err = reply.err.payload.to_bytes().decode() if reply.err is not None else "unknown"
            raise BusError(f"{key!r} answered an error: {err}")
        raise BusError(f"no reply from {key!r} within {timeout_s} s (is the service running?)")

    def request_all(
        self,
        key: str,
        reply_model: type[R],
        payload: Message | None = None,
        *,
        timeout_s: float = 2.0,
    ) -> Iterator[R]:
        """Every reply to one query (each matching queryable answers), valid ones only."""
        replies = self._get(key, payload, timeout_s, every=True)
        for reply in replies:
            if reply.ok is not None:
                try:
                    yield decode(reply_model, reply.ok.payload.to_bytes())
                except DecodeError as exc:
                    _log.warning("bad reply", extra=kv(key=key, reason=str(exc)))

    # --- shutdown ---------------------------------------------------------------------------
    def close(self) -> None:
        """Undeclare everything, then close the session (idempotent)."""
        if self._closed.is_set():
            return
        self._closed.set()
        with self._query_cond:
            self._query_cond.notify_all()
        for entity in reversed(self._declared):
            _undeclare(entity)
        self._declared.clear()
        if self.owns_session and not self.session.is_closed():
            self.session.close()  # type: ignore[no-untyped-call]
