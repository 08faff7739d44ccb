"""The command watchdog: the pure core of the motion service."""

from __future__ import annotations

from dataclasses import dataclass

from swarmdock.schemas.messages import VelocityCommand

ZERO = (0.0, 0.0, 0.0)


@dataclass
class CommandWatchdog:
    """Passes the newest velocity command through while it is fresh; otherwise zero.

    A command is fresh when it was published less than ``timeout_s`` ago on the swarm clock.
    """

    timeout_s: float
    latest: VelocityCommand | None = None
    tripped: bool = True

    def offer(self, command: VelocityCommand) -> None:
        if self.latest is None or command.publish_ns >= self.latest.publish_ns:
            self.latest = command

    def output(self, now_ns: int) -> tuple[tuple[float, float, float], str]:
        """(surge, sway, yaw rate) to send now, and why (``""`` when passing through)."""
        if self.latest is None:
            self.tripped = True
            return ZERO, "no velocity command yet"
        age_s = (now_ns - self.latest.publish_ns) * 1e-9
        if age_s > self.timeout_s:
            self.tripped = True
            return ZERO, f"velocity command is {age_s:.2f} s old (limit {self.timeout_s} s)"
        self.tripped = False
        c = self.latest
        return (c.surge_mps, c.sway_mps, c.yaw_rate_radps), ""
