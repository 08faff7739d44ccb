"""Encoding and decoding of wire messages (UTF-8 JSON), with errors that name what was wrong."""

from __future__ import annotations

from typing import TypeVar

from pydantic import ValidationError

from swarmdock.schemas.errors import DecodeError
from swarmdock.schemas.messages import Message

M = TypeVar("M", bound=Message)

MAX_PAYLOAD_BYTES = 2_000_000


def encode(message: Message) -> bytes:
    return message.model_dump_json().encode()


def decode(model: type[M], payload: bytes | bytearray | memoryview | str) -> M:
    """Decode ``payload`` into ``model`` or raise :class:`DecodeError` with a precise reason."""
    name = model.__name__
    if isinstance(payload, str):
        payload = payload.encode("utf-8", "surrogatepass")
    raw = bytes(payload)
    if len(raw) > MAX_PAYLOAD_BYTES:
        raise DecodeError(name, f"payload of {len(raw)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    if not raw:
        raise DecodeError(name, "empty payload")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DecodeError(
            name, f"payload is not UTF-8 ({exc.reason} at byte {exc.start})"
        ) from None
    try:
        return model.model_validate_json(text)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in err['loc']) or '<root>'}: {err['msg']}"
            for err in exc.errors(include_url=False)[:5]
        )
        more = "" if exc.error_count() <= 5 else f" (+{exc.error_count() - 5} more)"
        raise DecodeError(name, problems + more) from None
