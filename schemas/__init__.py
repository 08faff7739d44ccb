"""The swarmdock wire contract: message models, the key-expression catalogue and the codec.

Depends on nothing else of swarmdock; an outside client can use the JSON Schemas in ``json/``.
"""

from swarmdock.schemas import messages
from swarmdock.schemas.codec import decode, encode
from swarmdock.schemas.errors import DecodeError, KeyError_, SchemaError
from swarmdock.schemas.keys import Keys

__all__ = ["DecodeError", "KeyError_", "Keys", "SchemaError", "decode", "encode", "messages"]
