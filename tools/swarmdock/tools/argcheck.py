"""Checks of command-line arguments that argparse's types cannot make, run before any long work
starts, so that a wrong path is said at once (exit 2) instead of as a traceback at the end."""

from __future__ import annotations

import argparse
from pathlib import Path


def make_dir(parser: argparse.ArgumentParser, path: Path, flag: str) -> None:
    """Create ``path`` (and its parents) for the output of ``flag``, or refuse the flag."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        parser.error(f"{flag} {path}: cannot create it: {exc.strerror or exc}")
