"""The one-way layering of the distribution: solver <- worker <- app.

Every ``import`` statement of every module is read with :mod:`ast`, at module level and inside
functions (deferred imports count as much as the others), relative imports resolved against the
importing module's package:

- ``solver`` imports neither ``worker`` nor ``app``, nor the web and queue libraries;
- ``worker`` does not import ``app``;
- ``solver/kernels`` (the numba kernels) imports nothing of ``solver`` outside ``solver.kernels``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: libraries of the service side that the numerical package never imports
SERVICE_LIBRARIES = ("fastapi", "starlette", "uvicorn", "celery", "redis", "httpx", "typer", "plotly")


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imported_modules(path: Path, root: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in ``path``; ``from p import n`` gives both
    ``p`` and ``p.n`` (``n`` may be a submodule)."""
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")
                if node.level - 1:
                    base_parts = base_parts[: -(node.level - 1)]
                target = ".".join([*base_parts, *([node.module] if node.module else [])])
            else:
                target = node.module
            out.append((node.lineno, target))
            out.extend((node.lineno, f"{target}.{a.name}") for a in node.names if a.name != "*")
    return out


def within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def violations(root: Path) -> list[str]:
    """Every import of the packages under ``root`` that goes against the layering."""
    found = []
    for package in ("solver", "worker", "app"):
        for path in sorted((root / package).rglob("*.py")):
            importer = module_name(path, root)
            for line, target in imported_modules(path, root):
                where = f"{path.relative_to(root)}:{line} imports {target}"
                if package == "solver":
                    for other in ("worker", "app", *SERVICE_LIBRARIES):
                        if within(target, other):
                            found.append(f"{where} (solver must not import {other})")
                    if (within(importer, "solver.kernels") and within(target, "solver")
                            and not within(target, "solver.kernels") and target != "solver"):
                        found.append(f"{where} (the kernels import nothing of solver outside solver.kernels)")
                elif package == "worker" and within(target, "app"):
                    found.append(f"{where} (worker must not import app)")
    return found


def test_imports_point_one_way():
    assert violations(ROOT) == []


def test_every_layer_is_read():
    # the check must see the packages it guards (a moved tree would otherwise pass vacuously)
    for package in ("solver", "solver/kernels", "worker", "app"):
        assert list((ROOT / package).glob("*.py")), package


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text, encoding="utf-8")
    for package in ("solver", "solver/kernels", "worker", "app"):
        (tmp_path / package).mkdir(parents=True, exist_ok=True)
        (tmp_path / package / "__init__.py").touch()
    return tmp_path


@pytest.mark.parametrize(("files", "expected"), [
    ({"solver/kernels/k.py": "def warm():\n    from ..simulate import simulate_cut\n"},
     "solver/kernels/k.py:2 imports solver.simulate"),
    ({"solver/kernels/k.py": "from solver import model\n"}, "solver/kernels/k.py:1 imports solver.model"),
    ({"solver/x.py": "def f():\n    import worker.store\n"}, "solver/x.py:2 imports worker.store"),
    ({"solver/x.py": "import fastapi\n"}, "solver/x.py:1 imports fastapi"),
    ({"worker/w.py": "def f():\n    from app.jobs import JobService\n"}, "worker/w.py:2 imports app.jobs"),
    ({"worker/sub/w.py": "from ...app import jobs\n"}, "worker/sub/w.py:1 imports app"),
])
def test_a_reversed_import_is_found(tmp_path, files, expected):
    found = violations(_tree(tmp_path, files))
    assert any(v.startswith(expected) for v in found), found


def test_allowed_imports_pass(tmp_path):
    root = _tree(tmp_path, {
        "solver/kernels/k.py": "from ._jit import jit\nfrom . import other\n",
        "solver/sim/w.py": "def warm():\n    from ..kernels import k\n    from ..model import M\n",
        "worker/w.py": "from solver import spec\n",
        "app/a.py": "from worker.store import Store\nfrom solver import spec\n",
    })
    assert violations(root) == []
