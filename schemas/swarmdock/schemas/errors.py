"""The root of every swarmdock error, and the errors of the wire contract.

The one error tree (each package's ``errors.py`` adds its branch under the root, so a caller can
catch ``SwarmdockError`` for "anything swarmdock refused"):

SwarmdockError                 root (here, since the contract depends on nothing of ours)
├── SchemaError                anything wrong with a key or a payload
│   ├── KeyError_              an invalid id, dock index or key expression
│   └── DecodeError            a payload that is not a valid message; ``reason`` says what
├── RuntimeError_              swarmdock.runtime.errors: settings, bus, clock
├── EdgeError                  swarmdock.edge.errors: devices and serial links
├── SimError                   swarmdock.sim.errors: a world or scenario that cannot be built
├── ToolError                  swarmdock.tools.errors: wiring files, datasets, tool arguments
└── ModelError                 swarmdock.services.nn.detector: a model or verifier file
"""

from __future__ import annotations


class SwarmdockError(Exception):
    """Root of every error swarmdock raises on purpose."""


class SchemaError(SwarmdockError):
    """Base of every wire-contract error."""


class KeyError_(SchemaError, ValueError):
    """An id, a dock index or a key expression is not valid."""


class DecodeError(SchemaError, ValueError):
    """A payload does not decode into the expected message."""

    def __init__(self, model: str, reason: str) -> None:
        super().__init__(f"{model}: {reason}")
        self.model = model
        self.reason = reason
