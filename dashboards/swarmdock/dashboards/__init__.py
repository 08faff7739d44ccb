"""The shore operator dashboard (rerun)."""

if (
    __name__ != "swarmdock.dashboards"
):  # e.g. `import dashboards.swarmdock.dashboards` from the repository root
    raise ImportError(
        f"{__name__}: import this package as swarmdock.dashboards (a second import name would load a "
        "second copy of every module); install the workspace with scripts/bootstrap"
    )
