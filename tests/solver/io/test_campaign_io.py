"""Campaign reading and writing: round trips of every format, malformed files of each kind give
the documented problem (file + line or JSON path), nothing is half-imported, real data loads."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from solver import spec
from solver.io import CampaignError, read_campaign, summarize, write_campaign
from solver.io.campaign import campaign_zip_bytes
from solver.io.frf import read_frf_csv, read_frf_uff, write_frf_csv, write_frf_uff
from solver.io.problems import FileProblems
from solver.io.signals import read_signals, write_signals
from solver.identify.synthetic import SyntheticCut, SyntheticTruth, make_campaign
from solver.model import ModalSet

REPO = Path(__file__).resolve().parents[3]
BUNDLED = REPO / "tests" / "data"
SHARED = REPO.parent / "shared" / "data"

FREQ = np.arange(0.0, 4000.0 + 1, 5.0)
G = 1.0 / (1e7 * (1 - (FREQ / 2834.0) ** 2 + 2j * 0.03 * FREQ / 2834.0))


def _truth(**kw):
    modes = ModalSet(2 * np.pi * np.array([2834.0]), np.array([0.03]), np.array([1e7]), np.eye(3)[:1])
    cuts = (
        SyntheticCut("a", 16200, 1.0, 0.1, file_format="csv"),
        SyntheticCut("b", 16200, 1.0, 0.2, file_format="hdf5"),
        SyntheticCut("c", 16200, 1.0, 0.15, file_format="tdms", temperature_degc=100.0),
    )
    base = dict(modes=modes, coefficients=np.array([796e6, 168e6, 0, 20e3, 15e3, 0]), cuts=cuts,
                frf_pairs=(("x", "x"),), revolutions=10, idle_revolutions=2)
    base.update(kw)
    return SyntheticTruth(**base)


# ------------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("quantity", ["receptance", "mobility", "accelerance"])
def test_frf_csv_round_trip_is_exact(quantity):
    f = FREQ[1:]  # 0 Hz cannot be expressed as mobility or accelerance
    freq, g = read_frf_csv(write_frf_csv(f, G[1:], quantity), "a.csv", quantity)
    # repr() of a float round-trips exactly; the unit conversion costs a few ulps
    np.testing.assert_array_equal(freq, f)
    np.testing.assert_allclose(g, G[1:], rtol=1e-13)


@pytest.mark.parametrize("quantity", ["receptance", "mobility", "accelerance"])
def test_frf_uff58_round_trip(quantity):
    f = FREQ[1:]
    freq, g = read_frf_uff(write_frf_uff(f, G[1:], "x", "y", quantity), "a.uff", quantity)
    np.testing.assert_allclose(freq, f, rtol=1e-12)
    # dataset 58 ASCII stores about 13 significant digits
    np.testing.assert_allclose(g, G[1:], rtol=1e-10)


@pytest.mark.parametrize("name", ["s.csv", "s.h5", "s.tdms"])
def test_signals_round_trip_is_exact(name):
    rng = np.random.default_rng(3)
    ch = {"Fx_N": rng.standard_normal(500) * 50, "Fy_N": rng.standard_normal(500), "extra_V": np.arange(500.0)}
    back = read_signals(write_signals(ch, 50000.0, name), name)
    assert list(back) == list(ch)  # unknown channels are kept
    for k in ch:
        np.testing.assert_array_equal(back[k], ch[k])


@pytest.mark.parametrize("target", ["camp", "camp.zip"])
def test_campaign_round_trip_folder_and_zip(tmp_path, target):
    data = make_campaign(_truth(frf_format="uff"))
    write_campaign(data, tmp_path / target)
    back = read_campaign(tmp_path / target)
    assert back.campaign == data.campaign
    for k, m in data.frfs.items():
        np.testing.assert_allclose(back.frfs[k].receptance, m.receptance, rtol=1e-10)
    for k, r in data.recordings.items():
        assert back.recordings[k].sample_rate == r.sample_rate
        for ch, v in r.channels.items():
            np.testing.assert_array_equal(back.recordings[k].channels[ch], v)
    # the same campaign from zip bytes (what the service receives)
    again = read_campaign(campaign_zip_bytes(data))
    assert again.campaign == data.campaign


def test_zip_of_the_folder_with_a_top_directory(tmp_path):
    data = make_campaign(_truth())
    write_campaign(data, tmp_path / "camp")
    shutil.make_archive(str(tmp_path / "wrapped"), "zip", tmp_path, "camp")
    assert read_campaign(tmp_path / "wrapped.zip").campaign == data.campaign


# ------------------------------------------------------------------------------- malformed
def _csv(text):
    return text.encode()


@pytest.mark.parametrize(
    "content, where, words",
    [
        ("", "", "empty"),
        ("freq,re,im\n1,2,3\n", "line 1", "header"),
        ("frequency_hz,real_m_per_n,imag_m_per_n\n1,2,3\n2,nan,1\n", "line 3", "non-finite"),
        ("frequency_hz,real_m_per_n,imag_m_per_n\n1,2,3\n2,abc,1\n", "line 3", "non-numeric"),
        ("frequency_hz,real_m_per_n,imag_m_per_n\n1,2,3\n2,1\n", "line 3", "cells"),
        ("frequency_hz,real_m_per_s_per_n,imag_m_per_s_per_n\n1,2,3\n2,1,1\n", "line 1", "mobility units"),
        ("frequency_hz,real_m_per_n,imag_m_per_n\n1,2,3\n", "", "at least 2"),
        ("frequency_hz,real_m_per_n,imag_m_per_n\n2,2,3\n1,1,1\n", "point 2", "increase"),
    ],
    ids=["empty", "wrong-header", "nan", "non-numeric", "truncated-row", "wrong-units", "one-line", "order"],
)
def test_malformed_frf_csv(content, where, words):
    with pytest.raises(FileProblems) as exc:
        read_frf_csv(_csv(content), "frf/x.csv")
    p = exc.value.problems[0]
    assert p.file == "frf/x.csv" and p.where == where and words.split()[0] in str(p)


def test_malformed_uff():
    good = write_frf_uff(FREQ[1:], G[1:], "x", "x", "mobility")
    cases = {b"": "empty", b"nonsense\nlines\n": "dataset 58", good[: len(good) // 3]: "dataset 58"}
    for blob, words in cases.items():
        with pytest.raises(FileProblems) as exc:
            read_frf_uff(blob, "a.uff")
        assert words in str(exc.value)
    with pytest.raises(FileProblems, match="mobility"):  # wrong units: file says mobility
        read_frf_uff(good, "a.uff", "receptance")


@pytest.mark.parametrize(
    "content, words",
    [
        ("", "empty"),
        ("Fx_N,Fy_N\n1,2\n3\n", "line 3: got 1 cells"),
        ("Fx_N,Fy_N\n1,2\n3,nan\n", "line 3: non-finite"),
        ("Fx_kN,Fy_N\n1,2\n3,4\n", "unit 'kN', expected 'Fx_N'"),
        ("Fx_N,Fy_N\n", "no samples"),
        ("1.0,2.0\n3,4\n", "channel names"),
    ],
    ids=["empty", "truncated", "nan", "wrong-units", "header-only", "no-header"],
)
def test_malformed_signals_csv(content, words):
    with pytest.raises(FileProblems) as exc:
        read_signals(_csv(content), "cuts/c.csv")
    assert words in str(exc.value) and "cuts/c.csv" in str(exc.value)


@pytest.mark.parametrize("name", ["c.h5", "c.tdms"])
def test_malformed_binary_signals(name):
    good = write_signals({"Fx_N": np.arange(100.0)}, 1000.0, name)
    for blob in (b"", good[: len(good) // 2], b"not a binary file at all" * 10):
        with pytest.raises(FileProblems) as exc:
            read_signals(blob, name)
        assert name in str(exc.value)
    nan = write_signals({"Fx_N": np.array([1.0, np.nan, 2.0])}, 1000.0, name)
    with pytest.raises(FileProblems, match="non-finite"):
        read_signals(nan, name)
    wrong = write_signals({"Fx_lbf": np.arange(5.0)}, 1000.0, name)
    with pytest.raises(FileProblems, match="expected 'Fx_N'"):
        read_signals(wrong, name)


def test_every_problem_is_reported_and_nothing_imported(tmp_path):
    data = make_campaign(_truth())
    root = write_campaign(data, tmp_path / "camp")
    doc = json.loads((root / "campaign.json").read_text())
    doc["cuts"][0]["workpiece"] = "nope"
    doc["cuts"][1]["signals"]["sample_rate_hz"] = 0
    doc["cuts"][2]["signals"]["file"] = "cuts/missing.csv"
    doc["frfs"][0]["quantity"] = "mobility"  # the CSV header says receptance
    (root / "campaign.json").write_text(json.dumps(doc))
    with pytest.raises(CampaignError) as exc:
        read_campaign(root)
    text = str(exc.value)
    # the schema problem stops the cross-file checks (they need a parsed document)...
    assert "cuts[1].signals.sample_rate_hz" in text
    doc["cuts"][1]["signals"]["sample_rate_hz"] = 50000
    (root / "campaign.json").write_text(json.dumps(doc))
    (root / "cuts" / "b.h5").write_bytes(b"")
    with pytest.raises(CampaignError) as exc:
        read_campaign(root)
    wheres = {(p.file, p.where) for p in exc.value.problems}
    # ...and once it parses, every remaining problem is listed in one go
    assert ("campaign.json", "cuts[0].workpiece") in wheres
    assert ("campaign.json", "cuts[2].signals.file") in wheres
    assert ("frf/tcp_xx.csv", "line 1") in wheres
    assert any(p.file == "cuts/b.h5" for p in exc.value.problems)
    assert len(exc.value.problems) == 4


def test_invalid_json_and_missing_campaign(tmp_path):
    with pytest.raises(CampaignError, match="campaign.json: missing"):
        read_campaign(tmp_path)
    (tmp_path / "campaign.json").write_text('{"format": "millstab.campaign/1",\n "cuts": [}')
    with pytest.raises(CampaignError, match="line 2"):
        read_campaign(tmp_path)
    with pytest.raises(CampaignError, match="not a zip"):
        read_campaign(b"PK\x03\x04 truncated")


def test_paths_may_not_leave_the_campaign(tmp_path):
    data = make_campaign(_truth())
    root = write_campaign(data, tmp_path / "camp")
    doc = json.loads((root / "campaign.json").read_text())
    doc["frfs"][0]["file"] = "../outside.csv"
    (root / "campaign.json").write_text(json.dumps(doc))
    (tmp_path / "outside.csv").write_bytes((root / "frf" / "tcp_xx.csv").read_bytes())
    with pytest.raises(CampaignError, match="leaves the campaign folder"):
        read_campaign(root)


def test_campaign_schema_is_published():
    schema = spec.schemas()["campaign"].model_json_schema()
    assert {"format", "model", "frfs", "cuts", "workpieces"} <= set(schema["properties"])


# ------------------------------------------------------------------------------- real data
def _campaign_folders(base: Path):
    return sorted(p for p in base.iterdir() if (p / "campaign.json").is_file()) if base.is_dir() else []


def test_bundled_seed_paper_campaign_loads():
    data = read_campaign(BUNDLED / "seed-paper-stability")
    s = summarize(data)
    # the paper's chart: 104 cuts at 25 and 100 degC, each speed topped by one chatter cut
    assert s.cuts == 104 and s.labels == {"stable": 82, "chatter": 22, "unknown": 0}
    assert s.temperatures_degc == [25.0, 100.0]
    assert s.cuts_with_signals == 0


def test_every_shared_campaign_loads_unchanged():
    folders = _campaign_folders(SHARED) or _campaign_folders(BUNDLED)
    assert folders, "neither ../shared/data nor tests/data holds a campaign"
    for folder in folders:
        data = read_campaign(folder)
        assert summarize(data).cuts == len(json.loads((folder / "campaign.json").read_text())["cuts"])


# ----------------------------------------------------------------- line numbers in campaign.json
def _walk(doc, path=()):
    """Every member and element path of a parsed document, in document order."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield path + (k,)
            yield from _walk(v, path + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield path + (i,)
            yield from _walk(v, path + (i,))


def test_json_line_index_against_an_indented_dump():
    # json.dumps(indent=1) puts every member and every element on its own line, in document
    # order: the index must give strictly increasing lines along the walk, and each member's line
    # must begin with its key; strings with braces, commas and escaped quotes must not confuse it
    from solver.io.problems import json_line_index

    doc = {"a": [1, {"b": "x,}]\"{", "c": [[], {}]}, "tail"], "d": {"e": None, "f": [True, 2.5e-3]}, "g": "\\"}
    text = json.dumps(doc, indent=1)
    lines = text.splitlines()
    index = json_line_index(text)
    paths = list(_walk(doc))
    assert set(index) == set(paths) | {()}
    got = [index[p] for p in paths]
    assert got == sorted(got) and len(set(got)) == len(got)
    for p in paths:
        if isinstance(p[-1], str):
            assert lines[index[p] - 1].lstrip().startswith(json.dumps(p[-1]) + ":"), p
    # the same document on one line: every path is on line 1
    assert set(json_line_index(json.dumps(doc)).values()) == {1}


def test_campaign_problems_carry_the_line_of_the_offending_key(tmp_path):
    root = write_campaign(make_campaign(_truth()), tmp_path / "camp")
    doc = json.loads((root / "campaign.json").read_text())
    doc["cuts"][0]["axial_depth_mm"] = -1.0            # out of range
    del doc["cuts"][1]["spindle_speed_rpm"]             # missing: the line of the cut's object
    doc["cuts"][2]["colour"] = "red"                   # unknown field
    text = json.dumps(doc, indent=2)
    (root / "campaign.json").write_text(text)
    lines = text.splitlines()

    def line_of_key(key, nth):
        hits = [i + 1 for i, ln in enumerate(lines) if ln.lstrip().startswith(f'"{key}":')]
        return hits[nth]

    with pytest.raises(CampaignError) as exc:
        read_campaign(root)
    by_where = {p.where: p for p in exc.value.problems}
    assert by_where["cuts[0].axial_depth_mm"].line == line_of_key("axial_depth_mm", 0)
    assert by_where["cuts[2].colour"].line == line_of_key("colour", 0)
    # the missing key's object: the line where cuts[1] opens, just above its "id"
    assert by_where["cuts[1].spindle_speed_rpm"].line == line_of_key("id", 2) - 1  # ids: frf, cut a, cut b
    assert f"line {line_of_key('axial_depth_mm', 0)}, cuts[0].axial_depth_mm" in str(exc.value)

    # cross-field and file problems of a document that parses carry lines too
    doc = json.loads((root / "campaign.json").read_text())
    doc["cuts"][0]["axial_depth_mm"] = 1.0
    doc["cuts"][1]["spindle_speed_rpm"] = 16200
    del doc["cuts"][2]["colour"]
    doc["cuts"][1]["workpiece"] = "nope"
    doc["cuts"][2]["signals"]["file"] = "cuts/missing.csv"
    text = json.dumps(doc, indent=2)
    (root / "campaign.json").write_text(text)
    lines = text.splitlines()
    with pytest.raises(CampaignError) as exc:
        read_campaign(root)
    by_where = {p.where: p for p in exc.value.problems}
    assert by_where["cuts[1].workpiece"].line == line_of_key("workpiece", 2)  # system.workpiece, a, b
    assert by_where["cuts[2].signals.file"].line == line_of_key("file", 3)  # frf, a, b, then c
