"""``analysis.agreement`` and ``torobo-sim compare``: two sets of the same runs, paired by
task, model, policy and seed, judged by the rule of docs/fast_path.md."""

import json

import pytest

from torobo_sim.analysis import synthetic
from torobo_sim.analysis.agreement import METRICS, agreement, metric_agreement
from torobo_sim.analysis.inputs import load_runs
from torobo_sim.cli import main
from torobo_sim.errors import UserError


def _set(folder, effect=1.0, resample=0, models=4, seeds=(0,)):
    """One synthetic run per model and seed; ``resample`` draws other noise under the same labels."""
    for m in range(models):
        for s in seeds:
            sim = synthetic.simulate("task1", "adaptive", s + resample, steps=600, model_index=m, effect=effect)
            synthetic.write_log(folder / f"m{m}_s{s}.mcap", "task1", f"pfsm_seed{m}", "adaptive", sim["columns"], seed=s)
    return load_runs([folder], states=False)


def test_metric_rule_on_hand_values():
    a = {"m0": 10.0, "m1": 11.0, "m2": 12.0, "m3": 13.0}
    same = metric_agreement(a, {k: v + (0.1 if i % 2 else -0.1) for i, (k, v) in enumerate(a.items())})
    assert same["agrees"] and same["tol"] == pytest.approx(max(0.1 * 11.5, (same["a"]["ci_high"] - same["a"]["ci_low"]) / 2))
    shifted = metric_agreement(a, {k: v + 0.5 for k, v in a.items()})  # small but systematic
    assert not shifted["agrees"] and "excludes 0" in shifted["why"]
    noisy = metric_agreement(a, {"m0": 10.0, "m1": 31.0, "m2": 2.0, "m3": 40.0})  # CI holds 0, |mean d| large
    assert not noisy["agrees"] and "> tol" in noisy["why"]


def test_resampled_runs_agree_and_a_changed_effect_does_not(tmp_path):
    a = _set(tmp_path / "a", seeds=(0, 1))
    res = agreement(a, _set(tmp_path / "b", resample=100, seeds=(0, 1)))
    assert res["pairs"] == 8 and res["models"] == [f"pfsm_seed{m}" for m in range(4)]
    assert set(res["metrics"]) == set(METRICS)
    assert res["agrees"], [(k, v["why"]) for k, v in res["metrics"].items() if not v["agrees"]]
    changed = agreement(a, _set(tmp_path / "c", effect=3.0, seeds=(0, 1)))
    assert not changed["agrees"] and not changed["metrics"]["excess_torque_high"]["agrees"]


def test_pairing_is_checked(tmp_path):
    a = _set(tmp_path / "a")
    with pytest.raises(UserError, match="without a partner"):
        agreement(a, _set(tmp_path / "b", models=3))
    res = agreement(a, _set(tmp_path / "c", models=3), paired_only=True)
    assert res["pairs"] == 3 and res["unpaired"] == 1


def test_compare_command(tmp_path, capsys):
    _set(tmp_path / "a"), _set(tmp_path / "b", resample=7)
    rc = main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--json", str(tmp_path / "r.json")])
    out = capsys.readouterr().out
    res = json.loads((tmp_path / "r.json").read_text())
    assert "| excess_torque_high |" in out and "4 paired runs" in out
    assert rc == (0 if res["agrees"] else 1) and res["runs_b"] == str(tmp_path / "b")
    _set(tmp_path / "c", effect=3.0)
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "c")]) == 1
    assert "do NOT agree" in capsys.readouterr().out
