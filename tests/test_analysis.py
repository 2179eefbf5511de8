"""analyze: hand-computed statistics, exclusion rules, KPCA, report contents, bad inputs,
and that analysis reads logs only (no torch, no mujoco)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from torobo_sim.analysis import samples, stats, synthetic
from torobo_sim.analysis.kpca import Embedding, centred_kernel_trace
from torobo_sim.analysis.pipeline import analyze
from torobo_sim.cli import main
from torobo_sim.errors import UserError
from torobo_sim.regime import is_high
from conftest import STUDY  # the shipped task files, by name

T_975_3 = 3.182446305284263  # Student-t quantile t(0.975, df = 3), from tables


# --- statistics -------------------------------------------------------------------------

def test_t_quantile_for_four_models():
    assert stats.t_quantile(4) == pytest.approx(T_975_3, abs=1e-9)
    assert stats.t_quantile(10) == pytest.approx(2.262157162740992, abs=1e-9)


def test_mean_ci_by_hand():
    # values 1, 2, 3, 6: mean 3, s^2 = (4 + 1 + 0 + 9) / 3 = 14/3
    ci = stats.mean_ci([1.0, 2.0, 3.0, 6.0])
    half = T_975_3 * np.sqrt(14 / 3) / 2
    assert ci["mean"] == pytest.approx(3.0)
    assert ci["ci_low"] == pytest.approx(3.0 - half) and ci["ci_high"] == pytest.approx(3.0 + half)
    assert ci["n"] == 4


def test_paired_ci_by_hand():
    # d = high - low = 1, 2, 1, 3: mean 1.75, s^2 = (0.5625 + 0.0625 + 0.5625 + 1.5625) / 3 = 2.75/3
    d = stats.paired_difference([5, 6, 7, 9], [4, 4, 6, 6])
    half = T_975_3 * np.sqrt(2.75 / 3) / 2
    assert d["mean"] == pytest.approx(1.75)
    assert (d["ci_low"], d["ci_high"]) == pytest.approx((1.75 - half, 1.75 + half))
    assert d["per_model"] == [1, 2, 1, 3]
    assert stats.ci_excludes_zero(d)
    assert not stats.ci_excludes_zero(stats.paired_difference([1, 2, 3, 4], [2, 1, 4, 3]))


# --- exclusions -------------------------------------------------------------------------

def hand_columns():
    """40 steps: 0-9 free (high w), 10-39 interaction; w low on 20-29, so transitions at
    20 and 30. Summary samples: high 10-19 and 35-39 (15), low 25-29 (5)."""
    phase = np.array(["free"] * 10 + ["interaction"] * 30)
    w = np.ones(40)
    w[20:30] = 0.01
    return phase, w


KEPT_HIGH = list(range(10, 20)) + list(range(35, 40))
KEPT_LOW = list(range(25, 30))


def test_exclusion_rules_on_hand_sequence():
    phase, w = hand_columns()
    assert samples.transition_steps(w).tolist() == [20, 30]
    keep = samples.summary_mask(phase, w, structured=True)
    high = is_high(w, 1.0, 0.01)
    assert np.flatnonzero(keep & high).tolist() == KEPT_HIGH
    assert np.flatnonzero(keep & ~high).tolist() == KEPT_LOW
    assert samples.summary_mask(phase, w, structured=False).all()  # Task 3: every step
    # a settle window cut short by the next transition
    w2 = np.array([1, 1, 0.01, 0.01, 1, 1, 1, 1, 1, 1, 1])
    assert np.flatnonzero(samples.after_transition(w2)).tolist() == [2, 3, 4, 5, 6, 7, 8]


HIGH_BY_MODEL, LOW_BY_MODEL = [5.0, 6.0, 7.0, 9.0], [4.0, 4.0, 6.0, 6.0]


def write_hand_runs(folder):
    """Four models, Task 1: excess torque h_m on kept high-w steps, l_m on kept low-w steps,
    1000 on every step the rules must drop."""
    phase, w = hand_columns()
    keep = samples.summary_mask(phase, w, structured=True)
    high = is_high(w, 1.0, 0.01)
    paths = []
    for m, (h, l) in enumerate(zip(HIGH_BY_MODEL, LOW_BY_MODEL)):
        torque = np.where(keep, np.where(high, h, l), 1000.0)
        kl = np.where(keep, np.where(high, 0.1 * m, 1.0 + 0.1 * m), -50.0)
        cols = {"phase": phase, "w": w, "excess_torque": torque, "kl_l1": kl, "pred_error": np.append(np.full(39, 0.5), np.nan)}
        paths.append(synthetic.write_log(folder / f"m{m}.mcap", "task1", f"model{m}", "adaptive", cols,
                                         states={"d_l1": np.zeros((40, 60)), "d_l2": np.zeros((40, 30))}))
    return paths


def test_metrics_match_hand_computation(tmp_path):
    write_hand_runs(tmp_path / "runs")
    analyze([tmp_path / "runs"], tmp_path / "out")
    res = json.loads((tmp_path / "out" / "metrics.json").read_text())
    run0 = res["runs"]["task1"]["adaptive"]["model0"]
    assert run0["high"]["n_samples"] == 15 and run0["low"]["n_samples"] == 5
    assert run0["n_transitions"] == 2
    assert run0["high"]["excess_torque"] == 5.0 and run0["low"]["excess_torque"] == 4.0
    e = res["regime_effects"]["task1"]["adaptive"]
    half = T_975_3 * np.sqrt(2.75 / 3) / 2
    d = e["excess_torque"]["diff_high_minus_low"]
    assert d["mean"] == pytest.approx(1.75) and d["ci_low"] == pytest.approx(1.75 - half)
    assert e["excess_torque"]["high"]["mean"] == pytest.approx(np.mean(HIGH_BY_MODEL))
    assert e["kl_l1"]["diff_high_minus_low"]["mean"] == pytest.approx(-1.0)
    assert e["kl_l1"]["diff_high_minus_low"]["ci_low"] is not None
    assert run0["high"]["n_pred_error"] == 14  # step 39 is kept, but its NaN pred_error is no sample
    assert res["signature"]["task1"]["excess_torque"] == "holds"
    assert res["signature"]["task1"]["kl_l1"] == "holds"
    # every input listed with its sha256
    import hashlib
    for item in res["inputs"]:
        assert item["sha256"] == hashlib.sha256(open(item["file"], "rb").read()).hexdigest()


# --- kernel PCA -------------------------------------------------------------------------

def test_kpca_separates_two_clusters():
    rng = np.random.default_rng(3)
    a = rng.normal(0.0, 0.2, (300, 20)) + 1.0
    b = rng.normal(0.0, 0.2, (300, 20)) - 1.0
    X = np.vstack([a, b])
    emb = Embedding(X, max_fit=400, seed=1)
    y = emb.transform(X)[:, 0]
    ya, yb = y[:300], y[300:]
    assert ya.min() > yb.max() or yb.min() > ya.max()  # KPC1 splits the clusters
    assert 0 < emb.shares[1] < emb.shares[0] < 1
    # shares against the full spectrum of the centred kernel matrix
    from sklearn.metrics.pairwise import rbf_kernel
    fit = X[np.sort(np.random.default_rng(1).choice(600, 400, replace=False))]
    K = rbf_kernel(fit, fit, gamma=emb.gamma)
    H = np.eye(400) - 1.0 / 400
    ev = np.linalg.eigvalsh(H @ K @ H)[::-1]
    assert centred_kernel_trace(K) == pytest.approx(ev.sum())
    assert emb.shares == pytest.approx(ev[:2] / ev.sum(), rel=1e-6)


# --- report on a full (short) experiment set ---------------------------------------------

@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    folder = tmp_path_factory.mktemp("exp")
    synthetic.write_experiment(folder / "runs", tasks=STUDY.values(), steps=600)
    return folder


def test_report_contains_every_table_and_figure(experiment, tmp_path):
    out = tmp_path / "out"
    assert main(["analyze", str(experiment / "runs"), "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    res = json.loads((out / "metrics.json").read_text())
    assert len(res["inputs"]) == 36
    for task in ("task1", "task2", "task3"):
        assert f"## {task}" in report
        section = report.split(f"## {task}")[1].split("\n## ")[0]
        assert "### Regime effects" in section and "### Adaptive against the other policies" in section
        for m in ("recon_error", "recon_error_avg", "kl_l1", "kl_l2", "pred_error", "excess_torque"):
            assert section.count(f"| {m} |") >= 2  # regime table and policy table
        assert f"**{task}** (adaptive policy" in section  # the plain statement
        for kind in ("timeseries", "regimes", "policies"):
            assert f"figures/{task}_{kind}.png" in section
            assert (out / "figures" / f"{task}_{kind}.png").stat().st_size > 10_000
    for name in ("kpca_task1_task2.png", "kpca_task3.png"):
        assert f"figures/{name}" in report and (out / "figures" / name).is_file()
    assert set(res["kpca"]) == {"task1+task2", "task3"}
    assert res["kpca"]["task1+task2"]["tasks"] == ["task1", "task2"]
    assert res["signature"]["task1"]["excess_torque"] == "holds"
    assert main(["analyze", str(experiment / "runs"), "--out", str(out)]) == 2  # refuses to overwrite


def test_statement_names_effects_that_do_not_hold(tmp_path):
    folder = tmp_path / "runs"
    for m in range(4):  # no regime effect at all
        synthetic.write_simulated(folder / f"m{m}.mcap", STUDY["task3"], f"m{m}", "adaptive", steps=300, model_index=m, effect=0.0)
    analyze([folder], tmp_path / "out")
    res = json.loads((tmp_path / "out" / "metrics.json").read_text())
    report = (tmp_path / "out" / "report.md").read_text()
    assert set(res["signature"]["task3"].values()) == {"not shown"}  # every CI includes zero
    assert "includes zero" in report
    # an existing analysis is replaced only with --force (the full set's test checks the refusal)
    (tmp_path / "out" / "report.md").write_text("old")
    assert main(["analyze", str(folder), "--out", str(tmp_path / "out"), "--force"]) == 0
    assert (tmp_path / "out" / "report.md").read_text() == report


# --- bad inputs -------------------------------------------------------------------------

def _run_cli(args, capsys):
    code = main(args)
    return code, capsys.readouterr().err


def test_corrupt_truncated_foreign_logs_are_named(tmp_path, capsys):
    good = synthetic.write_simulated(tmp_path / "good.mcap", "task1", "m", "adaptive", steps=50)
    data = good.read_bytes()
    (tmp_path / "trunc.mcap").write_bytes(data[: len(data) // 2])
    corrupt = bytearray(data)
    corrupt[100:400] = b"\x00" * 300
    (tmp_path / "corrupt.mcap").write_bytes(bytes(corrupt))
    (tmp_path / "text.mcap").write_text("not an mcap file at all\n")
    from mcap.writer import Writer
    with open(tmp_path / "foreign.mcap", "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/other", "json", sid)
        w.add_message(cid, 0, b"{}", 0)
        w.finish()
    for name in ("trunc.mcap", "corrupt.mcap", "text.mcap", "foreign.mcap", "absent.mcap"):
        code, err = _run_cli(["analyze", str(tmp_path / name), "--out", str(tmp_path / f"o_{name}")], capsys)
        assert code == 2, name
        assert name in err and len(err.strip().splitlines()) == 1, err


def test_log_missing_a_field_names_it(tmp_path, capsys):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap_protobuf.writer import Writer
    from torobo_sim.logs import schema

    fdp = descriptor_pb2.FileDescriptorProto(name="torobo_sim/run_log.proto", package="torobo_sim", syntax="proto3")
    msg = fdp.message_type.add(name="StepRecord")
    for number, (name, type_, label, _) in enumerate(schema.STEP_FIELDS, start=1):
        if name != "excess_torque":
            msg.field.add(name=name, number=number, type=type_, label=label)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fdp)
    Step = message_factory.GetMessageClass(pool.FindMessageTypeByName("torobo_sim.StepRecord"))
    path = tmp_path / "nofield.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.write_message(schema.STEP_TOPIC, Step(step=0, phase="free", w=1.0), log_time=0, publish_time=0)
        w.finish()
    code, err = _run_cli(["analyze", str(path), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "nofield.mcap" in err and "'excess_torque'" in err


def test_missing_run_metadata_is_named(tmp_path):
    from torobo_sim.logs.writer import RunLogWriter
    wr = RunLogWriter(tmp_path / "nometa.mcap", {"model": "m", "policy": "adaptive"})
    wr.write_step({"step": 0, "time": 0.0, "phase": "free", "w": 1.0})
    wr.close()
    with pytest.raises(UserError, match=r"nometa\.mcap: run metadata lacks 'run_key'"):
        analyze([tmp_path / "nometa.mcap"], tmp_path / "o")


def test_duplicate_runs_refused(tmp_path):
    for name in ("a.mcap", "b.mcap"):
        synthetic.write_simulated(tmp_path / name, "task1", "m", "adaptive", steps=30)
    with pytest.raises(UserError, match="same task/model/policy"):
        analyze([tmp_path / "a.mcap", tmp_path / "b.mcap"], tmp_path / "o")


# --- logs only --------------------------------------------------------------------------

def test_analysis_imports_neither_torch_nor_mujoco(tmp_path):
    synthetic.write_simulated(tmp_path / "r.mcap", STUDY["task3"], "m", "adaptive", steps=120, robot=True)
    code = f"""
import sys
from torobo_sim.cli import main
assert main(["analyze", {str(tmp_path / 'r.mcap')!r}, "--out", {str(tmp_path / 'o')!r}]) == 0
assert main(["replay", {str(tmp_path / 'r.mcap')!r}, "--out", {str(tmp_path / 'r.rrd')!r}]) == 0
bad = [m for m in sys.modules if m.split('.')[0] in ('torch', 'mujoco', 'dm_control')
       or m.startswith(('torobo_sim.pvrnn', 'torobo_sim.env', 'torobo_sim.robot', 'torobo_sim.runner', 'torobo_sim.human'))]
assert not bad, bad
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]


def test_seeds_are_averaged_within_model_before_models(tmp_path):
    """Two seeds of one model are one replicate: its per-regime mean is the mean of its runs'."""
    from torobo_sim.analysis.inputs import load_runs
    from torobo_sim.analysis.metrics import analyse, run_summary

    paths = []
    for model_index, model in enumerate(("m0", "m1")):
        for seed in (0, 1):
            paths.append(synthetic.write_simulated(tmp_path / f"{model}_s{seed}.mcap", "task1", model, "adaptive",
                                                   seed=seed, steps=600, model_index=model_index))
    runs = load_runs(paths, states=False)
    result = analyse(runs)
    eff = result["regime_effects"]["task1"]["adaptive"]
    assert eff["models"] == ["m0", "m1"] and eff["excess_torque"]["high"]["n"] == 2
    by_seed = [run_summary(r)["high"]["excess_torque"] for r in runs if r.model == "m0"]
    assert eff["excess_torque"]["high"]["per_model"][0] == pytest.approx(np.mean(by_seed))
    assert len(result["per_run"]) == 4 and {r["seed"] for r in result["per_run"]} == {0, 1}


def test_confound_analyses_on_a_synthetic_experiment(tmp_path):
    from torobo_sim.analysis import confounds
    from torobo_sim.analysis.inputs import load_runs

    assert confounds.time_since_onset(np.array(["free", "interaction", "interaction", "free", "interaction"])).tolist() \
        == [-1, 0, 1, -1, 0]
    paths = synthetic.write_experiment(tmp_path, models=2, tasks=("task1",), steps=900)
    c = confounds.confounds(load_runs(paths, states=False))["task1"]
    assert set(c["by_primitive"]["cells"]) <= set("ABCD") and c["by_primitive"]["models"] == ["pfsm_seed0", "pfsm_seed1"]
    assert list(c["by_onset"]["cells"]) and all(b in confounds.onset_bin_labels() for b in c["by_onset"]["cells"])
    for kind in ("to_low", "to_high"):
        t = c["triggered"][kind]
        assert len(t["lags"]) == 61 and len(t["excess_torque"]["mean"]) == 61 and min(t["n_events_per_model"]) > 0
    # synthetic low w lowers excess torque in interaction: H->L drops it after lag 0
    m = np.array(c["triggered"]["to_low"]["excess_torque"]["mean"], float)
    assert np.nanmean(m[25:40]) < np.nanmean(m[5:18])
    assert sum(c["dwell"]["high"]) + sum(c["dwell"]["low"]) == 2 * 900
    assert set(c["adaptive_high_vs_fixed_high"]["bins"]) <= set(confounds.onset_bin_labels())
    assert list(c["by_onset"]["cells"]) == [b for b in confounds.onset_bin_labels() if b in c["by_onset"]["cells"]]


def test_experiment_table_reads_each_finished_log(tmp_path):
    from torobo_sim.analysis.episode import experiment_table

    paths = write_hand_runs(tmp_path / "runs")
    rows = [(p, f"model{m}", "adaptive", 0, 1.5) for m, p in enumerate(paths)]
    lines = experiment_table(rows + [(tmp_path / "missing.mcap", "x", "adaptive", 0, None)]).splitlines()
    assert lines[0].split()[:3] == ["model", "policy", "seed"] and set(lines[1]) == {"-"}
    assert len(lines) == 2 + len(paths)  # the run without a log is left out
    cells = lines[2].split()
    assert cells[:6] == ["model0", "adaptive", "0", "40", "2", "25.0"] and cells[-1] == "1.5"
    assert float(cells[-3]) == pytest.approx(np.mean([HIGH_BY_MODEL[0]] * 15 + [1000.0] * 15), abs=1e-3)
