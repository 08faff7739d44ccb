"""When to measure: only on frames taken with the pan at rest, at most ``rate_hz``, and only for
``window_s`` after the pan last moved, changed target or took a command, and not while the
docking service says it does not take the alignment (SIFT is costly; nobody needs an alignment
while the vehicle approaches with a settled pan, and the window outlasts docking's pan phase)."""

from __future__ import annotations


class MeasureGate:
    def __init__(self, *, rate_hz: float, window_s: float) -> None:
        self.period_ns = int(1e9 / rate_hz)
        self.window_ns = int(window_s * 1e9)
        self._settled_ns: int | None = None
        self._target: tuple[int, float, int] | None = None
        self._last_ns: int | None = None
        #: what docking last said of taking the alignment (None: nothing heard, or not said)
        self._docking_aligning: bool | None = None

    def docking(self, aligning: bool | None) -> None:
        """What the docking service's newest state says (``DockingState.aligning``)."""
        self._docking_aligning = aligning

    def pan(
        self, stamp_ns: int, *, dock_index: int, target_rad: float, moving: bool, commands: int = 0
    ) -> None:
        target = (dock_index, round(target_rad, 5), commands)
        if moving or target != self._target:
            self._settled_ns = None if moving else stamp_ns
        elif self._settled_ns is None:
            self._settled_ns = stamp_ns
        self._target = target

    def admit(self, capture_ns: int, *, pan_moving: bool, dock_index: int) -> bool:
        """Whether to measure this frame (and note it if so)."""
        if pan_moving or self._settled_ns is None or self._target is None:
            return False
        if self._docking_aligning is False:
            return False
        if dock_index != self._target[0] or capture_ns < self._settled_ns:
            return False
        if capture_ns - self._settled_ns > self.window_ns:
            return False
        if self._last_ns is not None and capture_ns - self._last_ns < self.period_ns:
            return False
        self._last_ns = capture_ns
        return True
