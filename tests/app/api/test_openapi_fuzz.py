"""``schemathesis run URL/openapi.json --checks all`` against a real ``millstab serve``: the
examples, coverage, fuzzing and stateful phases (which follow the OpenAPI links from each submit to
its job) find no server error and no response that differs from the document. The run reads the
repository's ``schemathesis.toml`` (cwd), as a developer's run does; it is bounded in time."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from _cluster_kit import Cluster

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[3]
#: time budget of the whole run [s]: each phase gets its share, the stateful one reaches jobs
MAX_TIME_S = 60


def _schemathesis() -> list[str]:
    exe = Path(sys.executable).with_name("schemathesis")
    return [str(exe)] if exe.exists() else [shutil.which("schemathesis") or "schemathesis"]


def test_schemathesis_run_with_every_check_is_clean(tmp_path):
    # the request-rate limit (documented 429) would answer most of the generated calls
    server = Cluster(tmp_path, None, workers=1, rate_limit_per_minute=1_000_000)
    server.serve()
    try:
        p = subprocess.run(
            [*_schemathesis(), "run", f"{server.url}/openapi.json", "--checks", "all",
             # DELETE of an unfinished job is its cancel and keeps it readable (schemathesis.toml)
             "--exclude-checks", "use_after_free",
             "--phases", "examples,coverage,fuzzing,stateful", "--max-examples", "5", "--workers", "1",
             "--max-time", str(MAX_TIME_S), "--no-shrink", "--no-color", "--request-timeout", "20",
             "--seed", "1"],
            cwd=REPO, capture_output=True, text=True, timeout=MAX_TIME_S * 4)
    finally:
        server.stop()
    out = p.stdout
    assert p.returncode == 0, out[-6000:] + p.stderr[-2000:]
    # every operation was exercised, every phase ran and passed
    selected = re.search(r"Selected: (\d+)/(\d+)", out)
    assert selected and selected[1] == selected[2] and f"Tested: {selected[1]}" in out, out[-3000:]
    for phase in ("Examples", "Coverage", "Fuzzing", "Stateful"):
        assert re.search(rf"✅\s+{phase}", out), (phase, out[-3000:])
    # the stateful phase followed the links from the submits to their jobs
    links = re.search(r"API Links:\s+(\d+) covered", out)
    assert links and int(links[1]) >= 5, out[-3000:]
