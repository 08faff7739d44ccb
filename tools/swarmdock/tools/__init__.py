"""swarmdock tools: CLI, launcher, mission API, demo, benchmarks, field scenarios, datasets,
evaluation, training."""

if __name__ != "swarmdock.tools":  # e.g. `import tools.swarmdock.tools` from the repository root
    raise ImportError(
        f"{__name__}: import this package as swarmdock.tools (a second import name would load a "
        "second copy of every module); install the workspace with scripts/bootstrap"
    )
