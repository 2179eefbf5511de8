"""Batched ER and lockstep episodes: each problem / episode exactly as it is alone."""

import numpy as np
import pytest

from torobo_sim import paths
from torobo_sim.errors import UserError
from torobo_sim.motion.primitives import render_cycles, sample_pfsm
from torobo_sim.pvrnn.checkpoint import load_model
from torobo_sim.pvrnn.fast import FastWindow, optimise_batch
from torobo_sim.pvrnn.inference import BatchedErrorRegression, ErrorRegression
from torobo_sim.runner.closed_loop import run_episode, run_lockstep
from test_pvrnn_fast import make_er
from test_runner import _messages, assert_same_log  # a log's messages and records; two logs of one run

MODELS = [paths.MODELS_DIR / f"pfsm_seed{k}.pt" for k in range(3)]


def _problem(rng, T=40):
    st = (rng.normal(0, 0.5, 60), np.tanh(rng.normal(0, 0.5, 60)), rng.normal(0, 0.5, 30),
          np.tanh(rng.normal(0, 0.5, 30)))
    return [rng.normal(0, 0.4, (T, 12)), rng.normal(size=(T, 6)), rng.uniform(-0.8, 0.8, (T, 4)), st]


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("t0", [True, False])
def test_batched_kernel_equals_each_problem_alone(t0, dtype):
    """Three models, three windows, meta-priors and learning rates in one call."""
    models = [load_model(p)[0].double() for p in MODELS]
    rng = np.random.default_rng(5)
    probs = [_problem(rng) + [t0, (w, w)] for w in (1.0, 0.01, 0.3)]
    lrs = [0.03, 0.01, 0.05]
    batch = [FastWindow(m, 40, dtype) for m in models]
    alone = [FastWindow(m, 40, dtype) for m in models]
    a_batch = [p[0].copy() for p in probs]
    F = optimise_batch(batch, [(a, *p[1:]) for a, p in zip(a_batch, probs)], 7, lrs)
    for b, (fw, p) in enumerate(zip(alone, probs)):
        a = p[0].copy()
        F0, F1 = fw.optimise(a, *p[1:], 7, lrs[b])
        assert (F0, F1) == tuple(F[b])
        assert np.array_equal(a, a_batch[b]) and not np.array_equal(a, p[0])
        assert np.array_equal(fw.buf.xb, batch[b].buf.xb) and np.array_equal(fw.buf.rec0, batch[b].buf.rec0)


def test_a_batch_of_both_float64_exps_equals_each_problem_alone():
    """Windows with libm's exp and with the polynomial's (two kernel specialisations) in one
    batch: each problem gets its own exp's result, as alone."""
    m = load_model(MODELS[0])[0].double()
    rng = np.random.default_rng(6)
    probs = [_problem(rng) + [False, (1.0, 1.0)] for _ in range(2)]
    batch = [FastWindow(m, 40), FastWindow(m, 40, fast_exp=True)]
    a_batch = [p[0].copy() for p in probs]
    F = optimise_batch(batch, [(a, *p[1:]) for a, p in zip(a_batch, probs)], 5, [0.03, 0.03])
    for b, fast_exp in enumerate((False, True)):
        a = probs[b][0].copy()
        assert tuple(FastWindow(m, 40, fast_exp=fast_exp).optimise(a, *probs[b][1:], 5, 0.03)) == tuple(F[b])
        assert np.array_equal(a, a_batch[b])
    a = probs[1][0].copy()
    FastWindow(m, 40).optimise(a, *probs[1][1:], 5, 0.03)
    assert not np.array_equal(a, a_batch[1])  # the second really ran the polynomial exp


@pytest.mark.parametrize("precision", ["float64", "float32", "float64-fastexp"])
def test_batched_er_equals_each_er_alone(precision):
    obs = render_cycles(sample_pfsm(4, np.random.default_rng(2)))
    make = lambda: [make_er(load_model(p)[0], window=20, iterations=3, seed=k, precision=precision)  # noqa: E731
                    for k, p in enumerate(MODELS)]
    alone, batch = make(), BatchedErrorRegression(make())
    for t in range(30):  # the window fills and slides
        ws = [1.0, 0.01 if t % 5 else 1.0, 0.5]
        rb = batch.step([obs[t], obs[t + 1], obs[t]], ws)
        ra = [alone[0].step(obs[t], ws[0]), alone[1].step(obs[t + 1], ws[1]), alone[2].step(obs[t], ws[2])]
        for x, y in zip(ra, rb):
            for f in ("prediction", "recon_window", "kl", "d_l1", "d_l2"):
                assert np.array_equal(getattr(x, f), getattr(y, f))
            assert (x.recon_error_avg, x.recon_error_avg_pre, x.free_energy_before, x.free_energy_after) == \
                (y.recon_error_avg, y.recon_error_avg_pre, y.free_energy_before, y.free_energy_after)


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_lockstep_logs_equal_solo_logs(tmp_path, precision):
    """Two models, two seeds, two policies, through the first free block into an interaction."""
    runs = [(MODELS[0], 3, "adaptive"), (MODELS[1], 4, "fixed-low")]
    ov = None if precision == "float64" else {"inference.precision": precision}  # float64: the default path
    res = run_lockstep("task1", [m for m, _, _ in runs], [s for _, s, _ in runs],
                       [tmp_path / f"lock{b}.mcap" for b in range(2)], policy=[p for _, _, p in runs], steps=130,
                       overrides=ov)
    assert [r.steps for r in res] == [130, 130]
    for b, (m, seed, policy) in enumerate(runs):
        solo = run_episode("task1", m, policy=policy, seed=seed, steps=130, out_path=tmp_path / f"solo{b}.mcap",
                           overrides=ov)
        assert_same_log(tmp_path / f"lock{b}.mcap", solo.path, min_messages=131)
        assert res[b].switches == solo.switches
    assert _messages(tmp_path / "lock0.mcap")[0] != _messages(tmp_path / "lock1.mcap")[0]


def test_lockstep_bad_input_is_one_line(tmp_path):
    with pytest.raises(UserError, match="one of each"):
        run_lockstep("task1", MODELS[:2], [0], [tmp_path / "a.mcap", tmp_path / "b.mcap"], steps=5)
    with pytest.raises(UserError, match="same output"):
        run_lockstep("task1", MODELS[:2], [0, 1], [tmp_path / "a.mcap", tmp_path / "a.mcap"], steps=5)
    assert not list(tmp_path.iterdir())
