"""Latent organisation (docs/method.md, section 7): kernel PCA of one model's deterministic states
and of its outputs; the tasks whose models are trained on the same data share one embedding
(the study's Tasks 1 and 2, on PFSM models), a task on other data has its own (Task 3)."""

from __future__ import annotations

import numpy as np

from torobo_sim.analysis import samples
from torobo_sim.analysis.inputs import ensure_states
from torobo_sim.analysis.kpca import SEED, DegenerateSamples, Embedding


def groups(runs) -> list[tuple[str, ...]]:
    """The KPCA groups of the runs' tasks: the tasks whose runs' models were trained on the same
    data (``model_data`` of the run metadata), by name, one group per data set in the order
    of its first task."""
    by_data = {}
    for r in sorted(runs, key=lambda r: r.task):
        tasks = by_data.setdefault(r.model_data, [])
        if r.task not in tasks:
            tasks.append(r.task)
    return sorted((tuple(t) for t in by_data.values()), key=lambda g: g[0])
OUTPUT_FIELD = "x_pred"  # the network's output: the prior's one-step prediction (the robot's target)


def group_name(group) -> str:
    return "+".join(group)


def _states_rows(run) -> np.ndarray | None:
    """d_l1 ⊕ d_l2 per step row of the log (aligned by step index); None if not logged."""
    st = ensure_states(run)
    if not st or len(st.get("step", [])) == 0:
        return None
    pos = {int(s): i for i, s in enumerate(st["step"])}
    idx = [pos.get(int(s), -1) for s in run.log.steps["step"]]
    if min(idx) < 0:
        return None
    return np.hstack([st["d_l1"], st["d_l2"]])[idx]


def pick_runs(runs, group):
    """The model whose adaptive runs cover the most of the group's tasks (first by name),
    and those runs in task order. Falls back to any policy when no adaptive run exists."""
    pool = [r for r in runs if r.task in group and r.policy == "adaptive"] or [r for r in runs if r.task in group]
    if not pool:
        return None, []
    cover = {}
    for r in pool:
        cover.setdefault(r.model, set()).add(r.task)
    model = sorted(cover, key=lambda m: (-len(cover[m]), m))[0]
    chosen = sorted((r for r in pool if r.model == model), key=lambda r: (group.index(r.task), r.policy, str(r.seed)))
    seen, out = set(), []
    for r in chosen:
        if r.task not in seen:
            seen.add(r.task)
            out.append(r)
    return model, out


def kpca_group(runs, group, seed: int = SEED) -> dict | None:
    """Fit the group's two embeddings on the pooled summary samples of one model's runs
    and project each run. Returns {'model', 'files', 'states', 'outputs', 'panels'}."""
    model, chosen = pick_runs(runs, group)
    if not chosen:
        return None
    highs, masks = zip(*(samples.run_samples(r) for r in chosen))
    states = [_states_rows(r) for r in chosen]
    outputs = [np.asarray(r.log.steps[OUTPUT_FIELD], dtype=float) for r in chosen]
    result = {"model": model, "files": [str(r.path) for r in chosen], "tasks": [r.task for r in chosen],
              "policy": chosen[0].policy, "states": None, "outputs": None,
              "panels": [{"task": r.task, "model": model} for r in chosen]}
    if all(s is not None for s in states):
        try:
            emb = Embedding(np.vstack([s[m] for s, m in zip(states, masks)]), seed=seed)
        except DegenerateSamples as e:
            result["states"] = {"skipped": str(e)}
        else:
            result["states"] = {**emb.describe(), "input": "d_l1 ⊕ d_l2 (90 units)"}
            for panel, s, m, h in zip(result["panels"], states, masks, highs):
                y = emb.transform(s[m])
                panel["states"] = {"x": y[:, 0], "y": y[:, 1], "high": h[m], "shares": emb.shares}
    try:
        emb = Embedding(np.vstack([o[m] for o, m in zip(outputs, masks)]), seed=seed)
    except DegenerateSamples as e:
        result["outputs"] = {"skipped": str(e)}
        return result
    result["outputs"] = {**emb.describe(), "input": f"{OUTPUT_FIELD} (4 dims)"}
    for panel, o, m, h in zip(result["panels"], outputs, masks, highs):
        k1 = emb.transform(o)[:, 0]
        delta = np.append(k1[1:] - k1[:-1], np.nan)  # KPC1(t+1) - KPC1(t)
        keep = m & np.isfinite(delta)
        panel["outputs"] = {"x": k1[keep], "y": delta[keep], "high": h[keep], "shares": emb.shares}
    return result
