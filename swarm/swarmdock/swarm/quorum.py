"""Quorum leases: at most one aPad holds the claim on a docking request, even across partitions.

Every broker of the swarm is a voter; the voter set is fixed by configuration (the aPads, and
optionally the shore as a tie-breaker). A claim is held while the candidate holds unexpired votes
from a strict majority of the voters. Each voter gives its vote for a request to one candidate at
a time, for ``lease_s`` measured on its own clock from when it received the ask, and remembers
the vote durably (SQLite) before it answers. Two majorities always share a voter, and that voter
has voted for one of them only, so two holders at once are impossible.

The candidate counts its lease from when it *sent* the ask (never later than any voter received
it), minus a margin for clock-rate differences, so it gives the claim up before any voter may
vote again. Nothing here needs synchronised clocks, only clocks that run at nearly the same rate.

Pure logic: no Zenoh, no SQLite; the broker service wraps it.
"""

from __future__ import annotations

from dataclasses import dataclass

NS_PER_S = 1_000_000_000


def majority(voter_count: int) -> int:
    """Votes needed for a claim among ``voter_count`` voters (a strict majority)."""
    if voter_count < 1:
        raise ValueError("a swarm needs at least one voter")
    return voter_count // 2 + 1


@dataclass(frozen=True, slots=True)
class Vote:
    """One voter's vote on one request."""

    holder: str
    epoch: int
    until_ns: int  # on the voter's clock


@dataclass(frozen=True, slots=True)
class Decision:
    granted: bool
    vote: Vote | None  # the vote to remember (None: forget it)
    reason: str = ""


def decide(
    current: Vote | None,
    *,
    candidate: str,
    epoch: int,
    lease_s: float,
    release: bool,
    now_ns: int,
    ended: bool = False,
) -> Decision:
    """A voter's answer to one ask, from the vote it holds for that request now."""
    live = current is not None and current.until_ns > now_ns
    if release:
        if live and current is not None and current.holder != candidate:
            return Decision(False, current, f"held by {current.holder}")
        return Decision(True, None, "released")
    if ended:
        return Decision(False, current if live else None, "request has ended")
    if live and current is not None and current.holder != candidate:
        left = (current.until_ns - now_ns) / NS_PER_S
        return Decision(False, current, f"held by {current.holder} for {left:.1f} s more")
    if current is not None and epoch < current.epoch:
        return Decision(False, current, f"stale epoch {epoch} < {current.epoch}")
    return Decision(True, Vote(candidate, epoch, now_ns + int(lease_s * NS_PER_S)), "granted")


@dataclass(frozen=True, slots=True)
class Lease:
    """A claim as its holder sees it: valid until ``until_ns`` on the holder's clock."""

    request_id: str
    epoch: int
    dock_index: int | None
    sent_ns: int
    until_ns: int

    def valid(self, now_ns: int) -> bool:
        return now_ns < self.until_ns

    def renew_due(self, now_ns: int, lease_s: float) -> bool:
        """Renew once a third of the lease has passed: two renewals can fail before it lapses."""
        return now_ns >= self.sent_ns + int(lease_s * NS_PER_S / 3)


def lease_from(
    request_id: str,
    epoch: int,
    dock_index: int | None,
    *,
    sent_ns: int,
    lease_s: float,
    drift: float = 0.01,
) -> Lease:
    """The holder's lease for an ask sent at ``sent_ns`` that won a majority. ``drift`` is the
    largest clock-rate difference allowed between two vehicles (1 %: any quartz clock)."""
    return Lease(
        request_id, epoch, dock_index, sent_ns, sent_ns + int(lease_s * (1.0 - drift) * NS_PER_S)
    )
