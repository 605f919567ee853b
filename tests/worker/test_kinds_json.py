"""Results go to the store as JSON: a non-finite number is refused with its field, never written as null."""

import json
import math

import pytest

from solver.spec.results import LobeResult, SpectralMap
from worker.kinds import dumps


def _result(value: float) -> LobeResult:
    smap = SpectralMap(spindle_speed_rpm=[1000.0, 2000.0], axial_depth_mm=[0.0, 1.0],
                       spectral_radius=[[0.5, 0.9], [0.7, value]])
    return LobeResult(method="sdm", boundary=[], lobes=[], spectral_map=smap, elapsed_s=0.1, warnings=[])


def test_a_finite_result_is_written_and_read_back():
    text = dumps(_result(1.5))
    assert LobeResult.model_validate_json(text).spectral_map.spectral_radius[1][1] == 1.5


@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan])
def test_a_non_finite_number_is_refused_with_its_field(value):
    with pytest.raises(ValueError, match=r"spectral_map\.spectral_radius\[1\]\[1\]"):
        dumps(_result(value))


def test_plain_data_refuses_nan_too():
    with pytest.raises(ValueError):
        dumps({"a": [1.0, math.nan]})
    assert json.loads(dumps({"a": [1.0, 2.0]})) == {"a": [1.0, 2.0]}
