"""The one module that owns Zenoh set-up, settings, the clock, logging and liveliness."""

from swarmdock.runtime.bus import Bus, Inbox, Publisher, open_session
from swarmdock.runtime.clock import BusClock, Clock, ManualClock, WallClock, now_s, sleep_s
from swarmdock.runtime.errors import BusError, ClockError, RuntimeError_, SettingsError
from swarmdock.runtime.service import Runtime, open_runtime, run_service, service_entry
from swarmdock.runtime.settings import ServiceSettings, ZenohSettings

__all__ = [
    "Bus",
    "BusClock",
    "BusError",
    "Clock",
    "ClockError",
    "Inbox",
    "ManualClock",
    "Publisher",
    "Runtime",
    "RuntimeError_",
    "ServiceSettings",
    "SettingsError",
    "WallClock",
    "ZenohSettings",
    "now_s",
    "open_runtime",
    "open_session",
    "run_service",
    "service_entry",
    "sleep_s",
]
