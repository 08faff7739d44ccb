"""Errors of the simulator engine.

SimError                a world or scenario that cannot be built (under SwarmdockError)
"""

from __future__ import annotations

from swarmdock.schemas.errors import SwarmdockError


class SimError(SwarmdockError, ValueError):
    """A world or scenario cannot be built from what was asked."""
