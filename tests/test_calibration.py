"""Aligned log rows, the guiding human's share, regime dwell statistics, the
regulator's options and ``torobo-sim calibrate`` on a tiny configuration."""

import inspect
import shutil
import tomllib

import numpy as np
import pytest

from torobo_sim import paths
from torobo_sim.analysis import samples
from torobo_sim.cli import main
from torobo_sim.errors import UserError
from torobo_sim.logs.reader import read_run
from torobo_sim.params import RegulationParams
from torobo_sim.pvrnn.regulator import MetaPriorRegulator
from torobo_sim.runner import calibration as cal
from torobo_sim.runner.closed_loop import run_episode
from torobo_sim.runner.episode import human_share

MODEL = paths.MODELS_DIR / "pfsm_seed0.pt"
PARAMS = RegulationParams(w_high=1.0, w_low=0.01, thr_low=0.01, thr_high=0.05, temp=0.001, w_initial="high")


def test_planted_target_step_raises_torque_in_the_same_row(tmp_path, monkeypatch):
    """The target steps at row K (free generation, nobody touching): row K's excess torque
    jumps, row K - 1's does not (it answers the previous target)."""
    from torobo_sim.pvrnn import inference

    K, real = 40, inference.ErrorRegression.step
    x0 = np.array([0.1, -0.2, 0.1, -0.2])

    def planted(self, x_t, w):
        res = real(self, x_t, w)
        res.prediction = (x0 + np.array([0.5, 0.0, 0.0, 0.0]) * (self.t > K))[None]
        return res

    monkeypatch.setattr(inference.ErrorRegression, "step", planted)
    out = tmp_path / "step.mcap"
    run_episode("task1", MODEL, policy="fixed-high", steps=60, out_path=out, log_transforms=False)
    tq = read_run(out, states=False).steps["excess_torque"]
    assert tq[K] > 5 * tq[K - 1] and tq[K] > 5 * np.median(tq[20:K]), tq[K - 3:K + 3]


def test_human_share_is_the_projection_on_the_gap():
    target, intent = np.zeros(4), np.array([0.4, 0.0, 0.0, 0.0])
    assert human_share(target, intent, intent) == pytest.approx(1.0)
    assert human_share(target, intent, target) == pytest.approx(0.0)
    assert human_share(target, intent, np.array([0.1, 0.3, 0.0, 0.0])) == pytest.approx(0.25)
    assert np.isnan(human_share(target, np.full(4, np.nan), target))
    assert np.isnan(human_share(target, np.full(4, 0.01), target))  # gap below SHARE_MIN_GAP


def test_new_row_fields_are_logged(tmp_path):
    out = tmp_path / "r.mcap"
    run_episode("task1", MODEL, steps=130, out_path=out, log_transforms=False)
    log = read_run(out, states=False)
    s = log.steps
    inter = s["phase"] == "interaction"
    assert log.run["log_schema"] == 2
    assert np.all(np.isnan(s["x_human"][~inter])) and np.all(np.isfinite(s["x_human"][inter]))
    assert np.all((s["p_switch"] >= 0) & (s["p_switch"] <= 1))
    if log.run["regulation"]["er_signal"] == "online":  # the regulator read the mean of the newest errors
        np.testing.assert_allclose(s["regulator_input"], cal.online_er(s["recon_error"], 100), rtol=1e-12)
    else:
        np.testing.assert_array_equal(s["regulator_input"], s["recon_error_avg"])
    assert np.all(np.isfinite(s["recon_error_avg_pre"]))
    assert np.isnan(s["human_share"][~inter]).all() and np.isfinite(s["human_share"][inter]).mean() > 0.9


def test_dwells_and_bounce_backs():
    h = np.array([1, 1, 1, 0, 0, 1, 0, 0, 0, 1, 1, 1], bool)
    d = samples.regime_dwells(h)
    assert d["high"].tolist() == [3, 1, 3] and d["low"].tolist() == [2, 3]
    assert samples.bounce_backs(h) == (1, 2)  # the H->L at 6 comes 1 step after the L->H at 5
    st = samples.dwell_statistics(h)
    assert st["median_dwell_high"] == 3 and st["bounce_fraction"] == 0.5


def test_free_generation_low_w_split_into_carried_over_and_entered():
    from torobo_sim.analysis.metrics import low_w_fraction_by_phase

    F, I = "free", "interaction"
    phase = np.array([F, F, F, I, I, F, F, F, F, I, F, F, F])
    high = np.array([1, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0], bool)
    # segments [0, 3) opens high (its low step 1 is entered), [5, 9) opens low: 2 steps carried over,
    # then high, then step 8 entered; [10, 13) opens low and never returns: 3 steps carried over
    o = samples.free_low_w_origin(phase, high)
    assert o == {"carried": 5 / 10, "entered": 2 / 10, "segments": 3, "low_starts": 2, "carry_steps": 2.5}
    assert o["carried"] + o["entered"] == low_w_fraction_by_phase(phase, high)["free"]
    assert samples.free_low_w_origin(phase, np.ones(13, bool))["carry_steps"] is None
    assert samples.free_low_w_origin(np.array([I, I]), np.zeros(2, bool)) is None   # no free generation


def test_min_dwell_holds_each_regime():
    p = RegulationParams(**{**PARAMS.__dict__, "min_dwell": 7})
    reg = MetaPriorRegulator(p, seed=0)
    ws = [reg.w] + [reg.update(e) for e in np.tile([1.0, 0.0], 200)]  # an error asking to switch every step
    high = np.array(ws) == p.w_high
    dwells = samples.regime_dwells(high)
    assert min(dwells["high"].min(), dwells["low"][:-1].min()) >= 7


def test_online_signal_is_the_mean_of_newest_errors():
    p = RegulationParams(**{**PARAMS.__dict__, "er_signal": "online"})
    reg = MetaPriorRegulator(p, seed=0, window=3)
    for e_new, e_refit in ((0.1, 9.0), (0.2, 9.0), (0.3, 9.0), (0.4, 9.0)):
        reg.update(e_refit, e_new)
    assert reg.signal == pytest.approx(0.3)  # mean of the last three newest-step errors
    with pytest.raises(UserError, match="er_signal"):
        RegulationParams(**{**PARAMS.__dict__, "er_signal": "sometimes"})


def test_rule_reads_neither_torque_nor_prediction_error_nor_kl():
    code = "".join(inspect.getsource(f) for f in (cal.rule_inputs, cal.online_er, cal.er_samples, cal.candidate_set,
                                                  cal.accept, cal.Calibration.calibrate_regulation))
    for forbidden in ("excess_torque", "pred_error", "kl_", "human_force", "human_share"):
        assert forbidden not in code
    fields = set(cal.rule_inputs(type("L", (), {"steps": {k: np.zeros(2) for k in (
        "w", "phase", "recon_error_avg", "recon_error", "excess_torque", "kl_l1")}})()))
    assert fields == {"w", "phase", "recon_error_avg", "recon_error"}


def test_candidate_set_places_thresholds_in_the_reached_ranges():
    rng = np.random.default_rng(0)
    high = {"onset": rng.uniform(0.02, 0.08, 500), "free": rng.uniform(0.001, 0.01, 500), "interaction": np.zeros(0)}
    low = {"onset": np.zeros(0), "free": np.zeros(0), "interaction": rng.uniform(0.002, 0.01, 500)}
    c = cal.candidate_set(high, low, 0.5, 0.25)
    assert 0.045 < c["thr_high"] < 0.055 and 0.0035 < c["thr_low"] < 0.0045
    p_up = 1 / (1 + np.exp(-(c["thr_low"] - np.quantile(low["interaction"], 0.05)) / c["temp"]))
    assert p_up == pytest.approx(cal.P_UP, abs=0.01)


def test_calibrate_refuses_an_evaluation_seed(tmp_path):
    with pytest.raises(UserError, match="evaluation seed"):
        cal.Calibration("task1", [MODEL], seeds=[1], work=tmp_path)


def test_calibrate_writes_its_result_folder_and_the_task_file_only_when_asked(tmp_path, monkeypatch, capsys):
    """A tiny configuration (one model, 160 steps) with relaxed acceptance criteria, so that
    a set is accepted; the real criteria are tested in the rule tests above. By default the
    result (details, figure, a calibrated copy of the task file) goes to --out and the task
    file is left as it is; --write-task writes it, with --force where it differs."""
    task = tmp_path / "task1.toml"
    shutil.copy(paths.TASKS_DIR / "task1.toml", task)
    original = task.read_text()
    monkeypatch.setattr(cal, "DWELL_MIN", 1)
    monkeypatch.setattr(cal, "MIN_SWITCHES", 0)
    monkeypatch.setattr(cal, "BOUNCE_MAX", 1.01)
    base = ["calibrate", str(task), "--models", str(MODEL), "--steps", "160", "--work", str(tmp_path / "w"), "--jobs", "2"]
    rc = main(base + ["--out", str(tmp_path / "r1")])
    assert rc == 0, capsys.readouterr()
    assert task.read_text() == original
    copy = tmp_path / "r1" / "task1.toml"
    doc = tomllib.loads(copy.read_text())
    prov = doc["calibration"]["regulation"]
    assert prov["seeds"] == list(cal.CAL_SEEDS) and prov["models"] == ["pfsm_seed0"] and prov["steps"] == 160
    assert 0 < doc["regulation"]["thr_low"] < doc["regulation"]["thr_high"]
    assert (tmp_path / "r1" / "task1_er.png").is_file() and (tmp_path / "r1" / "task1_regulation.json").is_file()
    logs = sorted((tmp_path / "w").glob("*.mcap"))
    capsys.readouterr()
    assert main(base + ["--out", str(tmp_path / "r2"), "--write-task"]) == 2  # differs: needs --force
    assert "differ from the calibrated values" in capsys.readouterr().err and task.read_text() == original
    assert main(base + ["--out", str(tmp_path / "r3"), "--write-task", "--force"]) == 0
    assert task.read_text() == (tmp_path / "r3" / "task1.toml").read_text() != original
    before = task.read_text()
    # the same command again reuses every preliminary log and writes the same values
    assert main(base + ["--out", str(tmp_path / "r4"), "--write-task"]) == 0
    assert sorted((tmp_path / "w").glob("*.mcap")) == logs and task.read_text() == before
    assert main(base + ["--out", str(tmp_path / "r4")]) == 2  # its result exists: refused before any run


def test_a_calibration_log_is_reused_only_for_the_very_same_run(tmp_path):
    out = tmp_path / "cal.mcap"
    ov = {"human.max_force": 40.0}
    cal.run_once("task1", MODEL, "adaptive", 100, 12, out, ov)
    first = out.stat().st_mtime_ns
    cal.run_once("task1", MODEL, "adaptive", 100, 12, out, ov)
    assert out.stat().st_mtime_ns == first  # the same run: its finished log is reused
    cal.run_once("task1", MODEL, "adaptive", 100, 12, out, {"human.max_force": 30.0})
    assert out.stat().st_mtime_ns != first  # another run under that name: run again
    assert read_run(out, states=False).run["overrides"] == {"human.max_force": 30.0}
