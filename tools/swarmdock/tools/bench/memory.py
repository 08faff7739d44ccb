"""``swarmdock bench memory``: what each service's resident memory is made of.

Each service's module is imported in a fresh interpreter, as its process does at start, with an
import hook that charges the growth of the resident set during each import statement to the
top-level package it names (exclusive of the packages that package imports in turn, which are
charged to themselves; so scipy loaded by filterpy is scipy's). Then the steps
every service takes at start: a Zenoh session (peer, no scouting, nothing to connect to), and for
the network the shipped model's onnxruntime session. What a running service holds beyond that
(frames, queues, filters) is in ``bench all``'s ``vehicle_rss_mb``.

Resident memory is read from ``/proc/self/statm`` (Linux only), in MiB; shared library pages
count in every process that maps them, as ``ps`` counts them.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from typing import Any

from rich.console import Console
from rich.table import Table

#: the vehicle services profiled by default (the aMussel host and the dashboard are not on it)
VEHICLE = (
    "sim",
    "camera",
    "hue",
    "nn",
    "fusion",
    "align",
    "docking",
    "motion",
    "charger",
    "broker",
)


def _module(service: str) -> str:
    """The module a service's process imports: the one ``swarmdock <service>`` runs."""
    from swarmdock.tools.cli import COMMANDS

    return COMMANDS[service].target.partition(":")[0]


_PROBE = r"""
import builtins, json, os, sys
PAGE = os.sysconf("SC_PAGE_SIZE")

def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE

base = rss()
charged = {}
stack = []  # [top-level name, rss before, rss charged to packages below it]
real_import = builtins.__import__

def hooked(name, globals=None, locals=None, fromlist=(), level=0):
    # any import statement may load more of a package (a submodule, a from-list): charge the
    # growth to the package it names, unless that package is already being imported below us
    top = name.partition(".")[0] if not level else ((globals or {}).get("__package__") or "").partition(".")[0]
    if not top or (stack and stack[-1][0] == top):
        return real_import(name, globals, locals, fromlist, level)
    stack.append([top, rss(), 0])
    try:
        return real_import(name, globals, locals, fromlist, level)
    finally:
        top, before, below = stack.pop()
        grown = rss() - before
        charged[top] = charged.get(top, 0) + grown - below
        if stack:
            stack[-1][2] += grown

builtins.__import__ = hooked
__import__(sys.argv[1])
builtins.__import__ = real_import
after_imports = rss()
import zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("listen/endpoints", "[]")
session = zenoh.open(conf)
after_session = rss()
model = 0
if sys.argv[2] == "nn":
    from swarmdock.services.nn.detector import OnnxDetector
    from swarmdock.services.nn.params import SHIPPED_MODEL, SHIPPED_VERIFIER
    detector = OnnxDetector(SHIPPED_MODEL, verifier=SHIPPED_VERIFIER)
    model = rss() - after_session
print(json.dumps({
    "interpreter": base, "imports": charged, "after_imports": after_imports,
    "zenoh_session": after_session - after_imports, "model_session": model, "total": rss(),
}))
session.close()
"""

MIB = 2**20


def profile(service: str) -> dict[str, Any]:
    """One service's memory by import and start-up step, MiB."""
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, _module(service), service],
        capture_output=True,
        text=True,
        check=False,
    )
    if out.returncode != 0:
        raise RuntimeError(f"{service}: the memory probe failed: {out.stderr.strip()[-400:]}")
    raw = json.loads(out.stdout.strip().splitlines()[-1])
    imports = {k: v / MIB for k, v in raw["imports"].items()}
    return {
        "interpreter_mb": raw["interpreter"] / MIB,
        "imports_mb": dict(sorted(imports.items(), key=lambda kv: -kv[1])),
        "imports_total_mb": (raw["after_imports"] - raw["interpreter"]) / MIB,
        "zenoh_session_mb": raw["zenoh_session"] / MIB,
        "model_session_mb": raw["model_session"] / MIB,
        "total_mb": raw["total"] / MIB,
    }


def run(services: list[str]) -> dict[str, Any]:
    return {s: profile(s) for s in services}


def _table(result: dict[str, Any], top: int) -> None:
    t = Table(title="resident memory at start, MiB (imports charged to their top-level package)")
    for col in (
        "service",
        "interpreter",
        f"largest {top} imports",
        "all imports",
        "zenoh",
        "total",
    ):
        t.add_column(col)
    for name, r in result.items():
        biggest = ", ".join(f"{k} {v:.0f}" for k, v in list(r["imports_mb"].items())[:top])
        model = f" + model {r['model_session_mb']:.0f}" if r["model_session_mb"] else ""
        t.add_row(
            name,
            f"{r['interpreter_mb']:.0f}",
            biggest,
            f"{r['imports_total_mb']:.0f}",
            f"{r['zenoh_session_mb']:.0f}{model}",
            f"{r['total_mb']:.0f}",
        )
    Console(width=160).print(t)


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock bench memory",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "services", nargs="*", choices=[[], *VEHICLE], help="default: every vehicle service"
    )
    parser.add_argument("--top", type=int, default=5, help="imports named per service (table)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if not sys.platform.startswith("linux"):
        print("swarmdock bench memory: reads /proc, Linux only", file=sys.stderr)
        return 2
    try:
        result = run(args.services or list(VEHICLE))
    except RuntimeError as exc:
        print(f"swarmdock bench memory: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result))
    else:
        _table(result, args.top)
    return 0
