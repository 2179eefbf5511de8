"""Gymnasium environments of torobo_sim, registered when this module is imported.

Two levels (see docs/api.md, "Gymnasium"):

- ``torobo_sim/<Task>-v0`` (``TaskEnv``), one per task file of ``tasks/`` (``TOROBO_SIM_TASKS``:
  another folder), ``<Task>`` its ``[task] name`` with the first letter capitalised: the robot
  under impedance control with the scripted human of the task file. Action: the 4 observed joints' normalised target angles
  (Box [-1, 1]^4). Observation: joint angles, velocities, excess torque, human force.
  Reward: -excess torque (N*m) unless ``reward_fn`` is given.
- ``torobo_sim/MetaPrior-<Task>-v0`` (``MetaPriorEnv``): the same
  world with the PV-RNN and its error regression inside. Action: by default normalised,
  Box [-1, 1] mapped affinely onto log w of the next step in [log w_L, log w_H]
  (``action="log_w"``: log w itself). Observation: what the study's regulator sees (E_r, the newest step's
  reconstruction error, the raw KL per layer, the current w). Reward:
  -(excess torque) - lambda * prediction error, lambda = ``pred_error_weight`` (100 N*m).

Both levels: ``dtype=np.float32`` for float32 spaces; ``render_mode`` "rgb_array" or "human"
(the robot, the force arrows and, at the meta-prior level, the regime border; ``gym.render``);
``metadata["render_fps"]`` 10, the network rate; the first environment of a process says
"compiling kernels (once, about N s)" where numba's cache lacks them (``gym.kernels``).
``model="pfsm_seed0"`` finds the shipped checkpoint from any folder (``resolve_model``).

    import gymnasium, torobo_sim.gym
    env = gymnasium.make(torobo_sim.gym.env_ids()[-1], max_steps=300)  # the last task's MetaPrior env
"""

from __future__ import annotations

import gymnasium

from torobo_sim.gym.meta_prior_env import PRED_ERROR_WEIGHT, MetaPriorEnv, RegulatorRule, resolve_model  # noqa: F401
from torobo_sim.gym.task_env import TaskEnv  # noqa: F401

def env_ids() -> list[str]:
    """The registered ids of the task files in ``paths.tasks_dir()``, robot level first."""
    return _ids(_tasks())


def _ids(tasks) -> list[str]:
    names = [t.gym_name for t in tasks]
    return [f"torobo_sim/{n}-v0" for n in names] + [f"torobo_sim/MetaPrior-{n}-v0" for n in names]


def _tasks():
    from torobo_sim.env.task import load_task, task_files

    return [load_task(f) for f in task_files()]


def register_tasks() -> list[str]:
    """Register both levels of every task file in ``paths.tasks_dir()`` (the ids derive from
    ``[task] name``: ``Task.gym_name``); ids already registered are kept. Returns the ids."""
    tasks = _tasks()
    for task in tasks:
        for env_id, entry in ((f"torobo_sim/{task.gym_name}-v0", "torobo_sim.gym.task_env:TaskEnv"),
                              (f"torobo_sim/MetaPrior-{task.gym_name}-v0", "torobo_sim.gym.meta_prior_env:MetaPriorEnv")):
            if env_id not in gymnasium.registry:
                gymnasium.register(id=env_id, entry_point=entry, kwargs={"task": task.path})
    return _ids(tasks)


register_tasks()
