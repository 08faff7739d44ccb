"""The vehicle services: one folder, one process each; they meet only on the bus."""

if (
    __name__ != "swarmdock.services"
):  # e.g. `import services.swarmdock.services` from the repository root
    raise ImportError(
        f"{__name__}: import this package as swarmdock.services (a second import name would load a "
        "second copy of every module); install the workspace with scripts/bootstrap"
    )
