"""Structured logging: one line per record, key=value fields or JSON."""

from __future__ import annotations

import json
import logging
import sys
from typing import Any


class _Formatter(logging.Formatter):
    def __init__(self, *, as_json: bool, service: str) -> None:
        super().__init__()
        self.as_json = as_json
        self.service = service

    def format(self, record: logging.LogRecord) -> str:
        fields: dict[str, Any] = getattr(record, "fields", {})
        if self.as_json:
            doc = {
                "t": round(record.created, 3),
                "level": record.levelname.lower(),
                "service": self.service,
                "msg": record.getMessage(),
                **fields,
            }
            if record.exc_info:
                doc["exc"] = self.formatException(record.exc_info)
            return json.dumps(doc, default=str)
        extra = " ".join(
            f"{k}={v!r}" if isinstance(v, str) else f"{k}={v}" for k, v in fields.items()
        )
        line = (
            f"{self.formatTime(record, '%H:%M:%S')} {record.levelname[0]} [{self.service}] "
            f"{record.getMessage()}{' ' + extra if extra else ''}"
        )
        if record.exc_info:
            line += "\n" + self.formatException(record.exc_info)
        return line


def setup(service: str, *, level: str = "info", as_json: bool = False) -> logging.Logger:
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter(as_json=as_json, service=service))
    root.addHandler(handler)
    root.setLevel(level.upper())
    return logging.getLogger(f"swarmdock.{service}")


def kv(**fields: Any) -> dict[str, Any]:
    """``log.info("msg", extra=kv(a=1))`` attaches structured fields to a record."""
    return {"fields": fields}
