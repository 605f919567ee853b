"""``POST /v1/lobes`` with an imported workpiece mesh: a mesh without its clamped face is refused
with 422 naming the field, and nothing is queued."""

from __future__ import annotations

import json
from pathlib import Path

import meshio
import numpy as np
import pytest
from skfem import MeshTet
from skfem.io.meshio import to_meshio

pytestmark = pytest.mark.anyio

EXAMPLE = Path(__file__).resolve().parents[3] / "app" / "examples" / "lobes_seed_t_bar_60mm.json"


async def test_mesh_without_a_clamped_face_is_422_and_nothing_is_queued(client, tmp_path):
    path = tmp_path / "part.vtu"
    meshio.write(path, to_meshio(MeshTet.init_tensor(*(np.linspace(0, 10, 3),) * 3)))
    body = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    body["system"]["workpiece"]["geometry"] = {"kind": "mesh", "path": str(path)}
    r = await client.post("/v1/lobes", json=body)
    assert r.status_code == 422 and "clamped_sets" in r.text
    body["system"]["workpiece"]["geometry"]["clamped_plane"] = {"axis": "z", "coordinate_mm": -5}
    r = await client.post("/v1/lobes", json=body)
    assert r.status_code == 422 and "workpiece.geometry.clamped_plane" in r.text
    assert (await client.get("/v1/jobs")).json()["total"] == 0
