"""The simulated world (physics, docks, camera twin) and the simulated drivers."""

if __name__ != "swarmdock.sim":  # e.g. `import sim.swarmdock.sim` from the repository root
    raise ImportError(
        f"{__name__}: import this package as swarmdock.sim (a second import name would load a "
        "second copy of every module); install the workspace with scripts/bootstrap"
    )
