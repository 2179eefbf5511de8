"""One Task 3 training recording by kinesthetic teaching.

The robot runs gravity (and bias) compensation only on the observed joints (Kp = Kd = 0;
the other joints hold their posture) while the less-constrained scripted human (seed S)
moves both arms. Saved as .npz: ``x`` (T, 4) float32 normalised observed angles after
each network step, ``q`` (T, 4) rad, ``x_intended`` (T, 4) the human's intention,
``labels`` (T,) the primitive the human was performing, ``human_force`` (T, 2) N per wrist,
``seed``, ``steps``, and ``meta`` (a JSON string).
"""

from __future__ import annotations

import json

import numpy as np

from torobo_sim.errors import UserError

# A firmer grip than the task default (400 N/m, 60 N): the passive arm must follow the
# human closely for the recording to resemble the intended movement.
DEFAULT_HUMAN = {"stiffness": 2000.0, "damping": 100.0, "max_force": 100.0}
# The longest recording (network steps at 10 Hz): 100,000 steps are 2.8 hours of teaching and
# about 10 MB of arrays; the shipped recordings have 2,000. Checked before any allocation.
MAX_STEPS = 100_000


def check_steps(steps: int) -> int:
    """UserError unless 1 <= steps <= MAX_STEPS."""
    if not 1 <= steps <= MAX_STEPS:
        raise UserError(f"steps {steps}: expected 1..{MAX_STEPS:,} network steps")
    return int(steps)


def record(seed: int, steps: int, human: dict | None = None):
    """Run the recording; returns (the dict of arrays, meta)."""
    from torobo_sim import __version__
    from torobo_sim.env.sim import Simulation
    from torobo_sim.env.task import make_task
    from torobo_sim.human.plans import LESS_CONSTRAINED
    from torobo_sim.params import HumanParams
    from torobo_sim.robot.joints import OBSERVED_JOINTS, normalise

    check_steps(steps)
    hp = dict(DEFAULT_HUMAN, **(human or {}), seed=int(seed))
    protocol = make_task("kinesthetic", ["interaction"] * steps, [LESS_CONSTRAINED] * steps,
                         HumanParams.check(hp, "record-kinesthetic: "), description="kinesthetic teaching, less-constrained human")
    sim = Simulation(protocol, human_seed=seed, kinesthetic=True)
    obs = sim.reset()
    q = np.zeros((steps, 4))
    force = np.zeros((steps, 2))
    for t in range(steps):
        obs = sim.step(obs.q)
        q[t] = obs.q
        force[t] = obs.human_force
    meta = {"kind": "kinesthetic", "seed": int(seed), "steps": int(steps), "human": hp,
            "observed_joints": list(OBSERVED_JOINTS), "network_hz": sim.network_hz,
            "physics_hz": sim.physics_hz, "controller": "gravity/bias compensation only on observed joints",
            "version": __version__, "mean_human_force_N": float(force.mean())}
    return {"x": normalise(q).astype(np.float32), "q": q, "x_intended": sim.task.plan.astype(np.float32),
            "labels": np.asarray(sim.task.labels, dtype="U1"), "human_force": force.astype(np.float32),
            "seed": np.int64(seed), "steps": np.int64(steps)}, meta


def save(out, arrays: dict, meta: dict) -> None:
    """Write a recording to the .npz ``out`` (atomically)."""
    from torobo_sim.fileio import atomic_write

    with atomic_write(out) as f:
        np.savez(f, meta=np.array(json.dumps(meta)), **arrays)
