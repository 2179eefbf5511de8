"""Sensory precision (pvrnn/precision.py): the estimate tells a stuck joint from a real push,
the weighted E_r and the weighted ER objective are what they say (against autograd, in the
fast path too), the constants' rule does what docs/calibration.md says, and the study's default
is untouched (the estimate off, no channel; the golden run is tests/test_golden.py's)."""

import numpy as np
import pytest
import torch

from torobo_sim.errors import UserError
from torobo_sim.params import InferenceParams, RegulationParams, SensorParams
from torobo_sim.paths import MODELS_DIR
from torobo_sim.pvrnn import precision as P
from torobo_sim.pvrnn.checkpoint import load_model
from torobo_sim.pvrnn.fast import FastWindow
from torobo_sim.pvrnn.inference import ErrorRegression, reference_loss_and_grad, reference_window
from torobo_sim.pvrnn.model import PVRNN, init_weights

torch.set_num_threads(1)
SHIPPED = MODELS_DIR / "pfsm_seed0.pt"
KP = np.array([150.0, 60.0, 150.0, 60.0])      # the observed joints' stiffnesses (robot/controller.py)
HALF = np.array([0.9, 0.8, 0.9, 0.8])          # their half ranges (robot/joints.py)
SENSOR = SensorParams(precision_log=True, precision_sigma2=0.01, precision_delta0=0.02, precision_steps=10)


def _run(u, tau):
    """pi(t) (T, 4) of the estimator fed innovations ``u`` and feedback torques ``tau``."""
    est = P.PrecisionEstimator(SENSOR, KP, HALF)
    return np.array([est.update(u_t, np.zeros(4), t_t) for u_t, t_t in zip(u, tau)])


# --------------------------------------------------------------- the estimate on synthetic signals


def _synthetic(T=200, seed=0, stuck_at=50):
    """A free-generation stretch (small tracking innovations, small torques) in which joint 1's
    reading sticks at step ``stuck_at`` while the target keeps moving, and joint 2 is pushed by a person
    from step 100 (the arm really moves off its target, the motor feels it)."""
    rng = np.random.default_rng(seed)
    t = np.arange(T)
    target = 0.5 * np.sin(2 * np.pi * t[:, None] / 60.0 + np.arange(4))       # the network's prediction
    q = target + 0.003 * rng.standard_normal((T, 4))                          # where the arm is (tracking)
    push = np.where(t >= 100, 0.3 * np.minimum(1.0, (t - 100) / 10.0), 0.0)   # the push, normalised units
    q[:, 2] += push
    seen = q.copy()
    seen[stuck_at:, 1] = seen[stuck_at, 1]                                     # stuck reading
    dev = q - target                                                           # the torque feels the true deviation
    tau = -dev * KP * HALF + 0.2 * rng.standard_normal((T, 4))                 # tau_fb = -Kp h d, plus torque noise
    return seen - target, tau, dev


def test_a_stuck_joints_precision_falls_and_a_real_push_leaves_it_high():
    u, tau, _ = _synthetic()
    pi = _run(u, tau)
    assert pi[:50].min() > 0.95                                   # before anything happens: trusted
    assert np.median(pi[80:, 1]) < 0.2                            # stuck reading: its innovation has no torque
    assert pi[120:, 2].min() > 0.9                                # the push: innovation with matching torque
    assert pi[:, [0, 3]].min() > 0.95                             # the others untouched
    # without the torque evidence the same push would look like a fault: the cross-check is what saves it
    pi_blind = _run(u, np.zeros_like(tau))
    assert np.median(pi_blind[120:, 2]) < 0.5


def test_the_equations_and_their_limits():
    assert P.precision(0.0, 0.01) == 1.0 and P.precision(0.01, 0.01) == 0.5
    assert P.precision(0.1, 0.01) == pytest.approx(1 / 101) and P.precision(0.001, 0.01) == pytest.approx(1 / 1.01)
    assert P.explained_discount(0.0, 0.02) == 1.0 and P.explained_discount(0.02, 0.02) == 0.5
    v = P.unexplained_innovation(np.array([0.1]), np.array([0.2]), np.array([0.5]), 0.1)
    assert v[0] == pytest.approx(0.9 * 0.1 + 0.1 * 0.04 * 0.5)
    np.testing.assert_allclose(P.torque_implied_deviation([-6.0], [60.0], [0.8]), [0.125])  # a push to larger angles
    est = P.PrecisionEstimator(SENSOR, KP, HALF)
    np.testing.assert_array_equal(est.pi, np.ones(4))
    est.update(np.full(4, 0.5), np.zeros(4), np.zeros(4))
    assert (est.pi < 1).all()
    np.testing.assert_array_equal(est.reset(), np.ones(4))


def test_the_estimate_is_off_by_default_and_its_fields_are_checked():
    default = SensorParams()
    assert not default.precision_log and default.ideal
    assert not P.estimate_enabled(default, RegulationParams(w_high=1.0, w_low=0.01, thr_low=0.1, thr_high=0.2,
                                                            temp=0.01, w_initial="high"),
                                  InferenceParams(window=10, iterations=1, lr=0.01))
    assert not InferenceParams(window=10, iterations=1, lr=0.01).precision_weighted
    for bad in ({"precision_sigma2": 0.0}, {"precision_delta0": -1.0}, {"precision_steps": 0}, {"precision_log": 1}):
        with pytest.raises(UserError, match=next(iter(bad))):
            SensorParams.check(bad, "tasks/x.toml: ")


# --------------------------------------------------------------- the weighted E_r


def test_weighted_er_equals_the_unweighted_one_when_all_precisions_are_one():
    rng = np.random.default_rng(1)
    x, xb = rng.uniform(-1, 1, (100, 4)), rng.uniform(-1, 1, (100, 4))
    e_r = float(np.mean(((x - xb) ** 2).sum(1)))                   # E_r as ERResult.recon_error_avg is
    assert P.precision_weighted_error(x, xb, np.ones(4)) == pytest.approx(e_r, rel=1e-15)
    # all precisions equal to c: c E_r (precision is absolute, so an equally noisy set of joints counts less)
    assert P.precision_weighted_error(x, xb, np.full(4, 0.3)) == pytest.approx(0.3 * e_r, rel=1e-14)
    # one joint at 0: E_r of the other three
    pi = np.array([1.0, 0.0, 1.0, 1.0])
    assert P.precision_weighted_error(x, xb, pi) == pytest.approx(float(np.mean(((x - xb)[:, [0, 2, 3]] ** 2).sum(1))))


# --------------------------------------------------------------- the weighted ER objective


def _window(seed, T=40):
    rng = np.random.default_rng(seed)
    return (rng.normal(0, 0.5, (T, 12)), rng.normal(size=(T, 6)), rng.uniform(-0.8, 0.8, (T, 4)),
            [rng.normal(0, 0.5, 60), np.tanh(rng.normal(0, 0.5, 60)), rng.normal(0, 0.5, 30),
             np.tanh(rng.normal(0, 0.5, 30))])


PW = np.array([1.0, 0.05, 0.7, 0.3])
# Tolerances (as tests/test_pvrnn_fast.py's unweighted ones): float64 (libm's exp or the
# polynomial's) loss rel 1e-10, gradient rtol 1e-8 / atol 1e-10; float32 loss rel 1e-5, gradient
# 1e-4 of its largest magnitude and in norm.


@pytest.mark.parametrize("which", ["random", "shipped"])
def test_weighted_er_objective_agrees_with_autograd_in_the_fast_path(which):
    model = (init_weights(PVRNN(), 7) if which == "random" else load_model(SHIPPED)[0]).double()
    fast, fast32 = FastWindow(model, 40), FastWindow(model, 40, np.float32)
    fastexp = FastWindow(model, 40, fast_exp=True)  # precision = "float64-fastexp": float64's tolerances
    a, eps, x, st = _window(4)
    for t0 in (True, False):
        for w in ((1.0, 1.0), (0.01, 0.3)):
            F2, g2 = reference_loss_and_grad(model, a, eps, x, st, t0, w, PW)
            for f64 in (fast, fastexp):
                F1, g1 = f64.loss_and_grad(a, eps, x, st, t0, w, PW)
                assert F1 == pytest.approx(F2, rel=1e-10, abs=1e-10)
                np.testing.assert_allclose(g1, g2, rtol=1e-8, atol=1e-10)
            F3, g3 = fast32.loss_and_grad(a, eps, x, st, t0, w, PW)
            assert abs(F3 / F2 - 1) <= 1e-5
            assert np.abs(g3 - g2).max() <= 1e-4 * np.abs(g2).max()
            assert np.linalg.norm(g3 - g2) <= 1e-4 * np.linalg.norm(g2)
            # the weighting really acts: the study's F differs, and F_pi = F + sum_i (pi_i - 1) sum_t e_ti^2
            F0, g0 = reference_loss_and_grad(model, a, eps, x, st, t0, w)
            with torch.no_grad():
                _, out = reference_window(model, torch.as_tensor(a), torch.as_tensor(eps), torch.as_tensor(x), st, t0, w)
            e2 = ((x - out["x_bar"][0].numpy()) ** 2).sum(0)
            assert F2 == pytest.approx(F0 + float((PW - 1) @ e2), rel=1e-12)
            assert np.abs(g2 - g0).max() > 1e-3


def test_weights_of_one_are_the_studys_er_to_the_bit():
    model = load_model(SHIPPED)[0].double()
    a, eps, x, st = _window(5)
    for dtype in (np.float64, np.float32):
        f = FastWindow(model, 40, dtype)
        F_none, g_none = f.loss_and_grad(a, eps, x, st, False, (1.0, 1.0))
        F_one, g_one = f.loss_and_grad(a, eps, x, st, False, (1.0, 1.0), np.ones(4))
        assert F_none == F_one and np.array_equal(g_none, g_one)
        a1, a2 = a.copy(), a.copy()
        assert f.optimise(a1, eps, x, st, False, (1.0, 1.0), 5, 0.03) == f.optimise(a2, eps, x, st, False, (1.0, 1.0),
                                                                                   5, 0.03, pw=np.ones(4))
        assert np.array_equal(a1, a2)


@pytest.mark.parametrize("backend", ["fast", "reference"])
def test_weighted_er_steps_agree_between_the_paths_and_down_weight_a_joint(backend):
    """ER on a window whose joint 1 is stuck: weighted, its reconstruction follows the stuck reading less."""
    from torobo_sim.motion.primitives import render_cycles

    model, _ = load_model(SHIPPED)
    x = render_cycles(["A", "B"])[:12].copy()
    x[:, 1] = x[0, 1]
    params = InferenceParams(window=12, iterations=6, lr=0.03)
    ers = {k: ErrorRegression(model, params, seed=3, backend=b) for k, b in (("plain", backend), ("fast", "fast"),
                                                                              ("ref", "reference"))}
    for k in ("fast", "ref"):
        ers[k].set_joint_weights([1.0, 0.01, 1.0, 1.0])
    for t in range(12):
        res = {k: er.step(x[t], 1.0) for k, er in ers.items()}
    np.testing.assert_allclose(res["fast"].recon_window, res["ref"].recon_window, atol=1e-6)
    err = {k: float(np.mean((r.recon_window[:, 1] - x[:, 1]) ** 2)) for k, r in res.items()}
    assert err["fast"] > err["plain"]


# --------------------------------------------------------------- the constants' rule


def test_the_calibration_candidates_on_synthetic_runs():
    u, tau, ideal_u = _synthetic(T=300, seed=2, stuck_at=10)                   # ideal: the readings are the arm's
    d = P.torque_implied_deviation(tau, KP, HALF)
    free = np.arange(300) < 100
    ideal = [{"u": ideal_u, "d": d, "free": free}]
    fault = [{"u": u, "d": d, "free": free}]
    rec = P.calibration_candidates(ideal, fault, fault_joint=1)
    assert rec["precision_steps"] == P.CALIBRATION_STEPS_NV
    assert rec["precision_delta0"] == pytest.approx(np.quantile(np.abs(d[free]), 0.95))
    assert [c["pi_min"] for c in rec["candidates"]] == list(P.CALIBRATION_PI_MIN)
    v = P.estimate_series(ideal_u, d, rec["precision_delta0"], rec["precision_steps"])
    for c in rec["candidates"]:                                    # pi >= pi_min on 99 % of ideal joint-steps
        assert np.mean(P.precision(v, c["sigma2"]) >= c["pi_min"] - 1e-12) >= 0.99
        assert c["screened"]                                       # the stuck joint's median pi falls below 1/2
    assert P.precision(rec["v_quantile_ideal"], rec["candidates"][0]["sigma2"]) == pytest.approx(0.9)
    # a fault the estimate cannot see (no innovation): every candidate screened out
    blind = P.calibration_candidates(ideal, [{"u": ideal_u, "d": d, "free": free}], fault_joint=1)
    assert not any(c["screened"] for c in blind["candidates"])


def test_the_acceptance_test_in_low_w_shares():
    shares = lambda f, i: {"free": f, "interaction": i}  # noqa: E731
    study = [shares(0.15, 0.50), shares(0.17, 0.52)]
    ok = P.calibration_accepts(study, [shares(0.16, 0.49), shares(0.18, 0.51)], [shares(0.19, 0.6), shares(0.21, 0.6)])
    assert ok["accepted"] and ok["specificity_diff"] == pytest.approx(0.03)
    # the first design on seed 100: the stuck elbow kept free generation at low w
    bad = P.calibration_accepts(study, [shares(0.16, 0.49)] * 2, [shares(0.99, 1.0)] * 2)
    assert not bad["accepted"] and not bad["specificity_ok"] and bad["sensitivity_ok"]
    # specific but no longer sensitive: the ideal interaction share fell 10 pp
    dull = P.calibration_accepts(study, [shares(0.16, 0.41)] * 2, [shares(0.16, 0.4)] * 2)
    assert not dull["accepted"] and dull["specificity_ok"] and not dull["sensitivity_ok"]
    with pytest.raises(ValueError):
        P.calibration_accepts(study, study[:1], study)
    low = np.array([True, False, True, True, False])
    assert P.low_w_shares(low, np.array([True, True, False, False, False])) == {"free": 0.5, "interaction": 2 / 3}


# --------------------------------------------------------------- the signal the regulator reads


def test_the_online_weighted_error_equals_the_regulators_when_all_precisions_are_one():
    from torobo_sim.pvrnn.regulator import ErrorSignal

    rng = np.random.default_rng(3)
    ours, theirs = P.WeightedErrorSignal("online", window=5), ErrorSignal("online", window=5)
    for _ in range(9):                                             # past the window: both drop the oldest
        x, xb = rng.normal(size=(5, 4)), rng.normal(size=(5, 4))
        read, e_t = ours.read(x, xb, np.ones(4))
        assert e_t == pytest.approx(float(((x[-1] - xb[-1]) ** 2).sum()), rel=1e-15)
        assert read == pytest.approx(theirs.read(0.0, e_t), rel=1e-14)
    refit = P.WeightedErrorSignal("refit", window=5)
    assert refit.read(x, xb, np.full(4, 0.5))[0] == pytest.approx(0.5 * float(np.mean(((x - xb) ** 2).sum(1))))


def _stuck_stream(T=120, seed=0):
    """A synthetic stuck elbow as the regulator meets it: from step 0, joint 1's reading is
    frozen while the network keeps predicting its oscillation (innovation 0.45 with alternating
    sign, no torque: the arm tracks its target) and ER does not fit it (newest-step error 0.2);
    the other joints track (innovation and error about 1e-3)."""
    rng = np.random.default_rng(seed)
    u = 1e-3 * rng.standard_normal((T, 4))
    u[:, 1] = 0.45 * np.where(np.arange(T) % 2 == 0, 1.0, -1.0)
    e2 = 1e-6 + 1e-6 * rng.random((T, 4))
    e2[:, 1] = 0.2
    return u, e2


def test_a_stuck_elbows_weight_leaves_the_online_signal_as_soon_as_the_estimate_falls():
    """Revision 2 (docs/method.md, section 8): with pi judged now and the square law, the
    stuck joint's past errors leave the online E_r^pi as soon as its precision falls, and the
    signal drops below Task 1's Thr_L within 2 N_v steps; the first design (hyperbolic pi with
    its constant 0.036, each step's error weighted by its own step's pi) kept it above Thr_L
    throughout, so the regulator could not return to high w."""
    from torobo_sim.env.task import load_task

    thr_low = load_task("task1").regulation.thr_low
    u, e2 = _stuck_stream()
    sensor = SensorParams(precision_log=True, precision_sigma2=0.012, precision_delta0=0.02, precision_steps=10)
    est, sig = P.PrecisionEstimator(sensor, KP, HALF), P.WeightedErrorSignal("online", window=100)
    first, first_pi = [], []                                       # the first design, for comparison
    reads = []
    for t in range(len(u)):
        pi = est.pi
        x = np.zeros((1, 4))
        reads.append(sig.read(np.sqrt(e2[t])[None], x, pi)[0])
        v = est.v
        first_pi.append(0.036 / (0.036 + v))
        first.append(np.mean([e @ p for e, p in zip(e2[:t + 1], first_pi)]))
        est.update(u[t], np.zeros(4), np.zeros(4))
    reads, first = np.array(reads), np.array(first)
    assert reads[0] == pytest.approx(e2[0].sum())                  # step 0: nothing known, every joint in full
    assert (reads[2 * sensor.precision_steps:] < thr_low).all()
    assert (first > 4 * thr_low).all()
    assert est.pi[1] < 0.01 and np.delete(est.pi, 1).min() > 0.99


# --------------------------------------------------------------- the closed loop


def test_a_short_run_logs_the_estimate_only_when_on(tmp_path):
    """40 steps of Task 1 with the left elbow's reading stuck: the channel is there with the
    estimate on (the stuck joint's precision the lowest), absent by default."""
    from torobo_sim.logs.reader import iter_topic, read_run
    from torobo_sim.logs.schema import PRECISION_TOPIC
    from torobo_sim.runner.closed_loop import run_episode

    model = MODELS_DIR / "pfsm_seed0.pt"
    on = run_episode("task1", model, seed=100, steps=40, out_path=tmp_path / "on.mcap", log_transforms=False,
                     overrides={"sensor.precision_log": True, "sensor.stuck_joint": 1}).path
    off = run_episode("task1", model, seed=100, steps=5, out_path=tmp_path / "off.mcap", log_transforms=False).path
    msgs = [m for _, m in iter_topic(on, [PRECISION_TOPIC])]
    assert [m.step for m in msgs] == list(range(40))
    pi = np.array([list(m.precision) for m in msgs])
    np.testing.assert_array_equal(pi[0], np.ones(4))
    assert pi[-1].argmin() == 1 and pi[-1, 1] < 0.5 and np.delete(pi[-1], 1).min() > 0.9
    assert [m for _, m in iter_topic(off, [PRECISION_TOPIC])] == []
    # observing only: the regulator read the study's E_r
    s = read_run(on, states=False).steps
    assert np.isfinite(s["regulator_input"]).all()
    # read back as columns, and summarised over free generation (Task 1's first 100 steps are free)
    from torobo_sim.analysis.inputs import load_runs
    from torobo_sim.analysis.precision import precision_summaries
    from torobo_sim.logs.reader import read_precision

    cols = read_precision(on)
    np.testing.assert_array_equal(cols["precision"], pi)
    assert cols["step"].tolist() == list(range(40)) and read_precision(off) is None
    (summary,) = precision_summaries(load_runs([on], states=False))["task1"]["adaptive"].values()
    thr_low = read_run(on, states=False).run["regulation"]["thr_low"]
    assert summary["n_free"] == 40 and summary["joints"][1] == "left_arm/joint_4"
    np.testing.assert_allclose(summary["pi_free"], pi.mean(axis=0))
    assert summary["pi_interaction"] is None                          # 40 steps: no interaction yet
    v = cols["unexplained"]
    assert summary["innovation_over_thr_low"] == pytest.approx(np.median(v.sum(axis=1)) / thr_low)
    assert summary["weighted_innovation_over_thr_low"] == pytest.approx(np.median((pi * v).sum(axis=1)) / thr_low)
    assert summary["weighted_innovation_over_thr_low"] < summary["innovation_over_thr_low"]  # the stuck elbow's share
    assert precision_summaries(load_runs([off], states=False)) == {}


def test_the_estimates_summary_splits_free_generation_from_interaction(monkeypatch):
    """pi is averaged per phase: free generation (S and S_pi too) and, apart, interaction."""
    from types import SimpleNamespace

    from torobo_sim.analysis import precision as AP

    phase = np.array(["free"] * 4 + ["interaction"] * 3 + ["free"] * 2)
    pi = np.ones((9, 4)); pi[:, 1] = [0.1, 0.1, 0.1, 0.1, 0.5, 0.6, 0.7, 0.1, 0.1]
    v = np.full((9, 4), 0.002)
    est = {"step": np.arange(9), "precision": pi, "unexplained": v}
    monkeypatch.setattr(AP, "read_precision", lambda path: est)

    class Meta(dict):  # a run's metadata: its fields by key, its task's regulation as an attribute
        regulation = {"thr_low": 0.004}

    run = SimpleNamespace(path="x.mcap", log=SimpleNamespace(steps={"step": np.arange(9), "phase": phase}),
                          meta=Meta(observed_joints=["a", "b", "c", "d"]))
    s = AP.run_summary(run)
    assert s["n_free"] == 6 and s["pi_free"] == pytest.approx([1.0, 0.1, 1.0, 1.0])
    assert s["pi_interaction"] == pytest.approx([1.0, 0.6, 1.0, 1.0])
    assert s["innovation_over_thr_low"] == pytest.approx(2.0)            # 4 x 0.002 / 0.004
    assert s["weighted_innovation_over_thr_low"] == pytest.approx(1.55)  # (3 + 0.1) x 0.002 / 0.004
    m = AP.model_summary([s, {**s, "pi_interaction": None}])
    assert m["pi_interaction"] == pytest.approx([1.0, 0.6, 1.0, 1.0])     # over the run that has it


# --------------------------------------------------------------- the grid's table


def _result(shares: dict, origin=None) -> dict:
    """A ``pipeline.analyze`` result's ``runs`` tree: model -> (free, interaction, torque), and
    ``origin`` (model -> ``low_w_free_origin``) where given."""
    return {"runs": {"task1": {"adaptive": {m: {"low_w_fraction": {"free": f, "interaction": i},
                                                "all": {"excess_torque": tq},
                                                **({"low_w_free_origin": origin[m]} if origin else {})}
                                            for m, (f, i, tq) in shares.items()}}}}


def test_the_fault_grids_table_on_tiny_synthetic_results():
    from types import SimpleNamespace
    from pathlib import Path

    from torobo_sim.analysis.study_tables import TABLES, precision_grid

    models = ("m0", "m1", "m2", "m3")
    ideal = {m: (0.10 + 0.01 * k, 0.5, 10.0 + k) for k, m in enumerate(models)}
    results = {
        "ideal__study": _result(ideal), "ideal__precision": _result(ideal),
        "stuck_0__study": _result({m: (0.96, 0.9, 12.0 + k) for k, m in enumerate(models)}),
        "stuck_0__precision": _result({m: (0.12 + 0.01 * k, 0.6, 11.0 + k) for k, m in enumerate(models)}),
        "noise_005__study": _result({m: (0.9, 0.9, 10.0 + k) for k, m in enumerate(models)}),
        "noise_005__precision": _result({m: (0.40, 0.7, 10.5 + k + 0.1 * (k % 2)) for k, m in enumerate(models)}),
    }
    labels = {c: {"label": ("left elbow stuck (from 0, all steps)" if c.startswith("stuck") else c.split("__")[0]) + ", rule"}
              for c in results}
    study = SimpleNamespace(name="precision_faults", path=Path("studies/precision_faults.toml"),
                            table={"conditions": labels})
    grid = precision_grid(results)
    assert grid[("task1", "stuck_0", "precision")]["m2"] == {"free": pytest.approx(0.14), "interaction": 0.6,
                                                               "torque": 13.0, "origin": None}
    md = TABLES["precision_faults"](results, study)
    rows = {tuple(c.strip() for c in line.split("|")[1:3]): line for line in md.splitlines() if line.startswith("| ")}
    stuck = rows[("left elbow stuck (from 0, all steps)", "precision")]   # a comma of its own kept
    assert "13.5 [" in stuck                                         # free share 12-15 %: mean 13.5
    assert "+2.0 [+2.0, +2.0] yes" in stuck                          # 2 pp above ideal in every model: within 5
    assert "-1.00 [-1.00, -1.00] not higher" in stuck                # 1 N·m below the study's rule in every model
    noise = rows[("noise_005", "precision")]
    assert " NO " in noise and "higher" in noise and "not higher" not in noise  # 26-29 pp off; torque above in every model
    fails = next(line for line in md.splitlines() if line.startswith("Faults where"))
    assert fails.endswith(": noise_005 (task1).")                    # the failing fault named plainly
    assert rows[("ideal", "precision")].count("|") == 8              # no check against itself
    assert "Why, from the estimate" not in md                        # no run logged the estimate
    assert "Where the free-generation low-w time" not in md          # no split of it in these results

    def origin(carried, entered, starts):
        return {m: {"carried": carried + 0.01 * k, "entered": entered, "segments": 10, "low_starts": starts + k,
                    "carry_steps": None if starts + k == 0 else 40.0} for k, m in enumerate(models)}
    results["stuck_0__precision"]["runs"] = _result(
        {m: (0.12 + 0.01 * k, 0.6, 11.0 + k) for k, m in enumerate(models)}, origin(0.11, 0.01, 3))["runs"]
    results["ideal__precision"]["runs"] = _result(ideal, origin(0.09, 0.01, 0))["runs"]
    md = TABLES["precision_faults"](results, study)
    split = md[md.index("Where the free-generation low-w time"):].splitlines()
    assert ("| left elbow stuck (from 0, all steps) | precision | 12.5 [10.4, 14.6] | 1.0 [1.0, 1.0] | "
            "4.5 [2.4, 6.6] of 10.0 | 40.0 [40.0, 40.0] |") in split   # carried 11-14 % (+1 entered: the free share), 3-6 low starts
    ideal_row = next(line for line in split if line.startswith("| ideal | precision"))
    assert ideal_row.endswith("| 1.5 [-0.6, 3.6] of 10.0 | 40.0 [40.0, 40.0] |")  # m0 never opens low: no steps
    assert not any(line.startswith("| noise_005") for line in split)  # no split in its results: no row

    def estimate(pi1, s, s_pi):
        return {"task1": {"adaptive": {m: {"joints": ["a", "b", "c", "d"], "pi_free": [1.0, pi1 + 0.02 * k, 1.0, 0.9],
                                           "pi_interaction": None if k == 3 else [1.0, 0.5 + 0.1 * k, 1.0, 1.0],
                                           "innovation_over_thr_low": s + k, "weighted_innovation_over_thr_low": s_pi,
                                           "n_free": 100} for k, m in enumerate(models)}}}
    results["stuck_0__precision"]["precision"] = estimate(0.03, 20.0, 1.5)
    results["ideal__precision"]["precision"] = estimate(0.97, 0.5, 0.5)
    results["stuck_0__study"]["precision"] = estimate(0.5, 9.0, 9.0)   # the study's rule: not in this section
    md = TABLES["precision_faults"](results, study)
    why = md[md.index("Why, from the estimate"):].splitlines()
    assert ("| sensors | pi, a (free / interaction) | pi, b (free / interaction) | pi, c (free / interaction) "
            "| pi, d (free / interaction) | sum v / Thr_L | sum pi v / Thr_L |") in why
    # pi 0.97 + 0.03 on average in free generation; in interaction 0.5-0.7 over the three models that have it
    assert "| ideal | 1.00 / 1.00 | 1.00 / 0.60 | 1.00 / 1.00 | 0.90 / 1.00 | 2.00 | 0.50 |" in why
    assert "| left elbow stuck (from 0, all steps) | 1.00 / 1.00 | 0.06 / 0.60 | 1.00 / 1.00 | 0.90 / 1.00 | 21.50 | 1.50 |" in why
    assert not any(line.startswith("| noise_005") for line in why)  # no estimate in its logs: no row
    from torobo_sim.analysis.report import precision_table

    rows = precision_table(results["stuck_0__precision"]["precision"])   # report.md's table, per model
    assert rows[2].startswith("| task | policy | model | pi, a (free / interaction) | pi, b (free / interaction) |")
    assert rows[-2] == "| task1 | adaptive | m2 | 1.00 / 1.00 | 0.07 / 0.70 | 1.00 / 1.00 | 0.90 / 1.00 | 22.00 | 1.50 |"
    assert rows[-1] == "| task1 | adaptive | m3 | 1.00 / n/a | 0.09 / n/a | 1.00 / n/a | 0.90 / n/a | 23.00 | 1.50 |"


def test_the_grids_sensitivity_section_counts_the_effects_and_the_between_check():
    from types import SimpleNamespace
    from pathlib import Path

    from torobo_sim.analysis.metrics import EXPECTED_SIGN, METRICS
    from torobo_sim.analysis.study_tables import TABLES

    def diff(sign):  # a paired difference whose CI excludes zero with this sign
        return {"mean": sign * 1.0, "ci_low": sign * 1.0 - 0.5, "ci_high": sign * 1.0 + 0.5}

    def result(kl_sign):
        res = _result({m: (0.1, 0.5, 10.0) for m in ("m0", "m1")})
        res["regime_effects"] = {"task1": {"adaptive": {m: {"diff_high_minus_low": diff(
            EXPECTED_SIGN[m] * (kl_sign if m.startswith("kl") else 1))} for m in METRICS}}}
        res["policy_comparison"] = {"task1": {
            "adaptive_vs_fixed-high": {m: {"diff_adaptive_minus_other": diff(+1)} for m in METRICS},
            "adaptive_vs_fixed-low": {m: {"diff_adaptive_minus_other": diff(-1 if m != "pred_error" else +1)}
                                      for m in METRICS}}}
        return res

    results = {"ideal__study": result(+1), "ideal__precision": result(-1)}
    study = SimpleNamespace(name="precision_faults", path=Path("studies/precision_faults.toml"),
                            table={"conditions": {c: {"label": "ideal, r"} for c in results}})
    md = TABLES["precision_faults"](results, study)
    row = next(line for line in md.splitlines() if line.startswith("| higher KL"))
    assert row.split("|")[2:4] == [" holds ", " reversed "]
    assert (f"| adaptive between the fixed policies (metrics) | {len(METRICS) - 1} of {len(METRICS)} "
            "(not: pred_error: outside) |") in md                  # the one outside named
    assert "study rule 5 of 5; precision rule 4 of 5" in md   # task1 only: the 5 effects of REPRODUCTION.md


def test_the_precision_aware_rule_in_lockstep_equals_it_alone(tmp_path):
    """The batched ER call carries each episode's joint weights: two lockstep episodes under the
    precision-aware rule (one with a stuck elbow) write the logs they write alone, the
    /torobo/precision channel included."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from test_runner import assert_same_log

    from torobo_sim.logs.reader import iter_topic
    from torobo_sim.logs.schema import PRECISION_TOPIC
    from torobo_sim.runner.closed_loop import run_episode, run_lockstep

    ov = {"regulation.precision_weighted": True, "inference.precision_weighted": True, "sensor.stuck_joint": 1}
    models = [MODELS_DIR / "pfsm_seed0.pt", MODELS_DIR / "pfsm_seed1.pt"]
    run_lockstep("task1", models, [3, 4], [tmp_path / f"lock{b}.mcap" for b in range(2)], steps=60, overrides=ov)
    for b, (m, seed) in enumerate(zip(models, (3, 4))):
        solo = run_episode("task1", m, seed=seed, steps=60, out_path=tmp_path / f"solo{b}.mcap", overrides=ov).path
        assert_same_log(tmp_path / f"lock{b}.mcap", solo, min_messages=61)
        pa, pb = ([m.SerializeToString() for _, m in iter_topic(p, [PRECISION_TOPIC])]
                  for p in (tmp_path / f"lock{b}.mcap", solo))
        assert len(pa) == 60 and pa == pb
