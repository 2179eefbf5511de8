"""The dm_control task loop: specs, schedule, human phases, determinism, divergence."""

import dataclasses

import numpy as np
import pytest

from torobo_sim.runner.kinesthetic import record
from torobo_sim.env.task import load_task
from torobo_sim.env.sim import Simulation, SimulationDiverged, make_env
from torobo_sim.errors import UserError
from torobo_sim.motion.primitives import NAMES
from torobo_sim.paths import TASKS_DIR
from torobo_sim.robot.joints import denormalise

CENTRE = denormalise(np.zeros(4))


def _short(name, n):
    p = load_task(TASKS_DIR / f"{name}.toml")
    return dataclasses.replace(p, phases=p.phases[:n], primitives=p.primitives[:n])


def _rollout(env, n, actions=None):
    ts = env.reset()
    out = [ts.observation]
    for t in range(n):
        ts = env.step(CENTRE if actions is None else actions[t])
        out.append(ts.observation)
    return out, ts


def test_specs_and_observation_shapes():
    env = make_env(_short("task1", 3))
    assert env.action_spec().shape == (4,)
    obs, ts = _rollout(env, 3)
    o = obs[-1]
    assert o["q_obs"].shape == (4,) and np.shape(o["excess_torque"]) == ()
    assert o["human_force"].shape == (2,) and o["human_force_vec"].shape == (2, 3)
    assert o["hand_pos"].shape == (2, 3)
    assert ts.last()  # the protocol's 3 steps are the episode
    assert env.physics.data.time == pytest.approx(0.3)  # 3 network steps = 150 physics steps


def test_schedule_free_then_interaction_with_human_force():
    env = make_env(_short("task1", 130))
    assert env.task.schedule(0) == ("free", "") and env.task.schedule(100) == ("interaction", "A")
    obs, _ = _rollout(env, 130)
    free = obs[1:101]
    inter = obs[111:131]
    assert max(o["human_force"].max() for o in free) == 0.0
    assert max(o["excess_torque"] for o in free) < 0.1
    assert min(o["human_force"].min() for o in inter) > 1.0
    assert np.mean([o["excess_torque"] for o in inter]) > 5.0


def test_task3_schedule_names_the_human_primitive():
    env = make_env(_short("task3", 200))
    labels = {env.task.schedule(t)[1] for t in range(200)}
    assert labels <= set(NAMES) and len(labels) >= 2
    assert env.task.schedule(10_000) == ("free", "")


@pytest.mark.parametrize("task", ["task1", "task3"])
def test_same_seed_same_trajectory(task):
    n = 140 if task == "task1" else 60
    rng = np.random.default_rng(0)
    actions = CENTRE + 0.2 * rng.standard_normal((n, 4))
    a, _ = _rollout(make_env(_short(task, n), human_seed=5), n, actions)
    b, _ = _rollout(make_env(_short(task, n), human_seed=5), n, actions)
    for oa, ob in zip(a, b):
        for k in oa:
            assert np.array_equal(oa[k], ob[k]), k
    if task == "task3":
        c, _ = _rollout(make_env(_short(task, n), human_seed=6), n, actions)
        assert not np.allclose(a[-1]["q_obs"], c[-1]["q_obs"])


def test_kinesthetic_recording_is_deterministic_and_moves_the_arm():
    a, meta = record(seed=3, steps=60)
    b, _ = record(seed=3, steps=60)
    c, _ = record(seed=4, steps=60)
    assert np.array_equal(a["x"], b["x"]) and not np.array_equal(a["x"], c["x"])
    assert a["x"].shape == (60, 4) and a["x"].dtype == np.float32
    assert a["x"].std(axis=0).min() > 0.1  # the human moved every observed joint
    corr = [np.corrcoef(a["x"][:, i], a["x_intended"][:, i])[0, 1] for i in range(4)]
    assert min(corr) > 0.5, corr
    with pytest.raises(UserError):
        record(seed=3, steps=0)


def test_divergence_raises_naming_the_step():
    sim = Simulation(_short("task1", 10))
    sim.reset()
    sim.step(CENTRE)
    sim.physics.data.qvel[5] = np.nan
    with pytest.raises(SimulationDiverged, match="network step 1"):
        sim.step(CENTRE)
    assert issubclass(SimulationDiverged, UserError)
    sim.reset()
    with pytest.raises(SimulationDiverged, match="non-finite target"):
        sim.step(np.array([np.nan, 0, 0, 0]))


def test_simulation_facade():
    sim = Simulation(_short("task1", 5))
    o = sim.reset()
    assert o.step == 0 and o.excess_torque == 0.0
    o = sim.step(CENTRE)
    assert o.step == 1 and o.time == pytest.approx(0.1)
    names, pos, quat = sim.link_poses()
    assert len(names) == pos.shape[0] and sim.geometry()
    assert sim.network_hz == 10 and sim.physics_hz == 500


# --- the compiled physics loop (ToroboPhysics.step, env/mujoco_c.py) --------------------------
def _held_and_pulled(n_free=3, n_pull=12):
    """Task 1's human, free for ``n_free`` network steps, then pulling (primitive A)."""
    from torobo_sim.env.task import make_task

    base = load_task(TASKS_DIR / "task1.toml")
    return make_task("loop", ["free"] * n_free + ["interaction"] * n_pull, [""] * n_free + ["A"] * n_pull, base.human)


def _state(sim, o):
    d = sim.physics.data
    return np.concatenate([o.q, o.qdot, [o.excess_torque], o.human_force_vec.ravel(), o.hand_pos.ravel(),
                           d.qpos, d.qvel, d.ctrl, d.xfrc_applied.ravel(), [d.time]])


def test_the_compiled_physics_loop_gives_the_python_loops_bits():
    from torobo_sim.env import mujoco_c

    if not mujoco_c.AVAILABLE:
        pytest.skip("MuJoCo's C library was not found beside the mujoco package")
    runs = []
    for compiled in (True, False):
        sim = Simulation(_held_and_pulled())
        sim.physics.allow_compiled = compiled
        assert sim.physics.compiled() is compiled
        o = sim.reset()
        states = []
        for t in range(15):
            o = sim.step(CENTRE + 0.2 * np.sin(0.3 * t))
            states.append(_state(sim, o))
        runs.append(np.array(states))
    assert np.abs(runs[0][3:, 9:15]).max() > 1.0  # the human pulled with some newtons
    assert np.array_equal(runs[0], runs[1])


def test_the_compiled_loop_reports_faults_as_the_python_loop_does():
    messages = []
    for compiled in (True, False):
        got = []
        for plant in (lambda s: s.task.controller.kp.__setitem__(0, np.nan),     # non-finite torque
                      lambda s: s.physics.data.qpos.__setitem__(7, 3.0)):         # a joint far out of range
            sim = Simulation(_held_and_pulled())
            sim.physics.allow_compiled = compiled
            sim.reset()
            sim.step(CENTRE)
            plant(sim)
            with pytest.raises(SimulationDiverged) as e:
                sim.step(CENTRE)
            got.append(str(e.value))
        messages.append(got)
    assert "network step 1, physics step 1 of 50" in messages[0][0] and "motor torque" in messages[0][0]
    assert "beyond its range" in messages[0][1]
    assert messages[0] == messages[1]


def test_a_python_human_or_a_patched_step_runs_the_python_loop():
    """An injected human (``interact``'s, an operator's), or a ``physics_step`` replaced on an
    instance or a class, must run as written, not as the compiled kernel."""
    from torobo_sim.env import mujoco_c
    from torobo_sim.human.scripted import ScriptedHuman

    sim = Simulation(_held_and_pulled())
    assert sim.physics.compiled() is mujoco_c.AVAILABLE
    seen = []
    real = sim.human.physics_step
    sim.human.physics_step = lambda k: (seen.append(k), real(k))
    assert not sim.physics.compiled()
    sim.reset()
    sim.step(CENTRE)
    assert seen == list(range(50))
    del sim.human.physics_step
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ScriptedHuman, "physics_step", lambda self, k: None)
        assert not sim.physics.compiled()


def test_the_arena_stays_far_from_overflow():
    """The compiled loop calls MuJoCo without the bindings' error guard, where an arena overflow
    would end the process (``env/mujoco_c.py``): a pulled episode's peak use stays under 1 %."""
    from torobo_sim.env.mujoco_c import arena_headroom

    sim = Simulation(_held_and_pulled())
    o = sim.reset()
    for t in range(15):
        o = sim.step(CENTRE + 0.4 * np.sin(0.5 * t))
    assert arena_headroom(sim.physics.data.ptr) > 0.99
