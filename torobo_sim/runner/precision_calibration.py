"""The sensory-precision estimate's constants by rule (docs/calibration.md, "Sensory precision",
revision 2; the rule itself: ``pvrnn.precision.calibration_candidates`` and
``calibration_accepts``).

Stage 1, on the calibration seed (100, never an evaluation seed): every model of the task,
policy fixed-high, the task's ``calibration_steps``, once with ideal sensors and once with the
ONE fault kind the rule may see (``FAULT``: the left elbow's reading stuck from step 0), the
estimate on and used by nothing (``sensor.precision_log``); the rule reads the logged
innovations and torque-implied deviations (``/torobo/precision``) and the phase.

Stage 2, candidate by candidate until one is accepted: the same seed and models, policy
adaptive, ``ACCEPT_STEPS`` steps, ideal sensors under the study's rule (once) and ideal
sensors and ``FAULT`` under the precision-aware rule (``PRECISION_AWARE``, the candidate's
constants); the rule reads each run's w and phase (its low-w shares).

    .venv/bin/python -m torobo_sim.runner.precision_calibration TASK --out runs/calibrate/precision

(the rule calibrates on the default task, ``env.task.default_task()``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from torobo_sim import paths
from torobo_sim.errors import UserError
from torobo_sim.runner.calibration import CAL_SEEDS

SEED = CAL_SEEDS[0]  # the calibration seed (100), never an evaluation seed
POLICY = "fixed-high"
ACCEPT_POLICY = "adaptive"
ACCEPT_STEPS = 600  # stage 2: two blocks of Task 1 (200 free-generation, 400 interaction steps)
FAULT_JOINT = 1  # OBSERVED_JOINTS[1]: the left elbow
FAULT = {"sensor.stuck_joint": FAULT_JOINT, "sensor.stuck_from": 0}
OBSERVE = {"sensor.precision_log": True}
PRECISION_AWARE = {"regulation.precision_weighted": True, "inference.precision_weighted": True}


def logged_estimate(path) -> dict:
    """A run's stage-1 inputs: ``u``, ``d`` (T, 4) from ``/torobo/precision`` and ``free`` (T,)
    from the step rows' phase (all True for a task without free generation)."""
    from torobo_sim.logs.reader import read_precision, read_run
    from torobo_sim.logs.schema import PRECISION_TOPIC

    est = read_precision(path)
    if est is None:
        raise UserError(f"{path}: log has no sensory-precision estimate on {PRECISION_TOPIC}")
    phase = np.asarray(read_run(path, states=False).steps["phase"])
    order = np.argsort(est["step"], kind="stable")
    steps = est["step"][order]
    free = phase[steps] == "free"
    if not free.any():
        free = np.ones(len(steps), bool)
    return {"u": est["innovation"][order], "d": est["torque_deviation"][order], "free": free}


def logged_shares(path) -> dict:
    """A run's stage-2 inputs: its low-w shares (``pvrnn.precision.low_w_shares``) from the step
    rows' w and phase; with the estimate logged, also (recorded, not judged) the medians over
    free-generation steps of the signal the regulator read and of the fault joint's pi."""
    from torobo_sim import regime
    from torobo_sim.logs.reader import read_precision, read_run
    from torobo_sim.pvrnn.precision import low_w_shares

    run = read_run(path, states=False)
    low = ~regime.is_high(np.asarray(run.steps["w"], float), *regime.bounds(run.run["regulation"]))
    free = np.asarray(run.steps["phase"]) == "free"
    out = low_w_shares(low, free)
    out["median_signal_free"] = float(np.median(np.asarray(run.steps["regulator_input"], float)[free]))
    est = read_precision(path)
    if est is not None:
        pis = dict(zip(est["step"].tolist(), est["precision"][:, FAULT_JOINT].tolist()))
        steps = np.asarray(run.steps["step"], int)
        out["median_fault_joint_pi_free"] = float(np.median([pis[int(t)] for t in steps[free]]))
    return out


def _run(task, model, policy, steps, out, overrides) -> Path:
    """One run on the calibration seed (``runner.calibration.run_once``)."""
    from torobo_sim.runner.calibration import run_once

    return run_once(task, model, policy, SEED, steps, out, overrides)


def constants_set(sigma2: float, delta0: float, steps: int) -> dict:
    """The ``[sensor]`` overrides of one set of constants (the estimate logged)."""
    return {**OBSERVE, "sensor.precision_sigma2": float(sigma2), "sensor.precision_delta0": float(delta0),
            "sensor.precision_steps": int(steps)}


def calibrate_precision(task_name: str, work, models=None, steps: int | None = None,
                        accept_steps: int = ACCEPT_STEPS) -> dict:
    """Run (or reuse) both stages' runs into ``work`` and apply the rule; returns its record."""
    from torobo_sim.env.task import load_task
    from torobo_sim.pvrnn.precision import calibration_accepts, calibration_candidates

    task = load_task(task_name)
    models = sorted(paths.MODELS_DIR.glob(f"{task.data}_seed*.pt")) if models is None else [Path(m) for m in models]
    steps = int(steps or task.calibration_steps or task.total_steps)
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    runs = {"ideal": [], "fault": []}
    for kind, overrides in (("ideal", OBSERVE), ("fault", {**OBSERVE, **FAULT})):
        for model in models:
            out = _run(task, model, POLICY, steps, work / f"{task.name}_{model.stem}_{kind}_s{SEED}_{steps}.mcap",
                       overrides)
            runs[kind].append(logged_estimate(out))
    stage1 = calibration_candidates(runs["ideal"], runs["fault"], FAULT_JOINT)
    delta0, n_v = stage1["precision_delta0"], stage1["precision_steps"]
    n = int(accept_steps)
    study = [logged_shares(_run(task, m, ACCEPT_POLICY, n, work / f"{task.name}_{m.stem}_accept_ideal_study_s{SEED}_{n}.mcap",
                                {})) for m in models]
    chosen = None
    for k, cand in enumerate(stage1["candidates"]):
        cand["stage2"] = None
        if not cand["screened"]:
            continue
        consts = constants_set(cand["sigma2"], delta0, n_v)
        shares = {}
        for kind, overrides in (("ideal", {**consts, **PRECISION_AWARE}), ("fault", {**consts, **PRECISION_AWARE, **FAULT})):
            shares[kind] = [logged_shares(_run(task, m, ACCEPT_POLICY, n,
                                               work / f"{task.name}_{m.stem}_accept_{kind}_precision_c{k}_s{SEED}_{n}.mcap",
                                               overrides)) for m in models]
        cand["stage2"] = {"runs": shares, **calibration_accepts(study, shares["ideal"], shares["fault"])}
        if cand["stage2"]["accepted"]:
            chosen = cand
            break
    last = chosen or next((c for c in reversed(stage1["candidates"]) if c["stage2"] is not None), stage1["candidates"][-1])
    return {"rule": "torobo_sim.pvrnn.precision.calibration_candidates, calibration_accepts; docs/calibration.md, "
                    "'Sensory precision' (revision 2)",
            "revision": 2, "task": task.name, "seed": SEED, "policy": POLICY, "steps": steps, "fault": FAULT,
            "accept_policy": ACCEPT_POLICY, "accept_steps": n, "models": [m.stem for m in models],
            "precision_sigma2": last["sigma2"], "precision_delta0": delta0, "precision_steps": n_v,
            "accepted": chosen is not None, "pi_min": last["pi_min"], "v_quantile_ideal": stage1["v_quantile_ideal"],
            "ideal_study_runs": study, "candidates": stage1["candidates"]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m torobo_sim.runner.precision_calibration",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("task")
    p.add_argument("--out", required=True, help="folder of the preliminary runs and the record precision_<task>.json")
    p.add_argument("--steps", type=int, default=None)
    args = p.parse_args(argv)
    try:
        rec = calibrate_precision(args.task, args.out, steps=args.steps)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    path = Path(args.out) / f"precision_{args.task}.json"
    path.write_text(json.dumps(rec, indent=2) + "\n")
    print(json.dumps({k: rec[k] for k in ("precision_sigma2", "precision_delta0", "precision_steps", "accepted",
                                          "pi_min")}))
    print(f"-> {path}")
    return 0 if rec["accepted"] else 1


if __name__ == "__main__":
    sys.exit(main())
