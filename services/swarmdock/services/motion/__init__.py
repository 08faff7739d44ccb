"""The motion service: speed references to the low-level controllers, behind a watchdog."""
