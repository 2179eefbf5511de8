"""Meta-prior regulator: empirical transition rates vs the sigmoid formulas, hysteresis."""

import numpy as np
import pytest

from torobo_sim.errors import UserError
from torobo_sim.pvrnn.regulator import (MetaPriorRegulator, RegulationParams, p_high_to_low, p_low_to_high,
                                        sigmoid)

# Fixtures: the study's published parameter sets (docs/calibration.md, task-file comments), not the calibrated ones.
TASK12 = RegulationParams(w_high=1.0, w_low=0.01, thr_low=0.0005, thr_high=0.040, temp=0.005, w_initial="high")
TASK3 = RegulationParams(w_high=1.0, w_low=0.001, thr_low=0.005, thr_high=0.040, temp=0.001, w_initial="high")


def _rate(params, start_high, e_r, n=20000, seed=0):
    reg = MetaPriorRegulator(params, seed=seed)
    flips = 0
    for _ in range(n):
        reg.high = start_high
        reg.update(e_r)
        flips += reg.high != start_high
    return flips / n


@pytest.mark.parametrize("params", [TASK12, TASK3])
def test_empirical_rates_match_sigmoids(params):
    for e_r in (params.thr_low - params.temp, params.thr_low, params.thr_high, params.thr_high + params.temp, 0.02):
        up = _rate(params, False, e_r)
        down = _rate(params, True, e_r)
        p_up = sigmoid((params.thr_low - e_r) / params.temp)
        p_down = sigmoid((params.thr_high - e_r) * -1 / params.temp)
        assert p_up == pytest.approx(p_low_to_high(e_r, params)) and p_down == pytest.approx(p_high_to_low(e_r, params))
        sd = 4.5 * np.sqrt(0.25 / 20000)
        assert abs(up - p_up) < sd and abs(down - p_down) < sd


def test_hysteresis():
    """Between the thresholds the current regime persists (both switch probabilities small)."""
    p = TASK12
    e_mid = 0.02
    assert p_low_to_high(e_mid, p) < 0.03 and p_high_to_low(e_mid, p) < 0.03
    for start in ("high", "low"):
        reg = MetaPriorRegulator(type(p)(**{**p.__dict__, "w_initial": start}), seed=1)
        ws = [reg.update(e_mid) for _ in range(20)]
        assert ws.count(ws[0]) >= 18 and ws[0] == (p.w_high if start == "high" else p.w_low)
    # high error drives to low w, then low error back to high w
    reg = MetaPriorRegulator(p, seed=2)
    assert reg.w == p.w_high
    for _ in range(10):
        reg.update(0.2)
    assert reg.w == p.w_low
    for _ in range(10):
        reg.update(0.0)
    assert reg.w == p.w_high


def test_seeded_and_policies():
    # At E_r = Thr_H, P(H -> L) = sigmoid(0) = 1/2: the step goes low iff the seed's first
    # uniform draw u < 1/2 (seed 5: u = 0.805, stays high; seed 2: u = 0.262, goes low).
    for seed in (5, 2):
        reg = MetaPriorRegulator(TASK12, seed=seed)
        u = np.random.default_rng(seed).random()
        expected = TASK12.w_low if u < 0.5 else TASK12.w_high
        assert reg.update(TASK12.thr_high) == expected and reg.p_switch == 0.5
        assert reg.regime == ("low" if expected == TASK12.w_low else "high")
    assert {MetaPriorRegulator(TASK12, seed=s).update(TASK12.thr_high) for s in (5, 2)} == {TASK12.w_high, TASK12.w_low}
    r1, r2 = MetaPriorRegulator(TASK12, seed=5), MetaPriorRegulator(TASK12, seed=5)
    e = np.random.default_rng(0).uniform(0, 0.08, 300)
    assert [r1.update(v) for v in e] == [r2.update(v) for v in e]
    hi, lo = MetaPriorRegulator(TASK12, "fixed-high"), MetaPriorRegulator(TASK12, "fixed-low")
    assert {hi.update(v) for v in e} == {1.0} and {lo.update(v) for v in e} == {0.01}
    with pytest.raises(UserError, match="policy"):
        MetaPriorRegulator(TASK12, "sometimes")


def test_graded_policy_is_a_smooth_continuum_in_log_w():
    import math

    from torobo_sim.pvrnn.regulator import graded_meta_prior
    from torobo_sim.regime import threshold

    p = TASK12
    mid = 0.5 * (p.thr_low + p.thr_high)
    assert math.isclose(graded_meta_prior(mid, p), math.sqrt(p.w_high * p.w_low))  # halfway in log w
    ws = [graded_meta_prior(e, p) for e in np.linspace(0.0, 0.06, 61)]
    assert all(a > b for a, b in zip(ws, ws[1:]))  # strictly decreasing with E_r
    assert math.isclose(ws[0], p.w_high, rel_tol=0.1) and math.isclose(ws[-1], p.w_low, rel_tol=0.05)
    reg = MetaPriorRegulator(p, policy="graded", seed=0)
    assert reg.w == p.w_high and reg.regime == "high"
    assert math.isclose(reg.update(mid + 0.01), graded_meta_prior(mid + 0.01, p))
    assert reg.regime == "low" and reg.w < threshold(p.w_high, p.w_low)
