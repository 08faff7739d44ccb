"""Export the JSON Schema of every wire message into ``schemas/json/`` (committed)."""

from __future__ import annotations

import json
from pathlib import Path

from swarmdock.schemas.keys import catalogue_markdown
from swarmdock.schemas.messages import ALL_MESSAGES

# the portion's folder (schemas/ in a checkout): the published contract sits at its top
_PORTION = Path(__file__).resolve().parents[2]
JSON_DIR = _PORTION / "json"
README = _PORTION / "README.md"
_TABLE_START = "<!-- catalogue:start -->"
_TABLE_END = "<!-- catalogue:end -->"


def rendered_schemas() -> dict[str, str]:
    """File name -> JSON text for every message model."""
    out: dict[str, str] = {}
    for model in ALL_MESSAGES:
        schema = model.model_json_schema(mode="validation")
        schema["$id"] = f"https://swarmdock.dev/schemas/v1/{model.__name__}.json"
        out[f"{model.__name__}.json"] = json.dumps(schema, indent=2, sort_keys=True) + "\n"
    return out


def rendered_readme(current: str) -> str:
    start, end = current.index(_TABLE_START), current.index(_TABLE_END)
    return current[: start + len(_TABLE_START)] + "\n" + catalogue_markdown() + current[end:]


def drift() -> list[str]:
    """Names of committed files that differ from what the models produce now."""
    stale = []
    for name, text in rendered_schemas().items():
        path = JSON_DIR / name
        if not path.exists() or path.read_text() != text:
            stale.append(name)
    known = set(rendered_schemas())
    stale += [p.name + " (no model)" for p in JSON_DIR.glob("*.json") if p.name not in known]
    current = README.read_text()
    if rendered_readme(current) != current:
        stale.append("README.md (catalogue table)")
    return stale


def write() -> list[str]:
    JSON_DIR.mkdir(exist_ok=True)
    written = []
    for name, text in rendered_schemas().items():
        path = JSON_DIR / name
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
            written.append(name)
    README.write_text(rendered_readme(README.read_text()))
    return written
