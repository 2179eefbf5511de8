"""torobo_sim: a MuJoCo testbed for predictive-coding physical human-robot interaction.

The Python API (docs/api.md). The names below are imported on first use (module
``__getattr__``), so ``import torobo_sim`` and ``torobo-sim --help`` stay fast:

- runs: ``run_episode`` (what ``torobo-sim run`` does), ``build_episode`` (an ``Episode``: its
  checked parts, nothing written, and the one step every driver runs), ``run_lockstep`` (B
  episodes of one task side by side on one CPU);
- logs: ``read_run`` (a run's MCAP log as numpy columns), ``STEP_FIELDS`` (the log's fields);
- the world: ``load_task`` (a task file, checked once: a ``Task`` with its typed sections,
  ``torobo_sim.params``), ``make_env`` (the dm_control environment),
  ``Simulation`` (the same loop without dm_env);
- the mind: ``load_model`` (a shipped checkpoint), ``ErrorRegression`` (online inference;
  ``BatchedErrorRegression`` steps several in lockstep),
  ``MetaPriorRegulator`` and ``RegulationParams`` (the meta-prior rule);
- Gymnasium: ``TaskEnv``, ``MetaPriorEnv``, ``RegulatorRule`` (``import torobo_sim.gym``
  registers two ids per task file, ``torobo_sim/<Task>-v0`` and ``torobo_sim/MetaPrior-<Task>-v0``);
- ``analyze`` (metrics, report and figures from logs), ``UserError`` (every one-line error).
"""

from importlib import import_module

__version__ = "0.1.0"

# name -> module that defines it
_API = {
    "run_episode": "torobo_sim.runner.closed_loop",
    "build_episode": "torobo_sim.runner.episode",
    "Episode": "torobo_sim.runner.episode",
    "run_lockstep": "torobo_sim.runner.closed_loop",
    "read_run": "torobo_sim.logs.reader",
    "STEP_FIELDS": "torobo_sim.logs.schema",
    "load_task": "torobo_sim.env.task",
    "Task": "torobo_sim.env.task",
    "make_env": "torobo_sim.env.sim",
    "Simulation": "torobo_sim.env.sim",
    "load_model": "torobo_sim.pvrnn.checkpoint",
    "ErrorRegression": "torobo_sim.pvrnn.inference",
    "BatchedErrorRegression": "torobo_sim.pvrnn.inference",
    "MetaPriorRegulator": "torobo_sim.pvrnn.regulator",
    "RegulationParams": "torobo_sim.params",
    "TaskEnv": "torobo_sim.gym",
    "MetaPriorEnv": "torobo_sim.gym",
    "RegulatorRule": "torobo_sim.gym",
    "analyze": "torobo_sim.analysis.pipeline",
    "UserError": "torobo_sim.errors",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str):
    if name in _API:
        value = getattr(import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'torobo_sim' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_API))
