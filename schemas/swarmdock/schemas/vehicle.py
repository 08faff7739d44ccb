"""The aPad's physical facts, shared by the contract, the real drivers, the services and the
simulator (so the real path never needs the simulator to know its own vehicle).

Body frame: x forward (bow), y starboard; bearings clockwise from the bow, in radians.
"""

from __future__ import annotations

import math
from typing import Final

#: docks around the round hull, numbered clockwise from the bow
DOCK_COUNT: Final = 4
DOCK_INDICES: Final = tuple(range(DOCK_COUNT))
#: angle between neighbouring docks
DOCK_SPACING_RAD: Final = 2.0 * math.pi / DOCK_COUNT


def dock_bearing_rad(dock_index: int) -> float:
    """Bearing of dock ``dock_index`` in the body frame (0 = bow, clockwise positive); it is
    also the pan preset that points the camera at that dock."""
    if not 0 <= dock_index < DOCK_COUNT:
        raise ValueError(f"dock index {dock_index} outside 0..{DOCK_COUNT - 1}")
    return dock_index * DOCK_SPACING_RAD


def pan_preset_rad(dock_index: int) -> float:
    """The camera pan's preset for a dock: its bearing wrapped to (-pi, pi], so the pan never
    turns the long way round (dock 3 is -pi/2, not 3 pi/2)."""
    b = dock_bearing_rad(dock_index)
    return b - 2.0 * math.pi if b > math.pi else b
