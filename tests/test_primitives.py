"""Primitives A-D, the PFSM and the less-constrained generator."""

import numpy as np
import pytest

from torobo_sim.errors import UserError
from torobo_sim.motion import primitives as pr


def test_primitives_are_cyclic_and_start_at_neutral():
    for name in pr.NAMES:
        c = pr.primitive_cycle(name)
        assert c.shape == (pr.PERIOD, 4)
        assert np.allclose(pr.primitive_at(name, 0.0), 0.0)
        assert np.allclose(pr.primitive_at(name, 1.0), 0.0, atol=1e-12)
        assert np.abs(c).max() <= 1.0


def test_primitives_differ_from_each_other():
    for name in pr.NAMES:
        assert pr.classify_cycle(pr.primitive_cycle(name)) == name


def test_unknown_primitive_is_a_user_error():
    with pytest.raises(UserError, match="unknown primitive 'E'"):
        pr.primitive_at("E", 0.5)


def test_pfsm_frequencies_match_transition_probabilities():
    rng = np.random.default_rng(7)
    labels = pr.sample_pfsm(40000, rng)
    counts = pr.count_transitions(labels)
    P = pr.transition_matrix()
    freq = counts / counts.sum(axis=1, keepdims=True)
    # binomial standard error at n >= ~8000 per row is < 0.006; allow 4 sigma
    assert np.abs(freq - P).max() < 0.025, (freq, P)


def test_forbidden_transitions_never_occur():
    x, labels = pr.generate_pfsm_dataset(n_sequences=10, n_cycles=200, seed=3)
    counts = pr.count_transitions(labels)
    assert len(pr.FORBIDDEN) > 0
    for a, b in pr.FORBIDDEN:
        assert counts[pr.NAMES.index(a), pr.NAMES.index(b)] == 0
    assert x.shape == (10, 4000, 4) and x.dtype == np.float32


def test_dataset_same_seed_same_data_other_seed_other_data():
    a, la = pr.generate_pfsm_dataset(3, 50, seed=11)
    b, lb = pr.generate_pfsm_dataset(3, 50, seed=11)
    c, _ = pr.generate_pfsm_dataset(3, 50, seed=12)
    assert np.array_equal(a, b) and np.array_equal(la, lb)
    assert not np.array_equal(a, c)


def test_less_constrained_is_deterministic_smooth_and_varied():
    x1, l1, p1 = pr.less_constrained_trajectory(1400, seed=5)
    x2, l2, p2 = pr.less_constrained_trajectory(1400, seed=5)
    x3, _, _ = pr.less_constrained_trajectory(1400, seed=6)
    assert np.array_equal(x1, x2) and np.array_equal(l1, l2)
    assert not np.allclose(x1, x3)
    assert np.abs(x1).max() <= 1.0
    # smooth: no jumps between steps larger than a fast primitive moves
    assert np.abs(np.diff(x1, axis=0)).max() < 0.5
    # timing varies: the phase rate is not constant
    rate = np.diff(p1)
    assert rate.max() / rate.min() > 1.3
    # transitions vary, including ones the PFSM forbids
    changes = {(a, b) for a, b in zip(l1[:-1], l1[1:]) if a != b}
    assert len(changes) >= 4 and changes & set(pr.FORBIDDEN)


def test_less_constrained_rejects_non_positive_length():
    with pytest.raises(UserError):
        pr.less_constrained_trajectory(0, seed=1)
