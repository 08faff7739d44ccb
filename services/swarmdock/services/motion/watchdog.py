"""The command watchdog: the pure core of the motion service."""

from __future__ import annotations

from dataclasses import dataclass

from swarmdock.schemas.messages import VelocityCommand

ZERO = (0.0, 0.0, 0.0)


@dataclass
class CommandWatchdog:
    """Passes the newest velocity command through while it is fresh; otherwise zero.

    A command is fresh when it was published less than ``timeout_s`` ago on the swarm clock. One
    stamped more than ``max_skew_s`` in the future is refused when offered (it would otherwise
    outrank every honest command and never go stale) and, should the clock jump back under a
    held one, zeroed.
    """

    timeout_s: float
    max_skew_s: float = 0.25
    latest: VelocityCommand | None = None
    tripped: bool = True
    refused: int = 0
    #: why the commanding service is known to be gone ("" while it is there): zero at once,
    #: without waiting for its last command to go stale
    commander_gone: str = ""

    def offer(self, command: VelocityCommand, now_ns: int) -> str:
        """Take ``command`` if it is the newest plausible one; return why not (``""``: taken)."""
        ahead_s = (command.publish_ns - now_ns) * 1e-9
        if ahead_s > self.max_skew_s:
            self.refused += 1
            return f"velocity command stamped {ahead_s:.2f} s in the future (skew limit {self.max_skew_s} s)"
        if self.latest is None or command.publish_ns >= self.latest.publish_ns:
            self.latest = command
        return ""

    def output(self, now_ns: int) -> tuple[tuple[float, float, float], str]:
        """(surge, sway, yaw rate) to send now, and why (``""`` when passing through)."""
        if self.commander_gone:
            self.tripped = True
            return ZERO, self.commander_gone
        if self.latest is None:
            self.tripped = True
            return ZERO, "no velocity command yet"
        age_s = (now_ns - self.latest.publish_ns) * 1e-9
        if age_s < -self.max_skew_s:
            self.tripped = True
            return ZERO, f"velocity command is {-age_s:.2f} s in the future (clock jumped back?)"
        if age_s > self.timeout_s:
            self.tripped = True
            return ZERO, f"velocity command is {age_s:.2f} s old (limit {self.timeout_s} s)"
        self.tripped = False
        c = self.latest
        return (c.surge_mps, c.sway_mps, c.yaw_rate_radps), ""
