"""Errors of the wire contract.

SchemaError            anything wrong with a key or a payload
├── KeyError_          an invalid id, dock index or key expression
└── DecodeError        a payload that is not a valid message (bad JSON, wrong or missing
                       fields, out-of-range values); ``reason`` says exactly what
"""

from __future__ import annotations


class SchemaError(Exception):
    """Base of every wire-contract error."""


class KeyError_(SchemaError, ValueError):
    """An id, a dock index or a key expression is not valid."""


class DecodeError(SchemaError, ValueError):
    """A payload does not decode into the expected message."""

    def __init__(self, model: str, reason: str) -> None:
        super().__init__(f"{model}: {reason}")
        self.model = model
        self.reason = reason
