"""Learned regulation policies: the objectives, the trend term, policy files, the CMA-ES
search (resumable, deterministic) and ``learn-policy`` end to end on a tiny budget."""

import json
import math

import numpy as np
import pytest

from torobo_sim import paths
from torobo_sim.analysis import objectives as obj
from torobo_sim.errors import UserError
from torobo_sim.motion import primitives as P
from torobo_sim.policies import POLICY_FILE_FORMAT, PROVENANCE_FIELDS, resolve_policy
from torobo_sim.pvrnn.regulator import MetaPriorRegulator, RegulationParams, trend_signal
from torobo_sim.runner import learn_policy as lp

MODEL = paths.MODELS_DIR / "pfsm_seed0.pt"
W_H, W_L = 1.0, 0.01


def _steps(x_free: np.ndarray, n_inter: int = 20, w=W_H) -> dict:
    """A log-like dict: one free segment executing ``x_free`` (normalised), then interaction."""
    n = len(x_free) + n_inter
    x = np.concatenate([x_free, np.zeros((n_inter, 4))])
    return {"phase": np.array(["free"] * len(x_free) + ["interaction"] * n_inter),
            "w": np.full(n, w), "x_obs": x, "excess_torque": np.r_[np.zeros(len(x_free)), np.full(n_inter, 2.0)]}


def test_autonomy_of_pfsm_motion_is_near_zero_and_of_a_still_arm_is_not():
    x = P.render_cycles(P.sample_pfsm(12, np.random.default_rng(3)))
    good = obj.autonomy(_steps(x), W_H, W_L)
    still = obj.autonomy(_steps(np.zeros_like(x) + 0.3), W_H, W_L)
    assert good["fit"] == 1.0 and good["period"] == P.PERIOD
    assert good["loss"] < still["loss"]
    assert still["fit"] < 0.5
    assert good["free_high_share"] == 1.0
    assert obj.conflict(_steps(x)) == pytest.approx(2.0)


def test_autonomy_without_a_long_enough_free_segment_is_none():
    a = obj.autonomy(_steps(np.zeros((obj.MIN_SEGMENT - 1, 4))), W_H, W_L)
    assert a["loss"] is None and a["n_segments"] == 0


def test_free_segments():
    assert obj.free_segments(["free", "free", "interaction", "free"]) == [(0, 2), (3, 4)]


def test_trend_term_zero_is_the_study_rule_and_a_rising_error_switches_earlier():
    base = dict(w_high=W_H, w_low=W_L, thr_low=0.01, thr_high=0.1, temp=0.001, w_initial="high")
    rising = np.linspace(0.0, 0.2, 200)
    def first_low(params):
        r = MetaPriorRegulator(RegulationParams(**params), seed=1)
        return next(t for t, e in enumerate(rising) if r.update(float(e)) == W_L)
    assert first_low({**base, "slope_gain": 0.0}) > first_low({**base, "slope_gain": 5.0})
    assert trend_signal(0.2, 0.1, RegulationParams(**base, slope_gain=2.0)) == pytest.approx(0.4)
    with pytest.raises(UserError, match="slope_gain"):
        RegulationParams(**base, slope_gain=math.nan)


def _policy_file(tmp_path, **changes):
    doc = {"format": POLICY_FILE_FORMAT, "regulation": {"thr_high": 0.2, "thr_low": 0.004, "temp": 0.002,
                                                         "slope_gain": 1.0},
           "provenance": {k: 0 for k in PROVENANCE_FIELDS}}
    doc.update(changes)
    f = tmp_path / "p.json"
    f.write_text(json.dumps(doc))
    return f


def test_policy_file_is_read_and_checked(tmp_path):
    spec = resolve_policy(f"learned:{_policy_file(tmp_path)}")
    assert spec.rule == "adaptive" and spec.name == "learned:p" and spec.regulation["slope_gain"] == 1.0
    assert len(spec.file_sha256) == 64
    for changes, word in (({"format": "x"}, "format"), ({"regulation": {"w_high": 3}}, "w_high"),
                          ({"provenance": {}}, "provenance.task")):
        with pytest.raises(UserError, match=word):
            resolve_policy(f"learned:{_policy_file(tmp_path, **changes)}")
    with pytest.raises(UserError, match="no such policy file"):
        resolve_policy(f"learned:{tmp_path / 'none.json'}")
    with pytest.raises(UserError, match="unknown policy"):
        resolve_policy("learnt")


def test_run_with_a_policy_file_logs_its_hash(tmp_path):
    from torobo_sim.cli import main
    from torobo_sim.logs.reader import read_run

    pf = _policy_file(tmp_path)
    out = tmp_path / "run.mcap"
    assert main(["run", "task1", "--model", str(MODEL), "--policy", f"learned:{pf}", "--steps", "20",
                 "--out", str(out)]) == 0
    run = read_run(out, states=False).metadata["run"]
    import hashlib
    assert run["policy_sha256"] == hashlib.sha256(pf.read_bytes()).hexdigest()
    assert run["policy"] == "learned:p"
    assert json.loads(run["regulation"])["slope_gain"] == 1.0
    bad = _policy_file(tmp_path, regulation={"thr_high": 0.001, "thr_low": 0.01})
    assert main(["run", "task1", "--model", str(MODEL), "--policy", f"learned:{bad}", "--steps", "20",
                 "--out", str(tmp_path / "bad.mcap")]) == 2
    assert not (tmp_path / "bad.mcap").exists()


def test_theta_maps_to_the_rule_and_zero_is_the_calibrated_one():
    base = {"thr_high": 0.15, "thr_low": 0.005, "temp": 0.0016}
    assert lp.theta_to_regulation([0, 0, 0, 0], base) == {**base, "slope_gain": 0.0}
    assert lp.theta_to_regulation([-4, 4, 0, 0], base) is None  # Thr_L >= Thr_H
    assert lp.lambda_from_scale(2.0, 10.0, 0.5) == pytest.approx(40.0)


def _fake_evaluate(calls):
    """Deterministic stand-in for the episodes: conflict falls and autonomy loss rises as the
    high threshold falls."""
    def evaluate(regs):
        calls.append(len(regs))
        return [[{"conflict": 10 * r["thr_high"] + s, "autonomy_loss": 1.0 / (1 + 20 * r["thr_high"]) + r["slope_gain"] ** 2,
                  "free_high_share": 0.5} for s in (0.0, 0.1)] for r in regs]
    return evaluate


def _config():
    return lp.search_config("task1", [MODEL], [200], 100, 13, 4, 7, None, 1.0)


def test_search_is_deterministic_and_resumes_from_its_checkpoint(tmp_path):
    cfg, base = _config()
    full = lp.PolicySearch(cfg, base, tmp_path / "a.ckpt", _fake_evaluate([]))
    full.run()
    assert len(full.history) == cfg.budget
    assert full.history[0]["theta"] == [0.0] * 4
    # An interrupted search: it stops after its second generation; rerun, it completes the rest.
    calls = []
    evaluate = _fake_evaluate(calls)
    def dying(regs):
        if len(calls) == 2:
            raise KeyboardInterrupt
        return evaluate(regs)
    part = lp.PolicySearch(cfg, base, tmp_path / "b.ckpt", dying)
    with pytest.raises(KeyboardInterrupt):
        part.run()
    resumed = lp.PolicySearch(cfg, base, tmp_path / "b.ckpt", _fake_evaluate(calls2 := []))
    resumed.run()
    assert sum(calls2) == cfg.budget - 1 - 4  # the start and one generation were not run again
    assert [h["objective"] for h in resumed.history] == [h["objective"] for h in full.history]
    doc = resumed.policy_document()
    assert doc["format"] == POLICY_FILE_FORMAT and set(PROVENANCE_FIELDS) <= set(doc["provenance"])
    assert doc["provenance"]["best"]["objective"] == min(h["objective"] for h in full.history)
    other, _ = lp.search_config("task1", [MODEL], [200], 100, 13, 4, 8, None, 1.0)
    with pytest.raises(UserError, match="other settings"):
        lp.PolicySearch(other, base, tmp_path / "b.ckpt", evaluate).run()


def test_search_settings_are_checked():
    for args, word in (((None, None), "exactly one"), ((-1.0, None), "lambda"), ((None, math.inf), "lambda_scale")):
        with pytest.raises(UserError, match=word):
            lp.search_config("task1", [MODEL], [200], 100, 10, 4, 0, *args)
    with pytest.raises(UserError, match="budget"):
        lp.search_config("task1", [MODEL], [200], 100, 0, 4, 0, 1.0, None)


def test_a_training_episode_through_the_env_equals_the_same_run_logged(tmp_path):
    """The env episode that scores a candidate is the run ``torobo-sim run --policy learned:``
    makes with the same values and seed: same conflict and autonomy loss."""
    from torobo_sim.cli import main
    from torobo_sim.logs.reader import read_run

    reg = {"thr_high": 0.05, "thr_low": 0.004, "temp": 0.002, "slope_gain": 2.0}
    ep = lp.episode_objectives("task1", str(MODEL), 200, 120, reg)
    pf = _policy_file(tmp_path, regulation=reg)
    out = tmp_path / "run.mcap"
    assert main(["run", "task1", "--model", str(MODEL), "--policy", f"learned:{pf}", "--seed", "200",
                 "--steps", "120", "--out", str(out)]) == 0
    steps = read_run(out, states=False).steps
    assert ep["conflict"] == obj.conflict(steps)
    assert ep["autonomy_loss"] == obj.autonomy(steps, W_H, W_L)["loss"]


def test_learn_policy_tiny_run_is_reproducible(tmp_path):
    from torobo_sim.cli import main

    outs = []
    for name in ("a", "b"):
        out = tmp_path / f"{name}.json"
        assert main(["learn-policy", "task1", "--lambda-scale", "1", "--budget", "3", "--popsize", "2",
                     "--steps", "120", "--models", str(MODEL), "--seed", "5", "--max-parallel", "2",
                     "--out", str(out)]) == 0
        outs.append(json.loads(out.read_text()))
    a, b = outs
    assert a["regulation"] == b["regulation"] and a["provenance"]["best"] == b["provenance"]["best"]
    prov = a["provenance"]
    assert prov["training_seeds"] == [200] and prov["evaluations"] == 3 and prov["seed"] == 5
    assert resolve_policy(f"learned:{tmp_path / 'a.json'}").regulation == a["regulation"]
    # Finished: the same command again refuses to overwrite the policy file.
    assert main(["learn-policy", "task1", "--lambda", "1", "--budget", "3", "--out", str(tmp_path / "a.json")]) == 2


def _fake_run(task, model, policy, conflict_value, x_free, seed=0):
    from types import SimpleNamespace

    steps = _steps(x_free)
    steps["excess_torque"] = np.where(steps["phase"] == "interaction", conflict_value, 0.0)
    return SimpleNamespace(task=task, model=model, policy=policy, seed=seed, w_high=W_H, w_low=W_L, structured=True,
                           log=SimpleNamespace(steps=steps, run={}))


def test_fronts_table_pareto_and_the_verdict_against_the_rule():
    from torobo_sim.analysis import fronts

    good = P.render_cycles(P.sample_pfsm(10, np.random.default_rng(1)))
    poor = np.full_like(good, 0.3)
    runs = []
    for i, m in enumerate(("m0", "m1", "m2")):
        runs += [_fake_run("task1", m, "adaptive", 5.0 + i, poor),
                 _fake_run("task1", m, "learned:x", 3.0 + i + 0.1 * i * i, good),
                 _fake_run("task1", m, "fixed-low", 1.0 + i, poor)]
    f = fronts.fronts(runs)["task1"]
    assert f["policies"]["learned:x"]["conflict"]["n"] == 3
    assert set(f["pareto"]) == {"learned:x", "fixed-low"}  # adaptive is dominated by learned:x
    assert f["versus_rule"]["learned:x"]["beats_both"] == "yes"
    assert f["versus_rule"]["fixed-low"]["beats_both"] == "no"  # lower conflict, same autonomy
    assert fronts.fronts([r for r in runs if r.policy == "adaptive"]) == {}


def test_a_policy_file_runs_in_an_experiment_and_is_keyed_by_content(tmp_path):
    """``experiment --policies learned:PATH``: the file travels to the Ray worker, the log is
    named after the policy, and the run key follows the file's content, not its path."""
    import hashlib

    from torobo_sim.cli import main
    from torobo_sim.logs.reader import read_run
    from torobo_sim.logs.metadata import run_key

    pf = _policy_file(tmp_path)
    copy = tmp_path / "elsewhere" / "p.json"
    copy.parent.mkdir()
    copy.write_bytes(pf.read_bytes())
    assert run_key("t", "m", f"learned:{pf}", 0, 20, {}) == run_key("t", "m", f"learned:{copy}", 0, 20, {})
    other = _policy_file(tmp_path / "elsewhere", regulation={"thr_high": 0.3})
    assert run_key("t", "m", f"learned:{pf}", 0, 20, {}) != run_key("t", "m", f"learned:{other}", 0, 20, {})
    out = tmp_path / "exp"
    argv = ["experiment", "task1", "--models", str(MODEL), "--policies", f"learned:{pf}", "--seeds", "0",
            "--steps", "20", "--jobs", "1", "--out", str(out)]
    assert main(argv) == 0
    log = out / "task1_pfsm_seed0_learned-p_s0.mcap"
    run = read_run(log, states=False).metadata["run"]
    assert run["policy"] == "learned:p" and run["policy_sha256"] == hashlib.sha256(pf.read_bytes()).hexdigest()
    before = log.stat().st_mtime_ns
    assert main(argv) == 0  # finished: not run again
    assert log.stat().st_mtime_ns == before


def test_reproduction_states_the_learned_policies_and_the_answer(tmp_path):
    """From real (short) logs: the 'Beyond the study' lines carry each learned policy's
    provenance, the command that made it, the seeds, the table and the plain answer."""
    from torobo_sim.analysis import pipeline, reproduction
    from torobo_sim.runner.closed_loop import run_episode

    doc = {"format": POLICY_FILE_FORMAT, "regulation": {"thr_high": 0.05, "thr_low": 0.004, "temp": 0.002,
                                                         "slope_gain": 1.0},
           "provenance": {**{k: 0 for k in PROVENANCE_FIELDS}, "task": "task1", "lambda": 2.0, "lambda_scale": 1.0,
                          "training_seeds": [200], "budget": 3, "steps": 120, "seed": 5,
                          "start": {"objective": 3.0}, "best": {"objective": 2.0}}}
    pf = tmp_path / "lp.json"
    pf.write_text(json.dumps(doc))
    (tmp_path / "logs").mkdir()
    for i, model in enumerate(("pfsm_seed0", "pfsm_seed1")):
        for policy in ("adaptive", f"learned:{pf}"):
            run_episode("task1", paths.MODELS_DIR / f"{model}.pt", policy=policy, seed=0, steps=120,
                        out_path=tmp_path / "logs" / f"{model}_{i}_{policy[:7]}.mcap")
    runs = pipeline.read_logs([tmp_path / "logs"])
    result, _ = pipeline.compute(runs)
    result["figures"] = {}
    text = "\n".join(reproduction.beyond_lines(result, runs))
    assert "| learned:lp | 2 (1) | 3 | 200 | 5 |" in text
    assert "torobo-sim learn-policy task1 --lambda-scale 1 --budget 3 --steps 120 --train-seeds 200 --seed 5" in text
    assert "(disjoint)" in text and "Does a learned policy beat the study's rule on both objectives" in text
    assert "task1, learned:lp:" in text
