"""Write the published JSON Schemas (``docs/schemas/<name>.json``) from the pydantic models.

``python -m app.schemas [FOLDER]`` regenerates them (default ``docs/schemas`` of the
checkout); a test checks that the committed files are up to date.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from solver import spec

#: the checkout's schema folder
DEFAULT_FOLDER = Path(__file__).resolve().parents[1] / "docs" / "schemas"


def schema_texts() -> dict[str, str]:
    """File name -> JSON text of every schema in :func:`solver.spec.schemas`."""
    return {
        f"{name}.json": json.dumps(model.model_json_schema(), indent=1, sort_keys=True) + "\n"
        for name, model in spec.schemas().items()
    }


def write_schemas(folder: Path | str = DEFAULT_FOLDER) -> list[Path]:
    """Write ``<name>.json`` for every published schema into ``folder``; returns the paths written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in schema_texts().items():
        path = folder / name
        path.write_text(text, encoding="utf-8")
        written.append(path)
    return written


if __name__ == "__main__":
    for p in write_schemas(sys.argv[1] if len(sys.argv) > 1 else DEFAULT_FOLDER):
        print(p)
