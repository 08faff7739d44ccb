"""The request table every broker keeps: the newest state of each docking request.

Merging is order-free (the same set of events gives the same table whatever order they arrive
in): a terminal state wins, then the higher claim epoch, then the later stage of the life, then
the later publication. That is what lets brokers heal after a partition by simply exchanging
what they have.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from swarmdock.schemas.messages import TERMINAL_STATES, DockingRequest, RequestEvent, RequestState

_RANK = {
    RequestState.OPEN: 0,
    RequestState.CLAIMED: 1,
    RequestState.APPROACHING: 2,
    RequestState.DOCKED: 3,
    RequestState.CHARGING: 4,
    RequestState.FAILED: 5,
    RequestState.RELEASED: 9,
    RequestState.RELOCATED: 9,
    RequestState.EXPIRED: 9,
    RequestState.CANCELLED: 9,
}

#: states in which one aPad is working on the request (it holds, or held, the claim)
ACTIVE_STATES = frozenset(
    {RequestState.CLAIMED, RequestState.APPROACHING, RequestState.DOCKED, RequestState.CHARGING}
)


def order_key(e: RequestEvent) -> tuple[int, int, int, int]:
    return (int(e.state in TERMINAL_STATES), e.epoch, _RANK[e.state], e.publish_ns)


@dataclass
class Entry:
    event: RequestEvent  # the newest state
    request: DockingRequest | None = None  # the aMussel's own words, when heard
    created_ns: int = 0
    refreshed_ns: int = 0  # last time the aMussel repeated it

    @property
    def state(self) -> RequestState:
        return self.event.state

    @property
    def open(self) -> bool:
        return self.event.state in (RequestState.OPEN, RequestState.FAILED)

    @property
    def ended(self) -> bool:
        return self.event.state in TERMINAL_STATES


@dataclass
class Registry:
    entries: dict[str, Entry] = field(default_factory=dict)

    def on_request(self, req: DockingRequest, now_ns: int) -> RequestEvent | None:
        """An aMussel's request: a new one opens (the returned event is to be published)."""
        entry = self.entries.get(req.request_id)
        if entry is not None:
            if entry.request is None or req.publish_ns >= entry.request.publish_ns:
                entry.request = req
            entry.refreshed_ns = max(entry.refreshed_ns, now_ns)
            return None
        event = RequestEvent(
            sender_id=req.sender_id,
            capture_ns=req.capture_ns,
            publish_ns=req.publish_ns,
            request_id=req.request_id,
            amussel_id=req.amussel_id,
            state=RequestState.OPEN,
            battery_soc=req.battery_soc,
            reason=req.reason,
        )
        self.entries[req.request_id] = Entry(event, req, now_ns, now_ns)
        return event

    def on_event(self, event: RequestEvent, now_ns: int) -> bool:
        """Merge one event; True when it changed the table."""
        entry = self.entries.get(event.request_id)
        if entry is None:
            self.entries[event.request_id] = Entry(event, None, now_ns, now_ns)
            return True
        if order_key(event) > order_key(entry.event):
            entry.event = event
            return True
        return False

    def get(self, request_id: str) -> Entry | None:
        return self.entries.get(request_id)

    def open_entries(self) -> list[Entry]:
        return [e for e in self.entries.values() if e.open]

    def active_for(self, amussel_id: str) -> Entry | None:
        """The request of this aMussel that some aPad is working on, if any."""
        for e in self.entries.values():
            if e.event.amussel_id == amussel_id and e.state in ACTIVE_STATES:
                return e
        return None

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for e in self.entries.values():
            out[e.state.value] = out.get(e.state.value, 0) + 1
        return out
