"""Simulation speed at 500 Hz physics: simulated seconds per wall second (x real time) for
physics only, physics + controller, and physics + controller + human, on one core.

The human pulls with a fixed primitive (B) while the controller holds the centre posture,
so all three paths do real work ("physics" alone has zero torques: the arms drop onto
their joint limits). Medians over repeats; goal >= 50x for the full loop.

The same full loop as the runner steps it (``Simulation.step``: ``ToroboPhysics.step`` and
the task's read-outs), side by side in alternated repeats: in one compiled call per network
step (``env.sim._physics_steps``) and as the Python loop of the same calls
(``allow_compiled = False``); ``compiled_over_python`` is the median of the repeats' ratios.
"""

from __future__ import annotations

import os
import time

import numpy as np

GOAL = 50.0


def _loop(which: str, n_net: int) -> float:
    import mujoco

    from torobo_sim.human.plans import primitive_plan
    from torobo_sim.env.task import default_task
    from torobo_sim.human.scripted import ScriptedHuman
    from torobo_sim.robot import model as rm
    from torobo_sim.robot.controller import held_at_posture

    m = rm.load_model()
    d, ctrl, q = held_at_posture(m)
    human = ScriptedHuman(m, d, default_task().human)  # the human the default task runs
    human.reset()
    plan = primitive_plan("B", n_net)
    step1, step2, step = mujoco.mj_step1, mujoco.mj_step2, mujoco.mj_step
    S = rm.SUBSTEPS
    t0 = time.perf_counter()
    for n in range(n_net):
        if which == "physics":
            for _ in range(S):
                step(m, d)
            continue
        ctrl.set_target(q)
        if which == "physics+controller":
            for k in range(S):
                step1(m, d)
                ctrl.physics_step(k)
                step2(m, d)
        else:
            human.set_intention(plan[n])
            for k in range(S):
                step1(m, d)
                ctrl.physics_step(k)
                human.physics_step(k)
                step2(m, d)
    wall = time.perf_counter() - t0
    if not np.all(np.isfinite(d.qpos)):
        raise RuntimeError(f"bench {which}: simulation diverged")
    return n_net * S * rm.PHYSICS_DT / wall


def _bench_task(n_net: int):
    """The full loops' task: ``n_net`` interaction steps of primitive B, the default task's human."""
    from torobo_sim.env.task import default_task, make_task

    return make_task("bench", ["interaction"] * n_net, ["B"] * n_net, default_task().human)


def _env_loop(n_net: int) -> float:
    """The same full loop through the dm_control Environment (TimeStep wrapping included)."""
    from torobo_sim.env.sim import make_env

    env = make_env(_bench_task(n_net))
    env.reset()
    return _x_real_time(env.step, n_net)


def _x_real_time(step, n_net: int) -> float:
    """``n_net`` network steps of ``step(action)``, the centre posture's action, as a multiple
    of real time."""
    from torobo_sim.robot import model as rm
    from torobo_sim.robot.joints import denormalise

    action = denormalise(np.zeros(4))
    t0 = time.perf_counter()
    for _ in range(n_net):
        step(action)
    return n_net * rm.NETWORK_DT / (time.perf_counter() - t0)


def _simulation_loop(n_net: int, compiled: bool) -> float:
    """The full loop through ``Simulation.step`` (the runner's), compiled or as Python."""
    from torobo_sim.env.sim import Simulation

    sim = Simulation(_bench_task(n_net))
    sim.physics.allow_compiled = compiled
    if sim.physics.compiled() != compiled:
        raise RuntimeError("bench sim: the compiled physics loop is not available here (env/mujoco_c.py)")
    sim.reset()
    return _x_real_time(sim.step, n_net)


def _figures(xs: list) -> dict:
    """One path's repeats (multiples of real time): their median, all of them, and the median as
    physics steps per second."""
    from torobo_sim.robot import model as rm

    return {"x_real_time_median": float(np.median(xs)), "x_real_time_all": [float(x) for x in xs],
            "physics_steps_per_s": float(np.median(xs) / rm.PHYSICS_DT)}


def run(quick: bool = False) -> dict:
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    except (AttributeError, OSError):
        pass
    repeats, n_net = (3, 100) if quick else (7, 300)
    _loop("physics+controller+human", 5)  # warm-up: numba compile/cache load
    results = {}
    for which in ("physics", "physics+controller", "physics+controller+human"):
        results[which] = _figures([_loop(which, n_net) for _ in range(repeats)])
    results["dm_control env step (full loop)"] = _figures([_env_loop(n_net) for _ in range(repeats)])
    _simulation_loop(5, True)  # warm-up: the compiled loop's compile/cache load
    sides = {True: [], False: []}
    for _ in range(repeats):
        for compiled in (True, False):
            sides[compiled].append(_simulation_loop(n_net, compiled))
    for compiled, label in ((True, "Simulation.step, compiled loop"), (False, "Simulation.step, Python loop")):
        results[label] = _figures(sides[compiled])
    results["compiled_over_python"] = float(np.median(np.array(sides[True]) / np.array(sides[False])))
    base = results["physics"]["x_real_time_median"]
    print(f"500 Hz physics, {n_net * 50} physics steps per repeat, median of {repeats}, one core")
    print(f"  {'path':<34}{'x real time':>12}{'physics steps/s':>17}{'vs physics':>12}")
    for which, r in results.items():
        if not isinstance(r, dict):
            continue
        print(f"  {which:<34}{r['x_real_time_median']:>12.1f}{r['physics_steps_per_s']:>17.0f}"
              f"{r['x_real_time_median'] / base:>12.2f}")
    print(f"  Simulation.step, compiled over Python loop: {results['compiled_over_python']:.2f}x "
          f"(median of {repeats} side-by-side ratios)")
    full = results["physics+controller+human"]["x_real_time_median"]
    verdict = "PASS" if full >= GOAL else "BELOW GOAL"
    print(f"  full loop {full:.1f}x real time (goal >= {GOAL:.0f}x): {verdict}")
    results["goal_x_real_time"] = GOAL
    results["meets_goal"] = bool(full >= GOAL)
    return results
