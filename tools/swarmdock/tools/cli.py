"""``swarmdock``: one command line for every service and tool.

Each service is its own program (``swarmdock <service> --help``); the tools are subcommands too.
Modules are imported only when their subcommand runs, so ``--help`` stays instant.
"""

from __future__ import annotations

import importlib
import logging
import os
import sys
from dataclasses import dataclass


@dataclass(frozen=True)
class Command:
    target: str  # "module:function" taking argv and returning an exit status
    summary: str
    service: bool = False


COMMANDS: dict[str, Command] = {
    # vehicle services (each one process, talking only over Zenoh)
    "sim": Command(
        "swarmdock.services.sim.main:entry",
        "simulated world: aPad, aMussels, water, docks, clock",
        service=True,
    ),
    "camera": Command(
        "swarmdock.services.camera.main:entry",
        "camera frames (sim twin or real camera) and the pan mechanism",
        service=True,
    ),
    "hue": Command(
        "swarmdock.services.hue.main:entry",
        "hue-thresholding (and IR) aMussel detector",
        service=True,
    ),
    "nn": Command(
        "swarmdock.services.nn.main:entry",
        "neural-network aMussel detector (onnxruntime)",
        service=True,
    ),
    "fusion": Command(
        "swarmdock.services.fusion.main:entry",
        "tracking filter fusing both detectors (EKF, 10 Hz)",
        service=True,
    ),
    "align": Command(
        "swarmdock.services.align.main:entry",
        "pan fine-alignment: the dock housing found in frames (SIFT)",
        service=True,
    ),
    "docking": Command(
        "swarmdock.services.docking.main:entry",
        "docking state machine and visual-servoing guidance",
        service=True,
    ),
    "motion": Command(
        "swarmdock.services.motion.main:entry",
        "speed references to the thrusters, with a watchdog; IMU and GPS",
        service=True,
    ),
    "charger": Command(
        "swarmdock.services.charger.main:entry",
        "dock boards: latches and charging status",
        service=True,
    ),
    # swarm services
    "broker": Command(
        "swarmdock.swarm.broker.main:entry",
        "docking-request broker: quorum claims, request table, this aPad's jobs, data sink",
        service=True,
    ),
    "amussel": Command(
        "swarmdock.swarm.amussel.main:entry",
        "aMussel agents: battery, docking requests, status, data-log upload (many per process)",
        service=True,
    ),
    "dashboard": Command(
        "swarmdock.dashboards.recorder:entry",
        "shore operator dashboard: records the swarm to rerun",
        service=True,
    ),
    # tools
    "up": Command(
        "swarmdock.tools.launcher:entry",
        "start a vehicle's services around an embedded Zenoh router",
    ),
    "demo": Command(
        "swarmdock.tools.demo:entry",
        "the main job: simulated aPad docks, charges and releases four aMussels",
    ),
    "mission": Command("swarmdock.tools.mission:entry", "send mission commands to a running aPad"),
    "status": Command(
        "swarmdock.tools.launcher:status_entry", "list live services and their status"
    ),
    "host": Command(
        "swarmdock.tools.host:entry",
        "several services in one process (composition), each unchanged on the bus",
    ),
    "replay": Command(
        "swarmdock.tools.replay:entry",
        "perception + fusion on a recorded video, every frame, figures against a truth CSV",
    ),
    "faults": Command(
        "swarmdock.tools.faults:entry",
        "attack and break the running stack; stop latencies, what got through",
    ),
    "health": Command(
        "swarmdock.tools.launcher:health_entry",
        "exit 0 when one service answers as running (container health checks)",
    ),
    "dataset": Command(
        "swarmdock.tools.dataset:entry",
        "write a labelled image set (Pascal VOC or YOLO) from the simulator",
    ),
    "frames": Command(
        "swarmdock.tools.frames:entry",
        "a recording's frames as a set to label (VOC), pre-labelled by the network",
    ),
    "eval-detector": Command(
        "swarmdock.tools.evaluate:entry", "evaluate a detector on a labelled dataset"
    ),
    "eval-tracking": Command(
        "swarmdock.tools.eval_tracking:entry",
        "the fused track on short sequences made from labelled stills of any camera",
    ),
    "eval-compare": Command(
        "swarmdock.tools.eval_compare:entry",
        "two eval-detector runs on the same frames, frame by frame (McNemar)",
    ),
    "calibrate-hue": Command(
        "swarmdock.tools.calibrate:entry",
        "fit the hue detector's thresholds to labelled frames of your own camera",
    ),
    "train-hue-scorer": Command(
        "swarmdock.tools.train_hue_scorer:entry",
        "train the hue detector's learned blob selection on labelled frames (needs torch)",
    ),
    "calibrate-nn": Command(
        "swarmdock.tools.calibrate:entry_nn",
        "choose the network's decision threshold on labelled frames of your own camera",
    ),
    "finetune-nn": Command(
        "swarmdock.tools.finetune:entry",
        "fine-tune the network on labelled frames of your own camera (needs torch)",
    ),
    "soup-nn": Command(
        "swarmdock.tools.soup:entry",
        "average several fine-tunes of the network into one (a model soup)",
    ),
    "bench": Command(
        "swarmdock.tools.bench:entry", "benchmarks (docking Monte Carlo, speed figures)"
    ),
    "scenario": Command(
        "swarmdock.tools.field:entry", "replay the paper's field experiments in the simulator"
    ),
    "schemas": Command(
        "swarmdock.schemas.cli:entry", "export / check the JSON Schemas and the key catalogue"
    ),
    "wiring": Command(
        "swarmdock.tools.wiring:main",
        "check a vehicle's wiring file; generate docker compose from it",
    ),
}


def _usage() -> str:
    lines = [
        "usage: swarmdock <command> [options]   (swarmdock <command> --help for more)",
        "",
        "services (each its own process):",
    ]
    lines += [f"  {n:<14} {c.summary}" for n, c in COMMANDS.items() if c.service]
    lines += ["", "tools:"]
    lines += [f"  {n:<14} {c.summary}" for n, c in COMMANDS.items() if not c.service]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    if argv[0] in ("-V", "--version"):
        from importlib.metadata import PackageNotFoundError, version

        try:
            print(f"swarmdock {version('swarmdock')}")
        except PackageNotFoundError:  # an image with the portions only
            print(f"swarmdock {version('swarmdock-tools')}")
        return 0
    command = COMMANDS.get(argv[0])
    if command is None:
        print(f"swarmdock: unknown command {argv[0]!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module_name, func_name = command.target.split(":")
    try:
        func = getattr(importlib.import_module(module_name), func_name)
    except ModuleNotFoundError as exc:  # a lean image: the services, not every tool
        print(
            f"swarmdock {argv[0]}: this installation lacks {exc.name!r}, which the command "
            "needs; the vehicle image carries the services only. Install the tools' extras "
            "(pip install 'swarmdock-tools[eval]' with the dashboards portion) or use the "
            "development environment (scripts/bootstrap)",
            file=sys.stderr,
        )
        return 2
    try:
        return int(func(argv[1:]) or 0)
    except KeyboardInterrupt:
        return 130


def run() -> None:
    """The program (``swarmdock`` and ``python -m swarmdock.tools``): :func:`main`, then a
    service leaves without the interpreter's finalisation once it has closed its session and
    flushed its logs: finalisation can abort the process ("FATAL: exception not rethrown",
    SIGABRT) while native threads of Zenoh or onnxruntime still wind down, which turned a clean
    stop into exit -6 (seen for the charger in a CI run; ``swarmdock host`` did it already)."""
    argv = sys.argv[1:]
    code = main(argv)
    command = COMMANDS.get(argv[0]) if argv else None
    if command is not None and command.service:
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
