"""Automatic calm / turbulent switching from the IMU's wave motion (the paper's future work).

The wave motion is the RMS of the roll and pitch rates over a sliding window; the condition
switches to turbulent above ``high`` and back to calm below ``low`` (hysteresis), and only
after the window has filled, so a single jolt never flips it.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

from swarmdock.schemas.messages import WaterCondition


@dataclass
class ConditionSwitch:
    window_s: float = 10.0
    high_radps: float = 0.06
    low_radps: float = 0.035
    condition: WaterCondition = WaterCondition.CALM
    _samples: collections.deque[tuple[float, float]] = field(default_factory=collections.deque)

    def add(self, t_s: float, roll_rate_radps: float, pitch_rate_radps: float) -> bool:
        """Add one IMU sample; True when the condition changed."""
        self._samples.append((t_s, roll_rate_radps**2 + pitch_rate_radps**2))
        while self._samples and self._samples[0][0] < t_s - self.window_s:
            self._samples.popleft()
        if (
            len(self._samples) < 5
            or self._samples[-1][0] - self._samples[0][0] < 0.8 * self.window_s
        ):
            return False
        level = self.level()
        before = self.condition
        if self.condition == WaterCondition.CALM and level > self.high_radps:
            self.condition = WaterCondition.TURBULENT
        elif self.condition == WaterCondition.TURBULENT and level < self.low_radps:
            self.condition = WaterCondition.CALM
        return self.condition != before

    def level(self) -> float:
        if not self._samples:
            return 0.0
        return math.sqrt(sum(v for _, v in self._samples) / len(self._samples))
