"""The one package that owns Zenoh set-up, settings, the clock, logging, liveliness, the frame
codec and the declared wiring.

Import its modules directly (``swarmdock.runtime.bus``, ``.clock``, ...): this file re-exports
nothing, so importing one light module (``errors``, ``frames``) never opens Zenoh.
"""

if __name__ != "swarmdock.runtime":  # e.g. `import runtime.swarmdock.runtime` from the repo root
    raise ImportError(
        f"{__name__}: import this package as swarmdock.runtime (a second import name would load a "
        "second copy of every module); install the workspace with scripts/bootstrap"
    )
