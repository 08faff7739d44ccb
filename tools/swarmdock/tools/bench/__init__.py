"""``swarmdock bench``: the benchmarks. ``montecarlo`` runs docking attempts with every service in
the loop; ``speed`` measures every speed figure beside its bare-library baseline (``bench all``)
and the camera twin (``bench render``). They print their figures; tests never assert timings."""

from __future__ import annotations

import sys


def entry(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(
            "usage: swarmdock bench "
            "{docking,all,render,swarm,memory,fusion,horizon,capture,compare} [options]\n\n"
            "  docking   Monte Carlo docking attempts, all services in the loop\n"
            "  all       every speed figure beside its bare-library baseline\n"
            "  render    camera-twin rendering FPS and bare-physics speed-up\n"
            "  swarm     swarm-level simulation: every scheduler over D simulated days\n"
            "  memory    each service's resident memory by import and start-up step\n"
            "  fusion    fused track against the best detector on recorded approaches\n"
            "  horizon   the horizon estimate against our cameras' true horizons\n"
            "  capture   capture -> detection latency on a recording, as the real aPad runs\n"
            "  compare   this tree's speed against another revision's, in alternating pairs\n\n"
            "swarmdock bench <name> --help for each one's options."
        )
        return 0
    name, rest = argv[0], argv[1:]
    if name == "docking":
        from swarmdock.tools.bench import montecarlo

        return montecarlo.docking_entry(rest)
    if name == "swarm":
        from swarmdock.tools.bench import swarm

        return swarm.swarm_entry(rest)
    if name == "fusion":
        from swarmdock.tools.bench import fusion

        return fusion.entry(rest)
    if name == "horizon":
        from swarmdock.tools.bench import horizon

        return horizon.entry(rest)
    if name == "capture":
        from swarmdock.tools.bench import capture

        return capture.entry(rest)
    if name == "compare":
        from swarmdock.tools.bench import compare

        return compare.entry(rest)
    if name == "memory":
        from swarmdock.tools.bench import memory

        return memory.entry(rest)
    if name in ("all", "render"):
        from swarmdock.tools.bench import speed

        return speed.entry(name, rest)
    print(
        f"swarmdock bench: unknown benchmark {name!r} "
        "(docking, all, render, swarm, memory, fusion, horizon, capture, compare)",
        file=sys.stderr,
    )
    return 2
