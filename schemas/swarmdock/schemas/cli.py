"""``swarmdock schemas``: write or check the committed JSON Schemas and key catalogue."""

from __future__ import annotations

import argparse

from swarmdock.schemas import export


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock schemas",
        description="Export every wire message's JSON Schema to schemas/json/ and the key "
        "catalogue table to schemas/README.md, or check that they are current.",
    )
    parser.add_argument("--write", action="store_true", help="rewrite the files")
    args = parser.parse_args(argv)
    if args.write:
        written = export.write()
        print(
            f"wrote {len(written)} schema file(s) to {export.JSON_DIR}"
            + (": " + ", ".join(written) if written else "")
        )
        return 0
    stale = export.drift()
    if stale:
        print("out of date (run `swarmdock schemas --write`): " + ", ".join(stale))
        return 1
    print(f"{len(export.rendered_schemas())} schemas and the key catalogue are current")
    return 0
