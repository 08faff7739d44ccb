"""The hardware boundary: real drivers and their simulated twins behind the same interfaces."""

if __name__ != "swarmdock.edge":  # e.g. `import edge.swarmdock.edge` from the repository root
    raise ImportError(
        f"{__name__}: import this package as swarmdock.edge (a second import name would load a "
        "second copy of every module); install the workspace with scripts/bootstrap"
    )
