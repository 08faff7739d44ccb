"""Errors of the hardware boundary.

EdgeError               anything a device driver reports (under SwarmdockError)
├── StaleReading        a reading is older than its consumer allows
├── DeviceUnavailable   the device could not be opened, or went away
├── BadReading          a reading that is not a finite number or is outside its physical
│                       range (or names another dock than the one asked for)
└── LinkError           the serial line protocol failed
    ├── LinkTimeout     the board did not answer in time (after the retries)
    ├── ChecksumError   a line arrived with a wrong checksum
    ├── FramingError    a line is not a protocol frame (garbage, partial, too long)
    └── BoardRefused    the board answered NAK, with its reason
"""

from __future__ import annotations

from swarmdock.schemas.errors import SwarmdockError


class EdgeError(SwarmdockError):
    """Base of the hardware boundary's errors."""


class StaleReading(EdgeError):
    """A reading is too old to be used."""


class DeviceUnavailable(EdgeError):
    """A device could not be opened or disappeared."""


class BadReading(EdgeError, ValueError):
    """A device reported a value that cannot be true; the message names the field and value."""


class LinkError(EdgeError):
    """The serial line protocol failed."""


class LinkTimeout(LinkError):
    """No valid answer within the timeout."""


class ChecksumError(LinkError):
    """A frame's checksum does not match its content."""


class FramingError(LinkError):
    """Bytes that are not a protocol frame."""


class BoardRefused(LinkError):
    """The board answered NAK."""
