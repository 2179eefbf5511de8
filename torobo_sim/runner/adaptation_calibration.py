"""Online adaptation's constants by rule (docs/calibration.md, "Online adaptation").

On the calibration seed (100, never an evaluation seed): the task given (the rule's is the
novel-primitive task, docs/calibration.md; its whole schedule), every model of its data, policy adaptive, gate
``always`` (the gate that learns most), N and delta at their values fixed a priori (the
parameters' defaults). Candidates (eta, lambda) in the revision's order, the first accepted is
taken: a candidate is accepted when every model's adapted weights are within the "does not
forget" tolerance against its source weights (``motion.quality.forgetting_within``, applied to
each model alone). The rule reads only each run's ``adaptation`` record (the source and the
adapted free-generation quality), never its prediction error: the effect the study measures
plays no part in the choice.

- revision 1: eta in ``ETAS`` at lambda = 1 (no candidate was accepted: the adapted weights
  settle where the anchor balances the data, whatever eta);
- revision 2: lambda in ``ANCHORS``, weakest first, at eta = ``REV2_ETA``.

    .venv/bin/python -m torobo_sim.runner.adaptation_calibration TASK --revision 2 --out runs/calibrate/adaptation

writes ``adaptation_rev<N>.json`` (the record) into ``--out``; the chosen constants then go into
``studies/adaptation.toml`` (every condition's ``set``), with the record copied to
``analysis/calibration/``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from torobo_sim import paths
from torobo_sim.errors import UserError
from torobo_sim.runner.calibration import CAL_SEEDS

SEED = CAL_SEEDS[0]  # the calibration seed (100), never an evaluation seed
POLICY = "adaptive"
GATE = "always"
ETAS = (0.3, 0.1, 0.03, 0.01, 0.003)  # revision 1: eta, at the a-priori lambda = 1
ANCHORS = (3.0, 10.0, 30.0, 100.0, 300.0)  # revision 2: lambda, weakest first
REV2_ETA = 0.003  # revision 2's eta (eta * lambda < 2 up to lambda = 600)
A_PRIORI_ANCHOR = 1.0


def candidates(revision: int) -> list[tuple[float, float]]:
    """The revision's (eta, lambda) in the order they are tried."""
    if revision == 1:
        return [(eta, A_PRIORI_ANCHOR) for eta in ETAS]
    if revision == 2:
        return [(REV2_ETA, lam) for lam in ANCHORS]
    raise UserError(f"adaptation calibration: no revision {revision} (1 or 2)")


def model_verdict(record: dict) -> dict:
    """One run's adaptation record -> the changes (adapted - source) of fit fraction and mean
    row TV, the adapted period, and whether they are within the tolerance."""
    from torobo_sim.motion.quality import forgetting_within

    src, ada = record["source_quality"], record["adapted_quality"]
    fit = float(ada["fit_fraction"]) - float(src["fit_fraction"])
    tv = float(ada["mean_tv"]) - float(src["mean_tv"])
    return {"fit_change": fit, "tv_change": tv, "source_period": int(src["period"]),
            "adapted_period": int(ada["period"]), "weight_drift": float(record["weight_drift"]),
            "updates": int(record["updates"]), "within": forgetting_within(fit, tv, [int(ada["period"])])}


def logged_record(path) -> dict:
    """The ``adaptation`` metadata record of a run's log."""
    from torobo_sim.logs.reader import decode_record, read_run
    from torobo_sim.logs.schema import ADAPTATION_METADATA

    rec = read_run(path, states=False).metadata.get(ADAPTATION_METADATA)
    if not rec:
        raise UserError(f"{path}: log has no '{ADAPTATION_METADATA}' record (was adaptation on?)")
    return decode_record(rec)


def calibrate_adaptation(task_name: str, work, revision: int = 2, models=None) -> dict:
    """Run (or reuse) the rule's runs into ``work``, candidate by candidate until one is
    accepted; returns the rule's record (every candidate tried, each model's verdict, the
    chosen constants or None)."""
    from torobo_sim.env.task import load_task
    from torobo_sim.runner.calibration import run_once

    task = load_task(task_name)
    models = sorted(paths.MODELS_DIR.glob(f"{task.data}_seed*.pt")) if models is None else [Path(m) for m in models]
    if not models:
        raise UserError(f"no models/{task.data}_seed*.pt to calibrate on")
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    steps, tried, chosen = task.total_steps, [], None
    for eta, lam in candidates(revision):
        overrides = {"inference.adapt_gate": GATE, "inference.adapt_lr": float(eta)}
        tag = f"eta{eta:g}"
        if lam != A_PRIORI_ANCHOR:  # revision 1's logs keep their names
            overrides["inference.adapt_anchor"], tag = float(lam), f"{tag}_lambda{lam:g}"
        verdicts = []
        for m in models:
            out = run_once(task, m, POLICY, SEED, steps, work / f"{task.name}_{m.stem}_{GATE}_{tag}_s{SEED}.mcap",
                           overrides)
            verdicts.append({"model": m.stem, "log": out.name, **model_verdict(logged_record(out))})
        accepted = all(v["within"] for v in verdicts)
        tried.append({"eta": float(eta), "anchor": float(lam), "accepted": accepted, "models": verdicts})
        if accepted:
            chosen = {"adapt_lr": float(eta), "adapt_anchor": float(lam)}
            break
    inf = task.inference
    return {"rule": "torobo_sim.runner.adaptation_calibration, motion.quality.forgetting_within; "
                    f"docs/calibration.md, 'Online adaptation' (revision {revision})",
            "revision": revision, "task": task.name, "seed": SEED, "policy": POLICY, "gate": GATE, "steps": steps,
            "fixed": {"adapt_persist": inf.adapt_persist, "adapt_max_step": inf.adapt_max_step},
            "candidates": [list(c) for c in candidates(revision)], "chosen": chosen, "accepted": chosen is not None,
            "tried": tried}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m torobo_sim.runner.adaptation_calibration",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("task", help="the rule's task (docs/calibration.md: the novel-primitive task's file or name)")
    p.add_argument("--revision", type=int, default=2, help="the rule's revision (default: 2, the anchor)")
    p.add_argument("--out", required=True, help="folder of the rule's runs and its record adaptation_rev<N>.json")
    args = p.parse_args(argv)
    try:
        rec = calibrate_adaptation(args.task, args.out, args.revision)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    path = Path(args.out) / f"adaptation_rev{args.revision}.json"
    path.write_text(json.dumps(rec, indent=2) + "\n")
    for t in rec["tried"]:
        print(f"eta {t['eta']:g} lambda {t['anchor']:g}: {'accepted' if t['accepted'] else 'rejected'} "
              + ", ".join(f"{v['model']} dfit {v['fit_change']:+.3f} dTV {v['tv_change']:+.3f} "
                          f"period {v['adapted_period']}" for v in t["models"]))
    print(f"-> {path}")
    return 0 if rec["accepted"] else 1


if __name__ == "__main__":
    sys.exit(main())
