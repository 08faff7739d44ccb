"""The swarmdock wire contract: message models, the key-expression catalogue and the codec.

Depends on nothing else of swarmdock; an outside client can use the JSON Schemas in ``json/``.
"""

if (
    __name__ != "swarmdock.schemas"
):  # e.g. `import schemas.swarmdock.schemas` from the repository root
    raise ImportError(
        f"{__name__}: import this package as swarmdock.schemas (a second import name would load a "
        "second copy of every module); install the workspace with scripts/bootstrap"
    )


from swarmdock.schemas import messages
from swarmdock.schemas.codec import decode, encode
from swarmdock.schemas.errors import DecodeError, KeyError_, SchemaError
from swarmdock.schemas.keys import Keys

__all__ = ["DecodeError", "KeyError_", "Keys", "SchemaError", "decode", "encode", "messages"]
