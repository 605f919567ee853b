"""Classification of recorded cuts: robust to idle time, entry/exit transients and DC drift; the
agreement table."""

from __future__ import annotations

import numpy as np
import pytest

from solver.identify.classify import agreement, classify_recording
from solver.identify.report import solve_identification
from solver.identify.synthetic import SyntheticCut, SyntheticTruth, make_campaign
from solver.model import ModalSet

MODES = ModalSet(2 * np.pi * np.array([2834.0]), np.array([0.03]), np.array([1e7]), np.eye(3)[:1])
K = np.array([796e6, 168e6, 0.0, 20e3, 15e3, 0.0])


def _campaign(cuts, **kw):
    return make_campaign(SyntheticTruth(modes=MODES, coefficients=K, cuts=tuple(cuts), frf_pairs=(("x", "x"),), **kw))


def test_stable_cut_with_large_drift_and_transients_is_stable():
    # 200 N/s drift over 0.3 s is larger than the cutting force itself: without the baseline
    # removal and the steady window its leakage alone would exceed the 10 % ratio
    data = _campaign([SyntheticCut("s", 17200, 1.5, 0.2)], drift_n_per_s=200.0, offset_n=50.0)
    rec = data.recordings["s"]
    cls = classify_recording(rec.channels, rec.sample_rate, 17200 / 60, 1)
    assert cls.label == "stable" and cls.ratio < 0.05


@pytest.mark.parametrize("amp, label", [(1.0, "stable"), (30.0, "chatter")])
def test_chatter_component_sets_label_and_frequency(amp, label):
    data = _campaign([SyntheticCut("c", 17200, 1.5, 0.2, label=label, chatter_frequency_hz=2790.0,
                                   chatter_amplitude_n=amp)])
    rec = data.recordings["c"]
    cls = classify_recording(rec.channels, rec.sample_rate, 17200 / 60, 1)
    assert cls.label == label
    if label == "chatter":
        # the spectrum resolves ~1/(40 rev / 287 Hz) = 7 Hz: the peak within two bins
        assert cls.chatter_freq == pytest.approx(2790.0, abs=15.0)


def test_agreement_table_and_report_rows():
    cuts = [SyntheticCut(f"s{i}", 17200, 1.0, f) for i, f in enumerate((0.1, 0.2))]
    cuts.append(SyntheticCut("c", 17800, 2.5, 0.2, label="chatter", chatter_frequency_hz=2790.0, chatter_amplitude_n=40.0))
    cuts.append(SyntheticCut("mislabelled", 17800, 2.5, 0.2, label="stable", chatter_frequency_hz=2790.0,
                             chatter_amplitude_n=40.0))
    rep = solve_identification(_campaign(cuts))
    by_id = {c.id: c for c in rep.cuts}
    assert by_id["c"].label == "chatter" and by_id["c"].chatter_frequency_hz == pytest.approx(2790.0, abs=15)
    assert by_id["mislabelled"].label == "chatter" and by_id["mislabelled"].recorded_label == "stable"
    assert rep.agreement.table["stable"] == {"stable": 2, "chatter": 1}
    assert rep.agreement.table["chatter"] == {"stable": 0, "chatter": 1}
    assert rep.agreement.rate == pytest.approx(0.75)
    # a cut that chatters is never used for the coefficients
    assert rep.cutting is not None and "mislabelled" not in rep.cutting.cuts_used


def test_agreement_counts_unknown_labels_apart():
    a = agreement(["stable", None, "chatter"], ["stable", "chatter", "stable"])
    assert a.labelled == 2 and a.agree == 1 and a.table["unknown"]["chatter"] == 1
