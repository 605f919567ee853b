"""The JSON Schemas published in docs/schemas/ are the ones the models generate."""

from __future__ import annotations

import json

from app.schemas import DEFAULT_FOLDER, schema_texts, write_schemas

REGENERATE = "regenerate with: .venv/bin/python -m app.schemas"


def test_docs_schemas_are_up_to_date():
    expected = schema_texts()
    on_disk = {p.name for p in DEFAULT_FOLDER.glob("*.json")}
    assert on_disk == set(expected), f"docs/schemas/ holds {sorted(on_disk)}, expected {sorted(expected)}; {REGENERATE}"
    for name, text in expected.items():
        assert (DEFAULT_FOLDER / name).read_text(encoding="utf-8") == text, f"docs/schemas/{name} is stale; {REGENERATE}"


def test_write_schemas_writes_valid_json_schemas(tmp_path):
    paths = write_schemas(tmp_path / "out")
    assert {p.name for p in paths} == set(schema_texts())
    for p in paths:
        doc = json.loads(p.read_text(encoding="utf-8"))
        assert doc["type"] == "object" and doc["properties"]
        # request models forbid unknown fields, so the schema says so
        if p.stem in ("system", "operation", "lobe-request", "simulation-request"):
            assert doc["additionalProperties"] is False
