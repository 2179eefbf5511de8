"""sweep on a local Ray (2 CPUs, one per module): the index, identical values to `run`,
resume, failures (a killed worker, a run's own error), signals, the spec's one-line errors,
and the sweep analysis."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
import ray  # pinned (pyproject.toml): a broken Ray fails here, it is not skipped

from torobo_sim import paths
from torobo_sim.cli import main
from torobo_sim.logs.index import read_index
from torobo_sim.logs.reader import read_run

MODELS = [str(paths.MODELS_DIR / "pfsm_seed0.pt"), str(paths.MODELS_DIR / "pfsm_seed1.pt")]
STEPS = 30
SCRATCH = Path(tempfile.gettempdir()) / f"torobo-sweep-{os.getuid()}"  # runner.sweep.scratch_root


def write_spec(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


EIGHT = f"""
tasks = ["task1"]
models = {MODELS!r}
policies = ["adaptive", "fixed-high"]
seeds = [0]
steps = {STEPS}
[grid]
"human.stiffness" = [400.0, 800.0]
"""


@pytest.fixture(scope="module")
def local_ray():
    from torobo_sim.runner.sweep import start_local_ray

    start_local_ray(2)  # on loopback, as the project starts it
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def swept(local_ray, tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    spec = write_spec(d / "spec.toml", EIGHT)
    assert main(["sweep", str(spec), "--out", str(d / "out")]) == 0
    return spec, d / "out"


def only_outputs(folder: Path) -> list[str]:
    """Every file in a sweep folder: logs and the index, nothing half-written."""
    names = sorted(p.name for p in folder.iterdir() if p.is_file())
    assert all(n.endswith(".mcap") or n == "index.parquet" for n in names), names
    return names


def test_eight_runs_give_an_index_of_eight_rows_and_the_values_of_run(swept, tmp_path):
    _spec, out = swept
    rows, grid = read_index(out)
    assert len(rows) == 8 and grid == ["human.stiffness"]
    assert {r["status"] for r in rows} == {"done"} and len({r["key"] for r in rows}) == 8
    assert sorted(r["human.stiffness"] for r in rows) == [400.0] * 4 + [800.0] * 4
    assert len(only_outputs(out)) == 9
    row = next(r for r in rows if r["policy"] == "fixed-high" and r["human.stiffness"] == 800.0
               and r["model"] == "pfsm_seed1")
    assert row["steps"] == STEPS and row["wall_s"] > 0 and row["switches"] == 0
    # STEPS steps of Task 1 are free generation only (its first interaction is at step 100):
    # no summary samples in either regime
    assert row["n_samples_high"] == 0 and row["n_samples_low"] == 0
    again = tmp_path / "again.mcap"
    assert main(["run", "task1", "--model", MODELS[1], "--policy", "fixed-high", "--seed", "0", "--steps", str(STEPS),
                 "--set", "human.stiffness=800.0", "--out", str(again)]) == 0
    a, b = read_run(out / row["path"]), read_run(again)
    assert a.run["run_key"] == b.run["run_key"] == row["key"]
    assert set(a.steps) == set(b.steps)
    for name, col in a.steps.items():
        assert np.array_equal(col, b.steps[name], equal_nan=col.dtype.kind == "f"), name


def test_the_same_command_again_starts_no_run(swept, capsys):
    spec, out = swept
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.suffix == ".mcap"}
    capsys.readouterr()
    assert main(["sweep", str(spec), "--out", str(out)]) == 0
    assert "8 done before, 0 done now" in capsys.readouterr().out
    after = {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.suffix == ".mcap"}
    assert after == before
    assert len(read_index(out)[0]) == 8


def test_analyze_on_the_sweep_folder_draws_the_sensitivity_figures(swept, tmp_path):
    import json

    _spec, out = swept
    dest = tmp_path / "an"
    assert main(["analyze", str(out), "--out", str(dest)]) == 0
    result = json.loads((dest / "sweep.json").read_text())
    assert result["axes"] == ["human.stiffness"]
    for policy in ("adaptive", "fixed-high"):
        entries = result["effects"]["task1"][policy]
        assert [e["point"]["human.stiffness"] for e in entries] == [400.0, 800.0]
        assert all(e["effects"]["models"] == ["pfsm_seed0", "pfsm_seed1"] for e in entries)
        assert (dest / "figures" / f"sensitivity_task1_{policy}.png").stat().st_size > 1000
    assert "| human.stiffness |" in (dest / "sweep.md").read_text()


def _worker_pids(prefix: str) -> list[int]:
    pids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if (p / "cmdline").read_bytes().startswith(prefix.encode()):
                    pids.append(int(p.name))
            except OSError:
                pass
    return pids


def _kill_workers_while(thread, key: str, times: int) -> int:
    """SIGKILL each new worker of the run ``key`` (up to ``times``) while ``thread`` runs;
    returns the number killed."""
    killed = set()
    while thread.is_alive() and len(killed) < times:
        for pid in _worker_pids(f"ray::torobo-run-{key[:12]}"):
            if pid not in killed:
                time.sleep(0.3)
                try:
                    os.kill(pid, signal.SIGKILL)
                    killed.add(pid)
                except ProcessLookupError:
                    pass
        time.sleep(0.05)
    return len(killed)


def _plan(tmp_path, steps, models=MODELS[:1], seeds=(0,)):
    from torobo_sim.runner.sweep_spec import plan_sweep

    spec = {"tasks": ["task1"], "models": list(models), "policies": ["adaptive"], "seeds": list(seeds), "steps": steps}
    return plan_sweep(spec, tmp_path / "out")


def test_a_killed_worker_is_retried_and_then_marked_failed(local_ray, tmp_path):
    from torobo_sim.runner.sweep import execute

    plan = _plan(tmp_path, steps=150)
    result = {}
    t = threading.Thread(target=lambda: result.update(o=execute(plan.todo, progress=False, retries=1)))
    t.start()
    assert _kill_workers_while(t, plan.todo[0].key, times=1) == 1
    t.join()
    (o,) = result["o"]
    assert o.status == "done" and read_run(o.run.out).run["run_key"] == o.run.key  # the retry finished it
    o.run.out.unlink()
    t = threading.Thread(target=lambda: result.update(o=execute(plan.todo, progress=False, retries=1)))
    t.start()
    assert _kill_workers_while(t, plan.todo[0].key, times=2) == 2
    t.join()
    (o,) = result["o"]
    assert o.status == "failed" and "after 2 tries" in o.message
    assert only_outputs(plan.out_dir) == []
    assert not list(SCRATCH.glob(f"*-{o.run.key[:12]}-*"))  # the killed tries' scratch removed by the driver


def test_a_run_that_fails_is_marked_failed_with_its_message(local_ray, tmp_path, capsys):
    """A Task 3 run whose human seed is that of a training recording fails in its worker; the
    other run completes; the index says which failed and why."""
    task = tmp_path / "t3.toml"
    task.write_text((paths.TASKS_DIR / "task3.toml").read_text().replace("seed = 1000", "seed = 100", 1))
    spec = write_spec(tmp_path / "spec.toml", f"""
tasks = [{str(task)!r}]
models = [{str(paths.MODELS_DIR / 'task3_seed0.pt')!r}]
policies = ["adaptive"]
seeds = [1, 7]
steps = 20
""")
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out)]) == 1
    captured = capsys.readouterr()
    assert "failed: task3 task3_seed0 adaptive s1: seed 1: the human's seed 101" in captured.err
    rows = {r["seed"]: r for r in read_index(out)[0]}
    assert rows[7]["status"] == "done" and rows[1]["status"] == "failed" and rows[1]["path"] == ""
    assert "kinesthetic training recording" in rows[1]["message"]
    assert len(only_outputs(out)) == 2


def _marked(marker: str) -> list[int]:
    """Processes whose environment carries ``marker`` (the test's driver and all it started)."""
    pids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if marker.encode() in (p / "environ").read_bytes():
                    pids.append(int(p.name))
            except OSError:
                pass
    return pids


SIGTERM_GRACE_S = 30  # how long the stopped processes may take to be gone


def test_sigterm_to_experiment_stops_it_and_the_rerun_completes_the_rest(local_ray, tmp_path, capsys):
    out = tmp_path / "exp"
    args = ["experiment", "task1", "--models", MODELS[0], "--policies", "adaptive,fixed-high", "--seeds", "0,1",
            "--steps", "150", "--jobs", "2", "--out", str(out)]
    marker = f"TOROBO_TEST_MARKER={uuid.uuid4().hex}"
    env = {**os.environ, marker.split("=")[0]: marker.split("=")[1]}
    from torobo_sim.runner.experiment import experiment_spec
    from torobo_sim.runner.sweep_spec import plan_sweep

    keys = [r.key for r in plan_sweep(experiment_spec("task1", MODELS[0], ["adaptive", "fixed-high"], [0, 1], 150),
                                      out).runs]
    proc = subprocess.Popen([sys.executable, "-m", "torobo_sim.cli", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:  # until a run has opened its log
        if any(next(SCRATCH.glob(f"*-{k[:12]}-*/run.mcap*.partial"), None) for k in keys):
            break
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    t0 = time.monotonic()
    # the driver and its Ray wind down within seconds on an idle machine; the bound leaves room
    # for a loaded one (the suite's other worker on the same cores)
    while _marked(marker) and time.monotonic() - t0 < SIGTERM_GRACE_S:
        time.sleep(0.2)
    left = _marked(marker)
    for pid in left:  # (cleanup only; the assertion below fails the test)
        os.kill(pid, signal.SIGKILL)
    assert not left, f"processes left {SIGTERM_GRACE_S} s after SIGTERM: {left}"
    _out, err = proc.communicate()
    assert proc.returncode == 130, err[-2000:]
    logs = sorted(out.glob("*.mcap"))
    assert logs, err[-2000:]
    interrupted = 0
    for log in logs:  # every log is valid; every run still running at the signal is marked interrupted
        run = read_run(log)
        if "interrupted" in run.metadata:
            assert run.metadata["interrupted"]["signal"] == "SIGTERM" and 0 < len(run) < 150
            interrupted += 1
        else:
            assert len(run) == 150
    assert interrupted >= 1
    statuses = sorted(r["status"] for r in read_index(out)[0])
    assert statuses.count("interrupted") == interrupted and set(statuses) <= {"interrupted", "not run", "done"}
    assert only_outputs(out)
    # the same command again completes the rest: every run finished, none marked interrupted
    assert main(args) == 0
    rows = read_index(out)[0]
    assert len(rows) == 4 and {r["status"] for r in rows} == {"done"}
    for r in rows:
        run = read_run(out / r["path"])
        assert len(run) == 150 and "interrupted" not in run.metadata


# --- the spec's one-line errors, before any run (no Ray needed) ----------------------------

GOOD = {"tasks": '["task1"]', "models": repr(MODELS[0]), "policies": '["adaptive"]', "seeds": "[0]", "steps": "20"}


def _spec_text(grid: str = "", **over) -> str:
    fields = {**GOOD, **over}
    return "\n".join(f"{k} = {v}" for k, v in fields.items() if v is not None) + "\n" + grid


@pytest.mark.parametrize("text, message", [
    (_spec_text(colour='"red"'), "unknown key 'colour'"),
    (_spec_text('[grid]\n"human.stiffness" = []\n'), "grid 'human.stiffness' is empty"),
    (_spec_text("[grid]\n"), "[grid] is empty"),
    (_spec_text(models='"models/nothing_*.pt"'), "models 'models/nothing_*.pt' matches no checkpoint"),
    (_spec_text(policies='["adaptive", "greedy"]'), "unknown policy 'greedy'"),
    (_spec_text('[grid]\n"human.mood" = [1.0]\n'), "[human] has no field 'mood'"),
    (_spec_text('[grid]\n"robot.gain" = [1.0]\n'), "override 'robot.gain'"),
    (_spec_text(seeds="[0, 0]"), "seed 0 given twice"),
])
def test_a_bad_spec_is_one_line_before_any_run(tmp_path, capsys, text, message):
    spec = write_spec(tmp_path / "spec.toml", text)
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and str(spec) in err, err
    assert not out.exists()


# --- the analysis of an index (synthetic rows: the numbers) ---------------------------------


def _rows():
    rng = np.random.default_rng(0)
    rows = []
    for scale in (0.5, 1.0):
        for model in ("m0", "m1", "m2"):
            for seed in (0, 1):
                r = {"task": "task1", "policy": "adaptive", "model": model, "seed": seed, "status": "done",
                     "regulation.er_scale": scale, "switches": int(rng.integers(0, 10)),
                     "median_dwell_high": float(rng.uniform(10, 50)), "median_dwell_low": float(rng.uniform(10, 50))}
                for m in ("recon_error", "recon_error_avg", "kl_l1", "kl_l2", "pred_error", "excess_torque"):
                    r[f"{m}_high"], r[f"{m}_low"] = float(rng.normal(1, 0.1)), float(rng.normal(0.5, 0.1))
                rows.append(r)
    rows[-1]["status"] = "failed"
    return rows


def test_sweep_effects_pair_the_regimes_per_model_after_averaging_seeds(tmp_path):
    from torobo_sim.analysis import stats, sweep

    rows = _rows()
    eff = sweep.sweep_effects(rows, ["regulation.er_scale"])["task1"]["adaptive"]
    assert [e["point"] for e in eff] == [{"regulation.er_scale": 0.5}, {"regulation.er_scale": 1.0}]
    assert eff[1]["n_not_done"] == 1 and eff[1]["effects"]["n_runs"] == 5
    at = [r for r in rows if r["regulation.er_scale"] == 0.5]
    hi = [np.mean([r["excess_torque_high"] for r in at if r["model"] == m]) for m in ("m0", "m1", "m2")]
    lo = [np.mean([r["excess_torque_low"] for r in at if r["model"] == m]) for m in ("m0", "m1", "m2")]
    want = stats.paired_difference(hi, lo)
    got = eff[0]["effects"]["excess_torque"]
    assert got["mean"] == pytest.approx(want["mean"]) and got["ci_low"] == pytest.approx(want["ci_low"])
    assert eff[0]["effects"]["switches"]["n"] == 3
    # one axis: lines; two axes: heatmaps
    assert sweep.sensitivity_figure("task1", "adaptive", ["regulation.er_scale"], eff, tmp_path / "a.png").is_file()
    two = [dict(r, **{"human.stiffness": 400.0 if r["seed"] == 0 else 800.0}) for r in rows]
    eff2 = sweep.sweep_effects(two, ["regulation.er_scale", "human.stiffness"])["task1"]["adaptive"]
    assert len(eff2) == 4
    assert sweep.sensitivity_figure("task1", "adaptive", ["regulation.er_scale", "human.stiffness"], eff2,
                                    tmp_path / "b.png").is_file()


def test_er_scale_multiplies_the_three_er_valued_parameters():
    from torobo_sim.env.task import load_task
    from torobo_sim.errors import UserError
    p = load_task(paths.TASKS_DIR / "task1.toml")
    q = load_task(p, {"regulation.er_scale": 2.0, "regulation.thr_high": 0.2})
    assert q.regulation.thr_high == pytest.approx(0.4)
    assert q.regulation.thr_low == pytest.approx(2 * p.regulation.thr_low)
    assert q.regulation.temp == pytest.approx(2 * p.regulation.temp)
    assert q.regulation.w_high == p.regulation.w_high
    with pytest.raises(UserError, match="er_scale"):
        load_task(p, {"regulation.er_scale": -1.0})


def test_run_keys_count_numbers_by_value_and_differ_by_every_part():
    from torobo_sim.logs.metadata import run_key

    base = ("t", "m", "adaptive", 0, 30, {"human.stiffness": 400})
    assert run_key(*base) == run_key("t", "m", "adaptive", 0, 30, {"human.stiffness": 400.0})
    variants = [("u",) + base[1:], base[:1] + ("n",) + base[2:], base[:2] + ("fixed-high",) + base[3:],
                base[:3] + (1,) + base[4:], base[:4] + (31,) + base[5:], base[:5] + ({"human.stiffness": 401},)]
    keys = {run_key(*v) for v in variants} | {run_key(*base, version="9.9"), run_key(*base, numerics=99)}
    assert len(keys) == 8 and run_key(*base) not in keys
