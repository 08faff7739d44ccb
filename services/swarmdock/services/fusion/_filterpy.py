"""filterpy without scipy.stats until something asks for it.

``import filterpy`` imports ``filterpy.stats`` for the filters' likelihood properties, and that
module imports ``scipy.stats``: ~40 MiB resident in the fusion process (and in a composed
host), for functions fusion never calls. :func:`install` puts a stand-in for
``filterpy.stats`` in ``sys.modules`` before filterpy is imported: ``logpdf`` (the one name
filterpy's filters import from it) and every other attribute load the real module on first
use, so a caller of the likelihoods still gets them. Nothing changes if filterpy is already
imported."""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types
from pathlib import Path
from typing import Any

_REAL = "filterpy.stats.stats"  # the module filterpy.stats re-exports


def _real() -> types.ModuleType:
    return importlib.import_module(_REAL)


class _LazyStats(types.ModuleType):
    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(_real(), name)


def logpdf(*args: Any, **kwargs: Any) -> Any:
    return _real().logpdf(*args, **kwargs)


def install() -> bool:
    """Put the stand-in in place; False when filterpy (or its stats) is already imported or not
    installed."""
    if "filterpy" in sys.modules or "filterpy.stats" in sys.modules:
        return False
    spec = importlib.util.find_spec("filterpy")
    if spec is None or spec.origin is None:
        return False
    stub = _LazyStats("filterpy.stats", __doc__)
    stub.__path__ = [str(Path(spec.origin).parent / "stats")]  # its submodules stay importable
    stub.logpdf = logpdf  # type: ignore[attr-defined]
    sys.modules["filterpy.stats"] = stub
    return True
