"""Error regression's measured behaviour for docs/pvrnn.md: how its iterations and learning
rate trade fit against cost, and the error scale of the shipped models without a human.

``torobo-sim characterize er`` runs both (about a minute and a half, no physics: the
observations are rendered primitives fed to ``ErrorRegression`` directly) and writes
``docs/pvrnn/er_characterization.json`` with the sha256 of every input it read (``INPUTS``);
``torobo-sim docs`` renders the tables (block ``er-characterization``) and
``tests/test_characterize.py`` fails when an input changed since.

The two protocols (fixed here, in code; every draw from ``SEED``):

- **Settings.** The model ``SETTINGS_MODEL`` sees ``PFSM_CYCLES`` PFSM cycles (100 steps), then
  a person imposes cycles in the order ``IMPOSED`` (C -> A, A -> D and D -> C are all
  transitions the PFSM forbids) for 200 steps. For each (iterations, lr) of ``ITERATIONS`` x
  ``LEARNING_RATES``, one run at w = 1 and one at w = 0.01: the mean E_r (the window's mean
  reconstruction error) and the mean absolute error of the one-step prediction over steps
  100-299. The cost of a step is proportional to the iterations (``bench pvrnn`` times one).
- **Error scale.** Every shipped PFSM model sees 15 PFSM cycles (300 steps) with the task
  files' ER settings; E_r's median and 10th-90th percentiles over steps 100-299, at w = 1 and
  w = 0.01.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from torobo_sim.fileio import sha256_file
from torobo_sim.motion.primitives import render_cycles, sample_pfsm
from torobo_sim.params import InferenceParams
from torobo_sim.paths import MODELS_DIR, ROOT

OUT = ROOT / "docs" / "pvrnn" / "er_characterization.json"
SEED = 0
SETTINGS_MODEL = "pfsm_seed0.pt"
SCALE_MODELS = ("pfsm_seed0.pt", "pfsm_seed1.pt", "pfsm_seed2.pt", "pfsm_seed3.pt")
PFSM_CYCLES = 5                      # 100 steps of the PFSM before the imposed cycles
IMPOSED = ("C", "A", "D") * 3 + ("C",)  # 10 cycles, 200 steps, every transition forbidden
ITERATIONS = (10, 20, 30, 50)
LEARNING_RATES = (0.01, 0.03, 0.1)
META_PRIORS = (1.0, 0.01)
WINDOW = 100
DEFAULT = {"iterations": 30, "lr": 0.03}  # the shipped task files' [inference]
SCORED = slice(100, 300)             # the steps every figure is taken over
INPUTS = tuple(f"models/{m}" for m in SCALE_MODELS) + (
    "torobo_sim/pvrnn/characterize.py", "torobo_sim/pvrnn/inference.py", "torobo_sim/pvrnn/fast.py",
    "torobo_sim/pvrnn/simd.py", "torobo_sim/pvrnn/libm_exp.py", "torobo_sim/pvrnn/model.py",
    "torobo_sim/motion/primitives.py")


def input_hashes(root: Path = ROOT) -> dict[str, str]:
    """sha256 of each of ``INPUTS`` as it is now."""
    return {p: sha256_file(root / p) for p in INPUTS}


def _run(model, x: np.ndarray, w: float, iterations: int, lr: float) -> tuple[np.ndarray, np.ndarray]:
    """ER over ``x`` (T, 4) at meta-prior ``w``: per step E_r and the one-step prediction's
    mean absolute error against the next observation (NaN at the last step)."""
    from torobo_sim.pvrnn.inference import ErrorRegression

    er = ErrorRegression(model, InferenceParams(window=WINDOW, iterations=iterations, lr=lr), seed=SEED)
    e_r, mae = np.full(len(x), np.nan), np.full(len(x), np.nan)
    for t in range(len(x)):
        res = er.step(x[t], w)
        e_r[t] = res.recon_error_avg
        if t + 1 < len(x):
            mae[t] = float(np.abs(res.prediction[0] - x[t + 1]).mean())
    return e_r, mae


def settings_sequence() -> np.ndarray:
    """The settings protocol's 300 observations (module docstring)."""
    rng = np.random.default_rng(SEED)
    return render_cycles(sample_pfsm(PFSM_CYCLES, rng) + list(IMPOSED))


def settings(model) -> list[dict]:
    """One row per (iterations, lr): mean E_r and prediction MAE over ``SCORED`` per w."""
    x = settings_sequence()
    rows = []
    for it in ITERATIONS:
        for lr in LEARNING_RATES:
            row = {"iterations": it, "lr": lr}
            for w in META_PRIORS:
                e_r, mae = _run(model, x, w, it, lr)
                row[f"w={w:g}"] = {"e_r": float(np.nanmean(e_r[SCORED])), "pred_mae": float(np.nanmean(mae[SCORED]))}
            rows.append(row)
    return rows


def error_scale(models: dict) -> dict:
    """Per model: E_r's median, p10 and p90 over ``SCORED`` of 300 unperturbed PFSM steps, per w."""
    x = render_cycles(sample_pfsm(15, np.random.default_rng(SEED)))
    out = {}
    for name, model in models.items():
        out[name] = {}
        for w in META_PRIORS:
            e_r, _ = _run(model, x, w, DEFAULT["iterations"], DEFAULT["lr"])
            p10, med, p90 = np.percentile(e_r[SCORED], [10, 50, 90])
            out[name][f"w={w:g}"] = {"median": float(med), "p10": float(p10), "p90": float(p90)}
    return out


def characterize() -> dict:
    """Both protocols, with the inputs' hashes."""
    from torobo_sim.pvrnn.checkpoint import load_model

    models = {m.removesuffix(".pt"): load_model(MODELS_DIR / m)[0] for m in SCALE_MODELS}
    return {"inputs": input_hashes(), "seed": SEED, "default": DEFAULT, "window": WINDOW,
            "settings_model": SETTINGS_MODEL.removesuffix(".pt"), "imposed": "".join(IMPOSED),
            "settings": settings(models[SETTINGS_MODEL.removesuffix(".pt")]), "error_scale": error_scale(models)}
