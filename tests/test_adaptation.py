"""Online adaptation of the generative model (pvrnn/adapt.py, issue 24): gate "off" is the
study's run; the window's weight gradient on the fast path is autograd's; the guard's penalty
vanishes at the trained weights; the step is bounded; the regulated gate follows its rule; an
adapted checkpoint reloads to the same weights and reproduces the next steps."""

import copy
import json

import numpy as np
import pytest
import torch
from mcap.reader import make_reader

from torobo_sim import paths
from torobo_sim.cli import main
from torobo_sim.errors import UserError
from torobo_sim.fileio import sha256_file
from torobo_sim.logs import schema
from torobo_sim.logs.reader import decode_record, iter_topic, read_metadata
from torobo_sim.params import InferenceParams
from torobo_sim.pvrnn import adapt
from torobo_sim.pvrnn.checkpoint import adapted_path, card_path, load_model, save_adapted
from torobo_sim.pvrnn.fast_bptt import window_weight_gradient
from torobo_sim.pvrnn.inference import ErrorRegression

MODEL = paths.MODELS_DIR / "pfsm_seed0.pt"


def _er(window=30, precision="float64", backend="fast", steps=40, w=0.1, seed=3, **kw):
    model, _ = load_model(MODEL, dtype=torch.float64)
    params = InferenceParams(window=window, iterations=5, lr=0.03, precision=precision, **kw)
    er = ErrorRegression(model, params, seed=seed, backend=backend)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        er.step(rng.uniform(-0.5, 0.5, 4), w)
    return er, params, rng


@pytest.mark.parametrize("steps", [5, 40])  # a growing window (the true t = 0 in it), a sliding one
def test_the_fast_weight_gradient_is_autograds(steps):
    er, _, _ = _er(steps=steps)
    problem = er.fast_problem(0.1)[:6]
    F, g = window_weight_gradient(er.fast, *problem)
    F_ref, g_ref = adapt.reference_weight_gradient(er.model, *problem)
    assert F == pytest.approx(F_ref, rel=1e-12)
    assert set(g) == set(g_ref) == set(er.model.state_dict())
    for k in g_ref:
        assert g[k].shape == g_ref[k].shape
        np.testing.assert_allclose(g[k], g_ref[k], rtol=1e-9, atol=1e-12 * max(1.0, np.abs(g_ref[k]).max()), err_msg=k)
    assert any(np.abs(g_ref[k]).max() > 1e-3 for k in g_ref)  # not a trivially zero gradient


def test_the_float32_weight_gradient_agrees_within_float32():
    er, _, _ = _er(precision="float32")
    problem = er.fast_problem(0.1)[:6]
    _, g = window_weight_gradient(er.fast, *problem)
    _, g_ref = adapt.reference_weight_gradient(er.model, *problem)
    for k in g_ref:
        np.testing.assert_allclose(g[k], g_ref[k], rtol=1e-3, atol=1e-4 * max(1.0, np.abs(g_ref[k]).max()), err_msg=k)


def test_the_reference_backend_adapts_as_the_fast_path():
    fast, params, _ = _er(steps=12, adapt_gate="always")
    ref, _, _ = _er(steps=12, backend="reference", adapt_gate="always")
    a, b = adapt.OnlineAdaptation(fast, params, 0.1), adapt.OnlineAdaptation(ref, params, 0.1)
    ra, rb = a.step(fast, 0.1, True, 0.0), b.step(ref, 0.1, True, 0.0)
    assert ra["gate_open"] and rb["gate_open"]
    assert ra["weight_change"] == pytest.approx(rb["weight_change"], rel=1e-6)
    np.testing.assert_allclose(a.theta, b.theta, rtol=0, atol=1e-9)


def test_the_guards_penalty_is_zero_at_the_trained_weights():
    model, _ = load_model(MODEL, dtype=torch.float64)
    theta0, layout = adapt.flatten(model.state_dict())
    assert adapt.anchor_penalty(theta0, theta0, 3.0) == 0.0
    assert not adapt.anchor_gradient(theta0, theta0, 3.0).any()
    moved = theta0 + 0.01
    assert adapt.anchor_penalty(moved, theta0, 3.0) == pytest.approx(0.5 * 3.0 * 1e-4 * theta0.size)
    np.testing.assert_allclose(adapt.anchor_gradient(moved, theta0, 3.0), 0.03)
    back = adapt.unflatten(theta0, layout)
    assert all(torch.equal(back[k], v) for k, v in model.state_dict().items())


def test_the_step_is_bounded_and_the_gates_follow_their_rule():
    g = np.array([3.0, 4.0])
    np.testing.assert_allclose(adapt.bounded_step(g, 0.01, 1.0), [-0.03, -0.04])  # inside the bound: eta g
    d = adapt.bounded_step(g, 1.0, 0.5)
    assert np.linalg.norm(d) == pytest.approx(0.5) and d[0] < 0  # clipped to delta, along -g
    assert not adapt.bounded_step(np.zeros(3), 1.0, 0.5).any()
    c, opened = 0, []
    for low, e_r in [(True, 0.0), (True, 0.0), (False, 0.5), (False, 0.0), (True, 0.0)]:
        c = adapt.regulated_count(c, low, e_r, thr_high=0.2)
        opened.append(adapt.gate_open("regulated", c, persist=3))
    assert opened == [False, False, True, False, False]
    assert adapt.gate_open("always", 0, 3) and not adapt.gate_open("off", 10, 3)


def test_a_closed_gate_leaves_the_weights_alone():
    er, params, rng = _er(adapt_gate="regulated", adapt_persist=5)
    ad = adapt.OnlineAdaptation(er, params, thr_high=10.0)
    before = copy.deepcopy(er.model.state_dict())
    for _ in range(4):
        er.step(rng.uniform(-0.5, 0.5, 4), 1.0)
        rec = ad.step(er, 1.0, low_regime=True, e_r=0.0)
        assert not rec["gate_open"] and rec["weight_change"] == 0.0
    assert all(torch.equal(before[k], v) for k, v in er.model.state_dict().items())
    er.step(rng.uniform(-0.5, 0.5, 4), 1.0)
    rec = ad.step(er, 1.0, low_regime=True, e_r=0.0)  # the fifth step in a row: open
    assert rec["gate_open"] and 0 < rec["weight_change"] <= params.adapt_max_step + 1e-15
    assert rec["weight_drift"] == pytest.approx(rec["weight_change"])


def test_a_saved_adapted_checkpoint_reloads_and_reproduces_the_next_steps(tmp_path):
    er, params, rng = _er(adapt_gate="always", adapt_lr=0.05, adapt_max_step=0.05)
    ad = adapt.OnlineAdaptation(er, params, 0.1)
    for _ in range(10):
        er.step(rng.uniform(-0.5, 0.5, 4), 0.1)
        ad.step(er, 0.1, True, 0.0)
    assert ad.updates == 10 and np.linalg.norm(ad.theta - ad.theta0) > 1e-3
    path = save_adapted(tmp_path / "x.adapted.pt", adapt.model_with(er.model, ad.state_dict()), {"data": "pfsm"},
                        {"name": "x"})
    loaded, meta = load_model(path, dtype=torch.float64)
    assert meta["data"] == "pfsm" and json.loads(card_path(path).read_text())["name"] == "x"
    assert all(torch.equal(loaded.state_dict()[k], v) for k, v in er.model.state_dict().items())
    twin = copy.deepcopy(er)
    twin.load_weights(loaded.state_dict())
    for _ in range(5):  # the same window, the loaded weights: the same next steps, to the bit
        x = rng.uniform(-0.5, 0.5, 4)
        a, b = er.step(x, 0.1), twin.step(x, 0.1)
        np.testing.assert_array_equal(a.prediction, b.prediction)
        assert a.free_energy_after == b.free_energy_after


def _step_messages(path):
    with open(path, "rb") as f:
        return [(c.topic, m.data) for _s, c, m in make_reader(f).iter_messages()
                if c.topic in (schema.STEP_TOPIC, schema.STATES_TOPIC, schema.ADAPTATION_TOPIC)]


def test_gate_off_is_the_study_and_a_run_with_a_gate_leaves_its_adapted_model(tmp_path):
    from torobo_sim.runner.closed_loop import run_episode
    from torobo_sim.runner.episode import build_episode

    kw = dict(seed=0, steps=25, log_transforms=False)
    study = run_episode("task1", MODEL, out_path=tmp_path / "study.mcap", **kw).path
    off = run_episode("task1", MODEL, out_path=tmp_path / "off.mcap", overrides={
        "inference.adapt_gate": "off", "inference.adapt_lr": 0.5, "inference.adapt_persist": 1}, **kw).path
    assert _step_messages(study) == _step_messages(off)  # the study's step records, byte for byte
    assert schema.ADAPTATION_METADATA not in read_metadata(off)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["off.mcap", "study.mcap"]  # no checkpoint

    on = run_episode("task1", MODEL, out_path=tmp_path / "on.mcap", overrides={"inference.adapt_gate": "always"},
                     **kw).path
    recs = [m for _t, m in iter_topic(on, [schema.ADAPTATION_TOPIC])]
    assert [m.step for m in recs] == list(range(25)) and all(m.gate_open for m in recs)
    assert all(0 < m.weight_change <= 0.01 + 1e-12 for m in recs)
    summary = decode_record(read_metadata(on)[schema.ADAPTATION_METADATA])
    assert summary["updates"] == 25 and summary["params"]["gate"] == "always"
    assert set(summary["source_quality"]) == set(adapt.QUALITY_KEYS)
    ck = adapted_path(on)
    card = json.loads(card_path(ck).read_text())
    assert card["log_sha256"] == sha256_file(on) and card["source_model"] == "pfsm_seed0"
    assert card["source_model_sha256"] == sha256_file(MODEL) and card["gate"] == "always"
    ep = build_episode("task1", ck, seed=0, steps=5)  # run --model takes it
    assert ep.er.model.state_dict()["w_out.bias"].dtype == torch.float64
    assert ep.adaptation is None
    tuned = tmp_path / "tuned.pt"  # and train --init
    assert main(["train", "--data", "pfsm", "--seed", "0", "--init", str(ck), "--epochs", "1", "--out", str(tuned),
                 "--no-progress"]) == 0
    assert load_model(tuned)[1]["data"] == "pfsm"
    with pytest.raises(UserError, match="needs a model trained on 'task3'"):
        build_episode("task3", ck, seed=0, steps=5)


def test_the_session_thirds_are_of_the_interaction_steps():
    from torobo_sim.analysis.study_tables import session_thirds

    e = np.array([9.0, 9.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0])
    phase = np.array(["free", "free"] + ["interaction"] * 6)
    assert session_thirds(e, phase, structured=True) == (1.0, 3.0)
    assert session_thirds(e, phase, structured=False) == (9.0, 3.0)
    assert all(np.isnan(session_thirds(e[:2], phase[:2], structured=True)))


def test_the_forgetting_tolerance_and_the_learning_rate_rule_read_only_the_quality_record():
    from torobo_sim.motion.quality import forgetting_within
    from torobo_sim.runner.adaptation_calibration import model_verdict

    assert forgetting_within(-0.05, 0.05, [19, 21])
    assert not forgetting_within(-0.10, 0.0, [20])      # the fit fell by the whole tolerance
    assert not forgetting_within(0.0, 0.10, [20])       # the TV rose by the whole tolerance
    assert not forgetting_within(0.0, 0.0, [20, 23])    # one adapted period off the bar
    assert not forgetting_within(None, 0.0, [20]) and not forgetting_within(float("nan"), 0.0, [20])
    q = {"fit_fraction": 0.9, "mean_tv": 0.1, "period": 20}
    rec = {"source_quality": q, "adapted_quality": dict(q, fit_fraction=0.75), "weight_drift": 1.0, "updates": 5}
    v = model_verdict(rec)
    assert v["fit_change"] == pytest.approx(-0.15) and not v["within"]
    assert model_verdict(dict(rec, adapted_quality=dict(q, mean_tv=0.15)))["within"]


def test_the_constants_rule_tries_its_revisions_candidates_in_order():
    from torobo_sim.runner import adaptation_calibration as rule

    assert rule.candidates(1) == [(eta, 1.0) for eta in (0.3, 0.1, 0.03, 0.01, 0.003)]
    rev2 = rule.candidates(2)
    assert [lam for _eta, lam in rev2] == sorted(lam for _eta, lam in rev2)  # weakest anchor first
    assert all(eta * lam < 2 for eta, lam in rev2)  # the anchor's pull is stable at every candidate
    with pytest.raises(UserError, match="no revision 3"):
        rule.candidates(3)


def test_the_forgetting_table_on_hand_made_rows():
    """Each gate's row: how much it adapted (gate-open share, drift, means across models), the
    paired quality changes and the tolerance's verdict; regulated against always paired by run."""
    from torobo_sim.analysis.study_tables import adaptation_forgetting_lines

    def row(model, gate, updates, fit_after, period=20):
        q0 = {"fit_fraction": 0.9, "mean_tv": 0.1, "period": 20}
        rec = {"updates": updates, "steps": 100, "weight_drift": 0.01 * updates,
               "source_quality": q0, "adapted_quality": dict(q0, fit_fraction=fit_after, period=period)}
        return {"task": "novel_primitive", "model": model, "policy": "adaptive", "seed": 0, "gate": gate,
                "adaptation": rec}

    rows = [row(f"m{i}", "always", 100, 0.7 + 0.01 * i, period=20 + i) for i in range(4)]
    rows += [row(f"m{i}", "regulated", 40 + 10 * i, 0.88 - 0.01 * i) for i in range(4)]
    rows.append(dict(row("m0", "off", 0, 0.9), adaptation=None))  # the gate off: no record, no row
    lines = adaptation_forgetting_lines(rows)
    always, regulated, between = (next(line for line in lines if f"| {c} |" in line)
                                  for c in ("always − source", "regulated − source", "regulated − always"))
    cells = [c.strip() for c in always.split("|")[1:-1]]
    assert cells[2:4] == ["1", "1"] and cells[4].startswith("-0.185 [")  # every step open; fit 0.9 -> 0.715
    assert cells[6:8] == ["20, 21, 22, 23", "no"]  # period 23 is off the bar
    cells = [c.strip() for c in regulated.split("|")[1:-1]]
    assert cells[2:4] == ["0.55", "0.55"] and cells[4].startswith("-0.035 [") and cells[7] == "yes"
    assert [c.strip() for c in between.split("|")[1:-1]][4].startswith("0.15 [")
    assert len(lines) == 5
