"""Free-generation quality of motion against the PFSM: of a model's generation (the bar of
docs/pvrnn.md, "Free-generation quality"), or of the motion a robot executed.

Generate from the prior with no observations (z sampled from the prior, seeded), then:

1. period: the first autocorrelation peak of the output in [10, 40] steps must be 20 +/- 2;
2. segmentation: greedy, cycle by cycle, each cycle's length L in 18..22 and its primitive
   chosen to minimise the distance between the segment (resampled to PERIOD steps) and the
   primitive's cycle; the start offset is the one in 0..19 that fits the first 10 cycles best;
3. classification of each cycle with ``primitives.classify_cycle`` (on the resampled cycle);
   ``fit``: the fraction of cycles whose relative error ||seg - prim|| / ||prim|| is < 0.5;
4. transitions: counts of consecutive cycles; per-row total-variation distance between the
   generated and the PFSM transition probabilities, and the fraction of forbidden transitions.

The bar (``passes``): period in [18, 22], every primitive appears, fit >= 0.8, forbidden
fraction <= 0.1, mean row TV <= 0.25.
"""

from __future__ import annotations

import numpy as np

from torobo_sim.motion import primitives as P

BAR = {"period_tol": 2, "min_fit": 0.8, "max_forbidden": 0.1, "max_mean_tv": 0.25}
CYCLE_LENGTHS = range(P.PERIOD - 2, P.PERIOD + 3)
_CYCLES = np.stack([P.primitive_cycle(n) for n in P.NAMES])  # (4, PERIOD, 4)


def autocorrelation_period(x: np.ndarray, lo: int = 10, hi: int = 40) -> int:
    """Lag of the highest autocorrelation (summed over dims) in [lo, hi]."""
    x = x - x.mean(0)
    ac = np.array([np.sum(x[:-k] * x[k:]) / (len(x) - k) for k in range(lo, hi + 1)])
    return int(lo + np.argmax(ac))


def _resample(seg: np.ndarray) -> np.ndarray:
    src = np.linspace(0.0, 1.0, len(seg), endpoint=False)
    dst = np.arange(P.PERIOD) / P.PERIOD
    return np.stack([np.interp(dst, src, seg[:, j]) for j in range(seg.shape[1])], -1)


def _best_cycle(x: np.ndarray, s: int):
    best = None
    for L in CYCLE_LENGTHS:
        if s + L > len(x):
            continue
        r = _resample(x[s:s + L])
        d = np.linalg.norm(r - _CYCLES, axis=(1, 2))
        k = int(np.argmin(d))
        if best is None or d[k] < best[0]:
            best = (float(d[k]), L, r)
    return best


def segment_cycles(x: np.ndarray):
    """Greedy segmentation -> (resampled cycles (n, PERIOD, 4), lengths (n,), distances (n,))."""
    def run(offset, max_cycles=None):
        s, out = offset, []
        while True:
            b = _best_cycle(x, s)
            if b is None or (max_cycles and len(out) >= max_cycles):
                return out
            out.append(b)
            s += b[1]
    offset = min(range(P.PERIOD), key=lambda o: sum(b[0] for b in run(o, 10)))
    segs = run(offset)
    return (np.stack([b[2] for b in segs]), np.array([b[1] for b in segs]), np.array([b[0] for b in segs]))


def classify_cycles(x: np.ndarray):
    """``segment_cycles`` of x, each cycle classified: (labels, lengths, relative errors
    ||seg - prim|| / ||prim|| against the primitive it is classified as)."""
    cycles, lengths, dist = segment_cycles(x)
    labels = [P.classify_cycle(c) for c in cycles]
    norms = np.linalg.norm(_CYCLES, axis=(1, 2))
    return labels, lengths, dist / norms[[P.NAMES.index(n) for n in labels]]


def fit_fraction(rel: np.ndarray) -> float:
    """The fraction of cycles whose relative error is below 0.5."""
    return float(np.mean(np.asarray(rel) < 0.5))


def transition_stats(labels: list[str]) -> dict:
    """Generated transition matrix vs the PFSM: row TVs, mean TV, forbidden fraction."""
    return transition_stats_from_counts(P.count_transitions(np.array(labels)))


def transition_stats_from_counts(counts: np.ndarray) -> dict:
    """``transition_stats`` of a transition count matrix (4, 4) (e.g. summed over segments)."""
    C = np.asarray(counts, dtype=float)
    T = P.transition_matrix()
    rows = C.sum(1, keepdims=True)
    G = np.divide(C, rows, out=np.zeros_like(C), where=rows > 0)
    tv = 0.5 * np.abs(G - T).sum(1)
    forbidden = float(C[T == 0].sum() / max(C.sum(), 1))
    observed = rows[:, 0] > 0
    return {"counts": C.astype(int).tolist(), "row_tv": [round(float(v), 4) for v in tv],
            "mean_tv": float(tv[observed].mean()) if observed.any() else 1.0,
            "forbidden_fraction": forbidden}


def evaluate_output(x: np.ndarray) -> dict:
    """Quality numbers of a generated output sequence x (T, 4)."""
    period = autocorrelation_period(x)
    labels, lengths, rel = classify_cycles(x)
    fit = fit_fraction(rel)
    tr = transition_stats(labels)
    counts = {n: labels.count(n) for n in P.NAMES}
    passes = bool(
        abs(period - P.PERIOD) <= BAR["period_tol"] and all(counts.values()) and fit >= BAR["min_fit"]
        and tr["forbidden_fraction"] <= BAR["max_forbidden"] and tr["mean_tv"] <= BAR["max_mean_tv"]
    )
    return {"period": period, "n_cycles": len(labels), "mean_cycle_length": float(lengths.mean()),
            "primitive_counts": counts, "fit_fraction": fit, "mean_relative_error": float(rel.mean()),
            **tr, "passes": passes, "bar": BAR}


def evaluate_model(model, n_steps: int = 2000, seed: int = 0, washout: int = 0) -> dict:
    """Generate ``n_steps`` from the prior (seeded, z sampled) and evaluate; ``seed`` is recorded."""
    g = model.generate(n_steps + washout, seed=seed)
    res = evaluate_output(g["x_bar"][washout:])
    res.update({"n_steps": n_steps, "seed": seed, "washout": washout})
    return res


# "Does not forget" (docs/calibration.md, "Online adaptation"; written before any run with
# adaptation on): the adapted weights' quality against the source weights', change = adapted -
# source. The online-adaptation study applies it to the mean paired change across models, the
# learning-rate rule to every model on its own.
FORGET_MIN_FIT_CHANGE = -0.10  # the fit fraction may fall by less than 0.10
FORGET_MAX_TV_CHANGE = 0.10    # the mean row TV may rise by less than 0.10
FORGET_PERIOD_TOL = BAR["period_tol"]  # the adapted period within PERIOD +/- 2 (the bar's own)


def forgetting_within(fit_change: float, tv_change: float, periods) -> bool:
    """True when weights adapted online have not forgotten:
    d_fit > -0.10 and d_TV < +0.10 and |period - PERIOD| <= 2 for every adapted period,
    with d_fit, d_TV the adapted minus the source model's fit fraction and mean row TV."""
    return bool(fit_change is not None and np.isfinite(fit_change) and fit_change > FORGET_MIN_FIT_CHANGE
                and np.isfinite(tv_change) and tv_change < FORGET_MAX_TV_CHANGE
                and all(abs(int(p) - P.PERIOD) <= FORGET_PERIOD_TOL for p in periods))
