"""The regime rule, defined once (torobo_sim/regime.py): high-w where w >= sqrt(w_H * w_L)."""

import math

import numpy as np
import pytest

from torobo_sim import regime


def test_threshold_is_the_midpoint_in_log_w():
    assert regime.threshold(1.0, 0.01) == pytest.approx(0.1)
    assert math.log(regime.threshold(2.0, 0.002)) == pytest.approx(0.5 * (math.log(2.0) + math.log(0.002)))


def test_is_high_at_and_around_the_threshold():
    w_star = regime.threshold(1.0, 0.01)
    assert regime.is_high(w_star, 1.0, 0.01) is True  # w* itself is high
    assert regime.is_high(np.nextafter(w_star, 0.0), 1.0, 0.01) is False
    w = np.array([1.0, 0.01, w_star, 0.5, 0.02])
    assert regime.is_high(w, 1.0, 0.01).tolist() == [True, False, True, True, False]
    assert regime.names(w, 1.0, 0.01).tolist() == ["high", "low", "high", "high", "low"]
    assert regime.name_of(0.01, 1.0, 0.01) == "low" and regime.name(True) == "high"


def test_names_have_colours_and_bounds_need_both_values():
    assert set(regime.RGB) == set(regime.HEX) == set(regime.NAMES) == {"high", "low"}
    for n in regime.NAMES:
        assert regime.HEX[n] == "#" + "".join(f"{c:02x}" for c in regime.RGB[n])
    assert regime.bounds({"w_high": 1, "w_low": 0.01, "temp": 3}) == (1.0, 0.01)
    with pytest.raises(ValueError, match="lacks w_high/w_low"):
        regime.bounds({"w_high": 1.0})
    with pytest.raises(ValueError, match="expected numbers"):
        regime.bounds({"w_high": "x", "w_low": 0.01})
