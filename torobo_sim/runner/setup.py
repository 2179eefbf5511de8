"""The checks and pieces every loop that runs a model through a task starts with (used by
``runner.interact``; ``runner.closed_loop`` does the same inline): the task file and a
checkpoint trained on that task's data, and the ER and regulator the task file configures."""

from __future__ import annotations

from pathlib import Path

from torobo_sim.errors import UserError


def task_and_model(task, model_path):
    """(task file, protocol, model, checkpoint meta); UserError for an unknown task, a
    missing or unreadable checkpoint, or one trained on the wrong data."""
    from torobo_sim.env.protocol import load_protocol
    from torobo_sim.pvrnn.checkpoint import load_model
    from torobo_sim.runner.closed_loop import resolve_task

    task_file = resolve_task(task)
    protocol = load_protocol(task_file)
    model_path = Path(model_path)
    model, meta = load_model(model_path)
    if meta.get("data") != protocol.data:
        raise UserError(f"{model_path}: checkpoint was trained on {meta.get('data')!r} data, "
                        f"but {protocol.name} needs a model trained on {protocol.data!r}")
    return task_file, protocol, model, meta


def check_policy_and_seed(policy: str, seed: int) -> None:
    from torobo_sim.pvrnn.regulator import POLICIES

    if int(seed) < 0:
        raise UserError(f"--seed {seed}: must be a non-negative integer")
    if policy not in POLICIES:
        raise UserError(f"unknown policy {policy!r}: expected one of {', '.join(POLICIES)}")


def inference_and_regulator(protocol, model, policy: str, seeds: dict):
    """The task file's ER (``[inference]``, seeded by ``seeds['inference']``) and meta-prior
    regulator (``[regulation]``, ``seeds['regulator']``)."""
    from torobo_sim.pvrnn.inference import ErrorRegression
    from torobo_sim.pvrnn.regulator import MetaPriorRegulator, RegulationParams

    er = ErrorRegression(model, window=int(protocol.inference["window"]),
                         iterations=int(protocol.inference["iterations"]),
                         lr=float(protocol.inference["lr"]), seed=seeds["inference"])
    regulator = MetaPriorRegulator(RegulationParams(**protocol.regulation), policy=policy, seed=seeds["regulator"])
    return er, regulator
