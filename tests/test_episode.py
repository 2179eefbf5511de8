"""One episode, one step: every driver runs ``runner.episode.Episode.step``, so four drivers on
the same seed give the same rows, field by field; the sensor model is in every driver's
path; each parameter section is built once per episode."""

import numpy as np
import pytest

from torobo_sim import paths
from torobo_sim.logs import schema
from torobo_sim.logs.reader import read_run

MODEL = paths.MODELS_DIR / "pfsm_seed0.pt"
SEED, STEPS = 4, 130  # 100 free steps, then 30 of interaction
# Lower thresholds than the task's, so that the adaptive rule switches within these steps.
SWITCHY = {"regulation.er_scale": 0.05}


def _rows_of_log(path) -> dict:
    return read_run(path, states=False).steps


def _rows_of_dicts(rows) -> dict:
    return {name: np.array([r[name] for r in rows]) for name in schema.STEP_FIELD_NAMES}


@pytest.fixture(scope="module")
def drivers(tmp_path_factory):
    import gymnasium

    import torobo_sim.gym  # noqa: F401 - registers the environments
    from torobo_sim.gym import RegulatorRule
    from torobo_sim.runner.closed_loop import run_episode, run_lockstep
    from torobo_sim.runner.interact import HeadlessViewer, run_interactive

    tmp = tmp_path_factory.mktemp("drivers")
    run_episode("task1", MODEL, seed=SEED, steps=STEPS, out_path=tmp / "run.mcap", overrides=SWITCHY)
    # lockstep: the episode beside another one (another seed), one batched ER call per step
    run_lockstep("task1", [MODEL, MODEL], [SEED, SEED + 1], [tmp / "lock.mcap", tmp / "other.mcap"], steps=STEPS,
                 overrides=SWITCHY)
    env = gymnasium.make("torobo_sim/MetaPrior-Task1-v0", max_steps=STEPS, overrides=SWITCHY)
    rule = RegulatorRule(env, "adaptive", seed=SEED)
    obs, _ = env.reset(seed=SEED, options={"w0": rule.w0})
    done = False
    while not done:
        obs, _r, term, trunc, _ = env.step(rule.act(obs))
        done = term or trunc
    gym_rows = list(env.unwrapped.rows)
    env.close()
    res = run_interactive("task1", MODEL, tmp / "interact.mcap", seed=SEED, steps=STEPS, viewer=HeadlessViewer(),
                          scripted_hand=True, realtime=False, overrides=SWITCHY)
    assert res.steps == STEPS and res.ended == "steps"
    return {"run": _rows_of_log(tmp / "run.mcap"), "lockstep": _rows_of_log(tmp / "lock.mcap"),
            "gym": _rows_of_dicts(gym_rows), "interact": _rows_of_log(tmp / "interact.mcap")}


@pytest.mark.parametrize("driver", ["lockstep", "gym", "interact"])
def test_four_drivers_give_the_same_rows(drivers, driver):
    run, other = drivers["run"], drivers[driver]
    assert len(run["step"]) == len(other["step"]) == STEPS
    assert set(run["phase"]) == {"free", "interaction"}
    assert len(set(run["w"])) == 2, "the rule should switch within the steps compared"
    for name in schema.STEP_FIELD_NAMES:
        if driver == "gym" and name == "p_switch":
            # the agent chooses w: no regulator draws a transition inside the environment
            assert np.all(np.isnan(other[name])), name
            continue
        want = np.asarray(run[name])  # the log stores vectors flat, per row
        np.testing.assert_array_equal(np.asarray(other[name]).reshape(want.shape), want, err_msg=f"{driver}: {name}")


def test_interact_reads_the_joints_through_the_sensor_model(tmp_path):
    from torobo_sim.runner.interact import HeadlessViewer, run_interactive

    res = run_interactive("task1", MODEL, tmp_path / "noisy.mcap", steps=20, viewer=HeadlessViewer(), realtime=False,
                          overrides={"sensor.noise_std": 0.02})
    log = read_run(res.path, states=False)
    q_obs, q_true = log.steps["q_obs"], log.steps["q_true"]
    assert not np.array_equal(q_obs, q_true)
    assert 0.01 < np.std(q_obs - q_true) < 0.03  # the noise the task asked for, and nothing else
    assert log.run["sensor"]["noise_std"] == 0.02 and log.run["mode"] == "interact"


def test_interrupted_runs_of_every_driver_write_one_record(tmp_path):
    """The run driver stopped by its caller and interact stopped by its viewer write the same
    record (``schema.interrupted_record``)."""
    from torobo_sim.runner.closed_loop import run_episode
    from torobo_sim.runner.interact import HeadlessViewer, run_interactive

    class StopAt:
        def __init__(self, n):
            self.n, self.calls, self.signal_name = n, 0, None

        @property
        def stopped(self):
            self.calls += 1
            return self.calls > self.n

    run = run_episode("task1", MODEL, steps=20, out_path=tmp_path / "run.mcap", stop=StopAt(5))
    viewer = HeadlessViewer()

    def close_at_5(t, viewer_, sim):
        if t == 4:
            viewer_.close()

    inter = run_interactive("task1", MODEL, tmp_path / "interact.mcap", steps=20, viewer=viewer, realtime=False,
                            on_step=close_at_5)
    records = [read_run(p, states=False).metadata[schema.INTERRUPTED_METADATA] for p in (run.path, inter.path)]
    assert [set(r) for r in records] == [set(schema.interrupted_record("signal", 0))] * 2
    assert records[0]["reason"] == "stopped" and records[1]["reason"] == "viewer closed"
    assert int(records[1]["completed_steps"]) == inter.steps == 5


def test_interact_keeps_its_log_when_the_simulation_diverges(tmp_path):
    from torobo_sim.runner.interact import HeadlessViewer, run_interactive

    def blow_up(t, viewer, sim):
        if t == 6:
            sim.physics.data.ptr.qvel[:] = np.nan

    res = run_interactive("task1", MODEL, tmp_path / "diverged.mcap", steps=20, viewer=HeadlessViewer(), realtime=False,
                          on_step=blow_up)
    log = read_run(res.path, states=False)
    record = log.metadata[schema.INTERRUPTED_METADATA]
    assert res.steps == len(log) == 6 and res.ended.startswith("diverged: ")
    assert record["reason"] == "diverged" and "network step 6" in record["detail"] and record["completed_steps"] == "6"


def test_each_parameter_section_is_built_once_per_episode(monkeypatch):
    from torobo_sim import params
    from torobo_sim.runner.episode import build_episode

    built = {cls.__name__: 0 for cls in params.SECTIONS.values()}
    real = params.Section.__post_init__

    def counting(self):
        built[type(self).__name__] += 1
        real(self)

    monkeypatch.setattr(params.Section, "__post_init__", counting)
    ep = build_episode("task1", MODEL, seed=1, steps=5,
                       overrides={"human.stiffness": 500.0, "regulation.er_scale": 2.0, "sensor.noise_std": 0.01})
    assert built == {name: 1 for name in built}
    assert ep.task.human.stiffness == 500.0 and ep.sim.human.params is ep.task.human
    assert ep.er.params is ep.task.inference and ep.regulator.params is ep.task.regulation
    assert ep.sim.sensors.params is ep.task.sensor
