"""Errors of the service runtime.

RuntimeError_          base of the runtime's errors (under swarmdock.schemas.errors.SwarmdockError)
├── SettingsError      settings could not be read or did not validate (names the field)
├── BusError           the Zenoh session could not be opened or a declaration failed
└── ClockError         the swarm clock did not start (no simulator ticks) in time
"""

from __future__ import annotations

from swarmdock.schemas.errors import SwarmdockError


class RuntimeError_(SwarmdockError):
    """Base of the runtime's errors."""


class SettingsError(RuntimeError_, ValueError):
    """Settings could not be read or validated."""


class BusError(RuntimeError_):
    """The Zenoh session could not be opened or a declaration failed."""


class ClockError(RuntimeError_):
    """The swarm clock is not available."""
