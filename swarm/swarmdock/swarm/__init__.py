"""Swarm-level services: the docking-request broker and the scheduler."""

if __name__ != "swarmdock.swarm":  # e.g. `import swarm.swarmdock.swarm` from the repository root
    raise ImportError(
        f"{__name__}: import this package as swarmdock.swarm (a second import name would load a "
        "second copy of every module); install the workspace with scripts/bootstrap"
    )
