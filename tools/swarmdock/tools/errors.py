"""Errors of the tools.

ToolError               a tool refused its input (under SwarmdockError)
├── WiringError         a wiring file that cannot be read, does not validate, or names an
│                       unknown key
└── StackError          a launched service exited, or did not come alive in time
"""

from __future__ import annotations

from pathlib import Path

from swarmdock.schemas.errors import SwarmdockError


class ToolError(SwarmdockError, ValueError):
    """A tool cannot do what was asked (bad file, bad argument)."""


class WiringError(ToolError):
    """A wiring file cannot be used."""


class StackError(ToolError):
    """A service of a launched stack exited or never came alive."""


class ApproachNotStarted(StackError):
    """A benchmark's stack came up but its docking never began its approach in time
    (``logs``: the folder its services' logs were kept in, if any)."""

    def __init__(self, message: str, logs: Path | None = None) -> None:
        super().__init__(message)
        self.logs = logs
