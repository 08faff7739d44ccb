"""``swarmdock host SERVICE [ARGS] -- SERVICE [ARGS] ...``: several services in one process.

Each hosted service is unchanged: its own settings (parsed from its own arguments, exactly as
``swarmdock SERVICE ARGS`` would), its own Zenoh session, liveliness token and status; they
still talk only over the bus. What is shared is the interpreter (one copy of Python, numpy,
OpenCV, onnxruntime and Zenoh instead of one per service) and the stop: a signal stops all, and
one that fails takes the unit down whole so a supervisor restarts it. The separate-process layout
stays the default; a wiring file groups services with ``process = "<name>"``.

Services whose Zenoh settings are the same share one Zenoh session: what one publishes reaches
the others of the process inside the session, without the round trip through the router
(~0.7 ms a hop on a 2-core VM; the frame -> command path has three). Each still declares its own
keys, liveliness token and status, and undeclares them when it stops. The frame -> command
path's publishers (frames, detections, the track, the velocity command) reach the others of
the session before anything leaves the process (``Bus.publisher``'s ``local_first``).
``--own-sessions`` gives each its own session (as separate processes have), e.g. to watch each
one's link on the router.
A service with its own TLS identity always has its own session.
"""

from __future__ import annotations

import importlib
import logging
import os
import sys

from swarmdock.runtime.service import ServiceSpec, run_services
from swarmdock.runtime.settings import ServiceSettings
from swarmdock.tools.cli import COMMANDS


def spec_of(name: str) -> ServiceSpec:
    command = COMMANDS.get(name)
    if command is None or not command.service:
        services = ", ".join(n for n, c in COMMANDS.items() if c.service)
        raise KeyError(f"{name!r} is not a service (services: {services})")
    module, _, _ = command.target.partition(":")
    spec = importlib.import_module(module).SPEC
    assert isinstance(spec, ServiceSpec)
    return spec


def split_units(argv: list[str]) -> list[list[str]]:
    units: list[list[str]] = []
    current: list[str] = []
    for a in argv:
        if a == "--":
            if current:
                units.append(current)
            current = []
        else:
            current.append(a)
    if current:
        units.append(current)
    return units


def entry(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: swarmdock host [--own-sessions] SERVICE [ARGS] -- SERVICE [ARGS] ...\n")
        print(__doc__)
        return 0 if argv else 2
    own_sessions = argv[0] == "--own-sessions"
    if own_sessions:
        argv = argv[1:]
    if not split_units(argv):
        print("swarmdock host: no service given (see swarmdock host --help)", file=sys.stderr)
        return 2
    units: list[tuple[ServiceSpec, ServiceSettings]] = []
    for unit in split_units(argv):
        try:
            spec = spec_of(unit[0])
        except KeyError as exc:
            print(f"swarmdock host: {exc.args[0]}", file=sys.stderr)
            return 2
        settings = spec.settings(unit[1:])
        if isinstance(settings, int):
            return settings
        units.append((spec, settings))
    names = [f"{st.vehicle_id}/{s.name}" for s, st in units]
    if len(set(names)) != len(names):  # one service of several vehicles is fine (swarm sims)
        print(f"swarmdock host: a service twice in one process: {names}", file=sys.stderr)
        return 2
    code = run_services(units, share_sessions=not own_sessions)
    # every session is closed and every service thread has returned: leave without the
    # interpreter's finalisation, which can abort ("FATAL: exception not rethrown") while the
    # native pools of onnxruntime and Zenoh still wind down in several services at once
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
