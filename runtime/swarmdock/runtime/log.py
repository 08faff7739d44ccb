"""Structured logging: one line per record, key=value fields or JSON."""

from __future__ import annotations

import json
import logging
import sys
from typing import Any


class _Formatter(logging.Formatter):
    def __init__(self, *, as_json: bool, service: str, by_logger: bool = False) -> None:
        super().__init__()
        self.as_json = as_json
        self.service = service
        self.by_logger = by_logger

    def _service(self, record: logging.LogRecord) -> str:
        # several services in one process: each record says which (its logger swarmdock.<name>)
        if self.by_logger and record.name.startswith("swarmdock.") and record.name.count(".") == 1:
            return record.name.split(".", 1)[1]
        return self.service

    def format(self, record: logging.LogRecord) -> str:
        fields: dict[str, Any] = getattr(record, "fields", {})
        service = self._service(record)
        if self.as_json:
            doc = {
                "t": round(record.created, 3),
                "level": record.levelname.lower(),
                "service": service,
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
            f"{self.formatTime(record, '%H:%M:%S')} {record.levelname[0]} [{service}] "
            f"{record.getMessage()}{' ' + extra if extra else ''}"
        )
        if record.exc_info:
            line += "\n" + self.formatException(record.exc_info)
        return line


def setup(
    service: str, *, level: str = "info", as_json: bool = False, by_logger: bool = False
) -> logging.Logger:
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter(as_json=as_json, service=service, by_logger=by_logger))
    root.addHandler(handler)
    root.setLevel(level.upper())
    return logging.getLogger(f"swarmdock.{service}")


def kv(**fields: Any) -> dict[str, Any]:
    """``log.info("msg", extra=kv(a=1))`` attaches structured fields to a record."""
    return {"fields": fields}
