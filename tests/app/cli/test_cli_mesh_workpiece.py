"""``millstab lobes`` with a block and an imported mesh: runs, and a mesh without its clamped
face exits 2 naming the field."""

from __future__ import annotations

import json
from pathlib import Path

import meshio
import numpy as np
from skfem import MeshTet
from skfem.io.meshio import to_meshio
from typer.testing import CliRunner

from app.cli.main import cli
from solver import spec

EXAMPLE = Path(__file__).resolve().parents[3] / "app" / "examples" / "lobes_seed_t_bar_60mm.json"


def _request(tmp_path, geometry) -> Path:
    body = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    body["system"]["workpiece"]["geometry"] = geometry
    body["spindle_speed_rpm"]["count"] = 5
    p = tmp_path / "req.json"
    p.write_text(json.dumps(body), encoding="utf-8")
    return p


def test_imported_mesh_without_a_clamped_face_exits_2(tmp_path):
    path = tmp_path / "part.vtu"
    meshio.write(path, to_meshio(MeshTet.init_tensor(*(np.linspace(-5, 5, 3),) * 2, np.linspace(-20, 0, 5))))
    r = CliRunner().invoke(cli, ["lobes", str(_request(tmp_path, {"kind": "mesh", "path": str(path)})),
                                 "--out", str(tmp_path / "res.json")])
    assert r.exit_code == 2, r.output
    assert "clamped_sets" in r.stderr and "Traceback" not in r.output
    assert not (tmp_path / "res.json").exists()
    # the same mesh clamped at its bottom plane runs
    geometry = {"kind": "mesh", "path": str(path), "clamped_plane": {"axis": "z", "coordinate_mm": -20}}
    r = CliRunner().invoke(cli, ["lobes", str(_request(tmp_path, geometry)), "--out", str(tmp_path / "res.json")])
    assert r.exit_code == 0, r.output
    result = spec.LobeResult.model_validate_json((tmp_path / "res.json").read_text(encoding="utf-8"))
    assert len(result.boundary) == 5
