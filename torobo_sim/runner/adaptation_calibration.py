"""Online adaptation's learning rate eta by rule (docs/calibration.md, "Online adaptation").

On the calibration seed (100, never an evaluation seed): the novel-primitive task
(``tasks/novel_primitive.toml``, its whole schedule), every PFSM model, policy adaptive, gate
``always`` (the gate that learns most), N, delta and lambda at their values fixed a priori (the
parameters' defaults). For eta in ``ETAS``, largest first, the first accepted is taken: eta is
accepted when every model's adapted weights are within the "does not forget" tolerance against
its source weights (``motion.quality.forgetting_within``, applied to each model alone). The rule
reads only each run's ``adaptation`` record (the source and the adapted free-generation
quality), never its prediction error: the effect the study measures plays no part in the choice.

    .venv/bin/python -m torobo_sim.runner.adaptation_calibration --out runs/calibrate/adaptation

writes ``adaptation_eta.json`` (the record) into ``--out``; the chosen eta then goes into
``studies/adaptation.toml`` (every condition's ``set``) and docs/calibration.md by hand, with
the record copied to ``analysis/calibration/``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from torobo_sim import paths
from torobo_sim.errors import UserError

SEED = 100
TASK = "novel_primitive"
POLICY = "adaptive"
GATE = "always"
ETAS = (0.3, 0.1, 0.03, 0.01, 0.003)  # tried in this order; the first accepted is taken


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


def calibrate_adaptation(work, models=None, etas=ETAS) -> dict:
    """Run (or reuse) the rule's runs into ``work``, eta by eta until one is accepted; returns
    the rule's record (every eta tried, each model's verdict, the chosen eta or None)."""
    from torobo_sim.env.task import load_task
    from torobo_sim.runner.calibration import run_once

    task = load_task(TASK)
    models = sorted(paths.MODELS_DIR.glob(f"{task.data}_seed*.pt")) if models is None else [Path(m) for m in models]
    if not models:
        raise UserError(f"no models/{task.data}_seed*.pt to calibrate on")
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    steps, tried, chosen = task.total_steps, [], None
    for eta in etas:
        overrides = {"inference.adapt_gate": GATE, "inference.adapt_lr": float(eta)}
        verdicts = []
        for m in models:
            out = run_once(task, m, POLICY, SEED, steps, work / f"{task.name}_{m.stem}_{GATE}_eta{eta:g}_s{SEED}.mcap",
                           overrides)
            verdicts.append({"model": m.stem, "log": out.name, **model_verdict(logged_record(out))})
        accepted = all(v["within"] for v in verdicts)
        tried.append({"eta": float(eta), "accepted": accepted, "models": verdicts})
        if accepted:
            chosen = float(eta)
            break
    inf = task.inference
    return {"rule": "torobo_sim.runner.adaptation_calibration, motion.quality.forgetting_within; "
                    "docs/calibration.md, 'Online adaptation'",
            "task": task.name, "seed": SEED, "policy": POLICY, "gate": GATE, "steps": steps,
            "fixed": {"adapt_persist": inf.adapt_persist, "adapt_max_step": inf.adapt_max_step,
                      "adapt_anchor": inf.adapt_anchor},
            "etas": [float(e) for e in etas], "adapt_lr": chosen, "accepted": chosen is not None, "tried": tried}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m torobo_sim.runner.adaptation_calibration",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="folder of the rule's runs and its record adaptation_eta.json")
    args = p.parse_args(argv)
    try:
        rec = calibrate_adaptation(args.out)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    path = Path(args.out) / "adaptation_eta.json"
    path.write_text(json.dumps(rec, indent=2) + "\n")
    for t in rec["tried"]:
        print(f"eta {t['eta']:g}: {'accepted' if t['accepted'] else 'rejected'} "
              + ", ".join(f"{v['model']} dfit {v['fit_change']:+.3f} dTV {v['tv_change']:+.3f} "
                          f"period {v['adapted_period']}" for v in t["models"]))
    print(f"-> {path}")
    return 0 if rec["accepted"] else 1


if __name__ == "__main__":
    sys.exit(main())
