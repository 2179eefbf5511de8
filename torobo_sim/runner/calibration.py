"""``torobo-sim calibrate``: the study's calibration step, as rules written down before any
outcome is seen (docs/calibration.md). Two parts:

**The human** (``--part human``). The person's arm impedance (K, D), the force limit F_max,
the reaction delay and the effort's relaxation time are fixed by their documented reasons
(``HUMAN_FIXED``; docs/calibration.md). The effort gain K_I is the smallest value of ``HUMAN_GRID``
for which, in fixed-high runs (the robot never accommodates) of every model on the
calibration seeds, the human imposes on average at least ``SHARE_TARGET`` of the gap between
the robot's target and its intent during interaction. It reads the logged human share and
human force only.

**The regulation** (``--part regulation``). Preliminary fixed-high and fixed-low runs of
every model on the calibration seeds give three E_r samples: fixed-high at interaction
onset (the first ``ONSET_STEPS`` of each interaction segment; every interaction step from a
full window on where a task has no free generation), fixed-high in free generation, and
fixed-low during interaction. For each candidate (qH, qL) of ``CANDIDATES``, in order:

    Thr_H = max(quantile_qH(onset, fixed-high), quantile_0.95(free, fixed-high))
    Thr_L = quantile_qL(interaction, fixed-low)                  (must be < Thr_H)
    Temp  = (Thr_L - quantile_0.05(interaction, fixed-low)) / ln(P_UP / (1 - P_UP))

so that P(L->H) reaches P_UP at the low end of what fixed-low reaches. Adaptive preliminary
runs of every model then accept the set if EVERY run has a median dwell of at least
``DWELL_MIN`` steps in each regime, at least ``MIN_SWITCHES`` H->L transitions, and
bounce-backs under ``BOUNCE_MAX`` of its H->L transitions. Stages (``STAGES``) are tried in
order: the study's rule first, then the regulator's options (the online E_r, then a minimum
dwell), each only if every candidate of the stages before failed. The first accepted set is
written into the task file with a provenance block; if none is accepted, nothing is written
and the command says so.

The rule reads w, phase and E_r (the logged window mean, and the per-step errors that the
online E_r averages) only: never excess torque, prediction error or KL (``rule_inputs``).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torobo_sim import __version__
from torobo_sim.analysis import samples
from torobo_sim.analysis.samples import dwell_statistics
from torobo_sim.regime import is_high
from torobo_sim.errors import UserError
from torobo_sim.fileio import write_text

CAL_SEEDS = (100,)           # run seeds of the preliminary runs (human seed = task seed + 100)
EVAL_SEEDS = (0, 1, 2)       # the full experiments' seeds: never calibration seeds
HUMAN_FIXED = {"stiffness": 400.0, "damping": 40.0, "max_force": 140.0, "reaction_delay": 0.1, "integral_time": 0.5}
HUMAN_GRID = (0.0, 100.0, 200.0, 400.0, 800.0, 1600.0, 3200.0)
SHARE_TARGET = 0.55          # mean share over the models' runs (the bar is 0.5; 0.05 margin)
ONSET_STEPS = 30
CANDIDATES = ((0.5, 0.25), (0.7, 0.25), (0.5, 0.1))
STAGES = (("refit", 0), ("online", 0), ("refit", 10), ("online", 10))  # (er_signal, min_dwell)
STAGE_CANDIDATES = {0: CANDIDATES, 1: CANDIDATES, 2: CANDIDATES[:1], 3: CANDIDATES[:1]}
P_UP = 0.9
DWELL_MIN, BOUNCE_MAX = samples.DWELL_MIN, samples.BOUNCE_MAX
MIN_SWITCHES = 2


@dataclass
class Preliminary:
    """The preliminary runs' logs: (policy, model, seed) -> path."""
    logs: dict


def run_once(task, model, policy: str, seed: int, steps: int, out, overrides: dict) -> Path:
    """One calibration run of ``steps`` steps into ``out`` (in this process), reused when the
    finished log of this very run is there (its run key, ``logs.metadata.run_key``: the task
    file's content, the model's, the policy, seed, steps, overrides and the package's and the
    numerics' versions). Anything else at ``out``, an interrupted log or that of another run
    (an edited task file, another version), is this calibration's own stale output: it is run
    again."""
    from torobo_sim.env.task import load_task
    from torobo_sim.errors import OutputExists
    from torobo_sim.runner.closed_loop import run_episode
    from torobo_sim.runner.sweep_spec import log_state, make_run

    out = Path(out)
    if int(seed) in EVAL_SEEDS:
        raise UserError(f"calibration seed {seed} is an evaluation seed ({', '.join(map(str, EVAL_SEEDS))})")
    if out.exists():
        try:
            state = log_state(make_run(load_task(task), model, policy, seed, steps, overrides, out))
        except OutputExists:
            state = "another run"
        if state != "done":
            out.unlink()
    if not out.exists():
        run_episode(task, model, policy=policy, seed=seed, steps=steps, out_path=out, overrides=overrides,
                    log_transforms=False)
    return out


def rule_inputs(log) -> dict:
    """The only columns the regulation rule may read: w, phase and E_r (the logged window
    mean and the per-step errors the online E_r averages)."""
    s = log.steps
    return {k: np.asarray(s[k]) for k in ("w", "phase", "recon_error_avg", "recon_error")}


def online_er(recon_error: np.ndarray, window: int) -> np.ndarray:
    """E_r^online(t) = mean of recon_error over the last ``window`` steps (fewer at the start),
    as ``regulator.online_window_error`` computes it online."""
    c = np.cumsum(np.concatenate([[0.0], np.asarray(recon_error, float)]))
    t = np.arange(1, len(recon_error) + 1)
    lo = np.maximum(0, t - window)
    return (c[t] - c[lo]) / (t - lo)


def er_samples(inputs: list[dict], signal: str, window: int, has_free: bool) -> dict:
    """Pooled E_r samples of fixed-policy runs: 'onset' (interaction onset), 'free' (free
    generation) and 'interaction' (every interaction step from a full window on)."""
    out = {"onset": [], "free": [], "interaction": []}
    for r in inputs:
        e = r["recon_error_avg"] if signal == "refit" else online_er(r["recon_error"], window)
        inter = r["phase"] == "interaction"
        t = np.arange(len(e))
        if has_free:
            starts = np.flatnonzero(inter & ~np.concatenate([[False], inter[:-1]]))
            onset = np.zeros(len(e), bool)
            for s0 in starts:
                onset[s0:s0 + ONSET_STEPS] = True
            out["onset"].append(e[onset & inter])
            out["free"].append(e[~inter & (t >= window)])
        else:
            out["onset"].append(e[inter & (t >= window)])
        out["interaction"].append(e[inter & (t >= window)])
    return {k: np.concatenate(v) if v else np.zeros(0) for k, v in out.items()}


def candidate_set(high: dict, low: dict, q_high: float, q_low: float) -> dict | None:
    """Thr_H, Thr_L, Temp of one candidate (module docstring), or None if Thr_L >= Thr_H."""
    thr_h = float(np.quantile(high["onset"], q_high))
    if high["free"].size:
        thr_h = max(thr_h, float(np.quantile(high["free"], 0.95)))
    thr_l = float(np.quantile(low["interaction"], q_low))
    if not thr_l < thr_h:
        return None
    spread = thr_l - float(np.quantile(low["interaction"], 0.05))
    temp = max(spread, 1e-3 * thr_l) / math.log(P_UP / (1 - P_UP))
    return {"thr_high": _round(thr_h), "thr_low": _round(thr_l), "temp": _round(temp)}


def accept(inputs: list[dict], w_high: float, w_low: float) -> tuple[bool, list[dict]]:
    """The acceptance criteria on adaptive runs: (all runs pass, per-run dwell statistics)."""
    stats = []
    for r in inputs:
        d = dwell_statistics(is_high(r["w"], w_high, w_low))
        d["passes"] = bool(d["median_dwell_high"] is not None and d["median_dwell_low"] is not None
                           and d["median_dwell_high"] >= DWELL_MIN and d["median_dwell_low"] >= DWELL_MIN
                           and d["n_high_to_low"] >= MIN_SWITCHES and d["bounce_fraction"] < BOUNCE_MAX)
        stats.append(d)
    return all(d["passes"] for d in stats), stats


def _round(x: float) -> float:
    return float(f"{x:.3g}")


# ----------------------------------------------------------------------- the command's work


class Calibration:
    """Runs the preliminary runs (in parallel, reusing finished logs in ``work``) and applies
    the rules. ``models``: checkpoint paths; ``steps``: preliminary run length."""

    def __init__(self, task: str, models: list[Path], seeds=CAL_SEEDS, steps: int | None = None,
                 work: Path | None = None, jobs: int | None = None, progress: bool = True):
        from torobo_sim.env.task import load_task, resolve_task

        self.task_file = resolve_task(task)
        self.protocol = load_task(self.task_file)
        bad = sorted(set(int(s) for s in seeds) & set(EVAL_SEEDS))
        if bad:
            raise UserError(f"calibration seed {bad[0]} is an evaluation seed ({', '.join(map(str, EVAL_SEEDS))})")
        if not models:
            raise UserError("no models to calibrate on")
        self.models, self.seeds = [Path(m) for m in models], [int(s) for s in seeds]
        self.steps = int(steps or self.protocol.preliminary_steps)  # the task file's calibration_steps
        self.work = Path(work or Path("runs") / "calibrate" / self.protocol.name)
        self.work.mkdir(parents=True, exist_ok=True)
        self.jobs, self.progress = jobs, progress
        self.bar = None  # the overall bar (``calibrate``'s): every preliminary run, with an ETA
        if "interaction" not in self.protocol.phases[:self.steps]:
            raise UserError(f"steps {self.steps}: the preliminary runs would hold no interaction step")
        self.has_free = "free" in self.protocol.phases[:self.steps]
        self.window = self.protocol.inference.window
        # what a preliminary run depends on besides its overrides: the task's content but the
        # regulation (the adaptive runs set every calibrated value by override) and provenance
        p = self.protocol
        self.run_basis = json.dumps([p.name, p.data, p.inference.as_dict(), p.human.as_dict(), p.phases, p.primitives,
                                     p.regulation.w_high, p.regulation.w_low, p.regulation.w_initial,
                                     __version__], sort_keys=True)

    def run(self, policy: str, overrides: dict) -> list:
        """One run per model and seed under ``policy`` and ``overrides`` (on Ray,
        ``runner.sweep``; a finished log with the run's key is reused); returns their logs."""
        from torobo_sim.logs.reader import read_run
        from torobo_sim.runner.sweep import execute
        from torobo_sim.runner.sweep_spec import log_state, make_run

        tag = hashlib.sha256((self.run_basis + json.dumps(overrides, sort_keys=True)).encode()).hexdigest()[:10]
        runs = [make_run(self.protocol, m, policy, s, self.steps, overrides,
                         self.work / f"{m.stem}_{policy}_s{s}_{self.steps}_{tag}.mcap", log_transforms=False)
                for m in self.models for s in self.seeds]
        # the name's tag is the run's identity here: the task's content but the regulation
        # this calibration writes, so a finished log is reused after the task file changed
        todo = [r for r in runs if log_state(r, check_key=False) != "done"]
        bar = self.bar
        if bar is not None:
            what = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in overrides.items())
            bar.bar.set_postfix_str(f"{policy} {what}"[:60])
            bar.update(len(runs) - len(todo))  # reused logs
        for o in execute(todo, self.jobs, desc=f"{self.protocol.name} {policy}", progress=self.progress and bar is None,
                         on_done=None if bar is None else lambda _o: bar.update(1)):
            if o.status in ("interrupted", "not run"):
                raise KeyboardInterrupt
            if o.status != "done":
                raise UserError(f"preliminary run {o.run.label}: {o.message}")
        return [read_run(r.out, states=False) for r in runs]

    # --- the human -------------------------------------------------------------------
    def calibrate_human(self) -> dict:
        tried = []
        for k_i in HUMAN_GRID:
            human = {**HUMAN_FIXED, "integral_gain": k_i}
            logs = self.run("fixed-high", {f"human.{k}": v for k, v in human.items()})
            shares, forces = [], []
            for log in logs:
                s = log.steps
                inter = s["phase"] == "interaction"
                shares.append(samples.interaction_mean(s, "human_share"))
                f = np.linalg.norm(np.asarray(s["human_force_vec"])[inter].reshape(-1, 2, 3), axis=2)
                forces.append(float(f.max()))
            mean = float(np.mean(shares))
            tried.append({"integral_gain": k_i, "share_per_run": [round(x, 4) for x in shares],
                          "share_mean": round(mean, 4), "max_force_per_run": [round(x, 2) for x in forces]})
            if mean >= SHARE_TARGET:
                return {"accepted": True, "human": human, "tried": tried}
        return {"accepted": False, "human": None, "tried": tried}

    # --- the regulation ----------------------------------------------------------------
    def calibrate_regulation(self) -> dict:
        reg = self.protocol.regulation
        fixed = {p: [rule_inputs(log) for log in self.run(p, {})] for p in ("fixed-high", "fixed-low")}
        tried = []
        for stage, (signal, min_dwell) in enumerate(STAGES):
            high = er_samples(fixed["fixed-high"], signal, self.window, self.has_free)
            low = er_samples(fixed["fixed-low"], signal, self.window, self.has_free)
            for q_high, q_low in STAGE_CANDIDATES[stage]:
                cand = candidate_set(high, low, q_high, q_low)
                entry = {"stage": stage, "er_signal": signal, "min_dwell": min_dwell, "q_high": q_high,
                         "q_low": q_low, "set": cand}
                tried.append(entry)
                if cand is None:
                    entry["passes"] = False
                    continue
                params = {**cand, "er_signal": signal, "min_dwell": min_dwell}
                logs = self.run("adaptive", {f"regulation.{k}": v for k, v in params.items()})
                ok, stats = accept([rule_inputs(log) for log in logs], reg.w_high, reg.w_low)
                entry.update(passes=ok, runs=stats)
                if ok:
                    return {"accepted": True, "regulation": params, "tried": tried, "samples": (high, low)}
        return {"accepted": False, "regulation": None, "tried": tried,
                "samples": (er_samples(fixed["fixed-high"], "refit", self.window, self.has_free),
                            er_samples(fixed["fixed-low"], "refit", self.window, self.has_free))}

    def provenance(self, part: str, result: dict) -> dict:
        return {"rule": f"torobo_sim.runner.calibration ({part}); docs/calibration.md", "version": __version__,
                "task": self.protocol.name,
                "seeds": self.seeds, "models": [m.stem for m in self.models], "steps": self.steps,
                "accepted": result["accepted"], "details": f"analysis/calibration/{self.protocol.name}_{part}.json"}


# ----------------------------------------------------------------------- the whole calibration


def calibrate(task, part: str = "regulation", also=(), models: str | None = None, seeds=CAL_SEEDS,
              steps: int | None = None, work=None, jobs: int | None = None, out=None, write_task: bool = False,
              force: bool = False, say=print) -> int:
    """``torobo-sim calibrate``: the preliminary runs of ``part`` (human or regulation) of the
    task ``task`` (and, for the human, the task files ``also`` that take the same values) on
    one local Ray, the rule applied, its result written to ``out`` (default
    ``runs/calibrate/<task>/result``), and the task files rewritten only with ``write_task``.
    ``models``: a checkpoint glob (default the task's data's shipped models). ``say`` reports
    each line. Returns the exit code: 0 when a set was accepted, 1 when none was."""
    from torobo_sim.env.task import load_task, resolve_task
    from torobo_sim.runner.experiment import find_models
    from torobo_sim.runner.sweep import ray_session

    if part not in ("human", "regulation"):
        raise UserError(f"part {part!r}: expected human or regulation")
    task_file = resolve_task(task)
    protocol = load_task(task_file)
    found = find_models(protocol, models)
    if steps is not None and steps <= 0:
        raise UserError(f"steps {steps}: must be positive")
    also = [resolve_task(t) for t in also]
    result_dir = prepare_result_dir(out, protocol.name, part, [task_file] + also, force)
    c = Calibration(task_file, found, seeds=seeds, steps=steps, work=work, jobs=jobs)
    from torobo_sim.progress import stage_progress

    with ray_session(num_cpus=jobs), stage_progress(f"calibrate {protocol.name} {part}", unit="run") as bar:
        # one overall bar: every run the rule may need (it stops at the first accepted set)
        bar(f"at most {most_runs(part, len(found), len(c.seeds))} runs", 0, most_runs(part, len(found), len(c.seeds)))
        c.bar = bar
        if part == "human":
            return _calibrate_human(c, protocol, [task_file] + also, result_dir, write_task, force, say)
        return _calibrate_regulation(c, protocol, task_file, result_dir, write_task, force, say)


def most_runs(part: str, models: int, seeds: int) -> int:
    """The preliminary runs a calibration needs at most (every grid value or stage candidate
    tried): the overall bar's total."""
    per_set = models * seeds
    if part == "human":
        return len(HUMAN_GRID) * per_set
    return (2 + sum(len(c) for c in STAGE_CANDIDATES.values())) * per_set


def _calibrate_human(c, protocol, task_files, result_dir, write_task, force, say) -> int:
    from torobo_sim.env.task import load_task

    result = c.calibrate_human()
    details = write_details(f"{protocol.name}_human", result, result_dir)
    for row in result["tried"]:
        say(f"K_I = {row['integral_gain']:>7g}: mean share {row['share_mean']:.3f} "
            f"(per run {', '.join(f'{x:.3f}' for x in row['share_per_run'])}), "
            f"max force {max(row['max_force_per_run']):.1f} N")
    if not result["accepted"]:
        say(f"no effort gain in the grid reaches a mean share of {SHARE_TARGET}; task files unchanged "
            f"(details: {details})")
        return 1
    prov = c.provenance("human", result)
    prov["share_mean"] = result["tried"][-1]["share_mean"]
    prov["details"] = details.name  # in the result folder
    sections = {}
    for f in task_files:
        human = load_task(f).human.as_dict()
        human.update(result["human"])
        sections[f] = {"human": human, "calibration.human": prov}
    return write_result(sections, result_dir, write_task, force, say)


def _calibrate_regulation(c, protocol, task_file, result_dir, write_task, force, say) -> int:
    result = c.calibrate_regulation()
    high, low = result.pop("samples")
    details = write_details(f"{protocol.name}_regulation", result, result_dir)
    figure = er_figure(protocol.name, high, low, result["regulation"], result_dir)
    for row in result["tried"]:
        runs = row.get("runs", [])
        dwell = ", ".join(f"{r['median_dwell_high']}/{r['median_dwell_low']}/"
                          f"{r['bounce_fraction'] if r['bounce_fraction'] is None else round(r['bounce_fraction'], 2)}"
                          for r in runs)
        say(f"stage {row['stage']} ({row['er_signal']}, min_dwell {row['min_dwell']}) q=({row['q_high']}, {row['q_low']}) "
            f"{row['set']}: {'accepted' if row.get('passes') else 'rejected'}  [dwell hi/lo/bounce per run: {dwell}]")
    if not result["accepted"]:
        say(f"no parameter set meets the criteria; {task_file} unchanged (details: {details}, figure: {figure})")
        return 1
    reg = {**protocol.regulation.as_dict(), **result["regulation"]}
    prov = c.provenance("regulation", result)
    prov["figure"], prov["details"] = figure.name, details.name  # in the result folder
    accepted = [r for r in result["tried"] if r.get("passes")][0]
    prov.update(stage=accepted["stage"], q_high=accepted["q_high"], q_low=accepted["q_low"],
                median_dwell_high=[r["median_dwell_high"] for r in accepted["runs"]],
                median_dwell_low=[r["median_dwell_low"] for r in accepted["runs"]],
                bounce_fraction=[round(r["bounce_fraction"], 4) for r in accepted["runs"]])
    say(f"[regulation] {result['regulation']} (figure {figure})")
    return write_result({task_file: {"regulation": reg, "calibration.regulation": prov}}, result_dir, write_task,
                        force, say)


# ----------------------------------------------------------------------- task-file writing


def set_tables(text: str, sections: dict) -> str:
    """TOML ``text`` with each table ``header`` (dotted for a sub-table) holding exactly
    ``values``; an existing table is updated in place (its comments and position kept), a
    missing one added (tomlkit: the document's own formatting is preserved)."""
    import tomlkit

    doc = tomlkit.parse(text)
    for header, values in sections.items():
        *parents, name = header.split(".")
        node = doc
        for p in parents:
            if p not in node:
                node[p] = tomlkit.table(is_super_table=True)
            node = node[p]
        if name not in node:
            node[name] = tomlkit.table()
        table = node[name]
        for k in [k for k in table if k not in values]:
            del table[k]
        for k, v in values.items():
            table[k] = v
    return tomlkit.dumps(doc)


def write_task_file(path: Path, sections: dict) -> None:
    """Set the given tables (header -> values) in the task file, atomically, then check that
    it still loads."""
    from torobo_sim.env.task import Task

    text = set_tables(path.read_text(), sections)
    Task.from_text(text, str(path))  # the new text must still load (checked in memory, nothing written)
    write_text(path, text)


def result_names(task: str, part: str, task_files) -> list[str]:
    """The files a calibration writes into its result folder."""
    names = [f"{task}_{part}.json"] + ([f"{task}_er.png"] if part == "regulation" else [])
    return names + [Path(f).name for f in task_files]


def prepare_result_dir(out, task: str, part: str, task_files, force: bool) -> Path:
    """The result folder (default ``runs/calibrate/<task>/result``), checked before any run:
    none of its files exists unless ``force``; created (with its parents) when new."""
    from torobo_sim.analysis.output import check_out_dir

    out = Path(out) if out else Path("runs") / "calibrate" / task / "result"
    names = result_names(task, part, task_files)
    if len({Path(f).name for f in task_files}) != len(task_files):
        raise UserError(f"task files {', '.join(map(str, task_files))}: two share a name; their copies in {out} would collide")
    if not out.parent.exists() and not Path(out).exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    check_out_dir(out, names, force)
    out.mkdir(exist_ok=True)
    return out


def write_result(sections: dict, out: Path, write_task: bool, force: bool, say=print) -> int:
    """Each task file's new text (``sections``: task file -> tables) as a copy in ``out``;
    with ``write_task`` also into the task file itself, which needs ``force`` where its text
    would change (one-line UserError otherwise, the copies kept). Returns 0."""
    texts = {}
    for f, tables in sections.items():
        copy = Path(out) / Path(f).name
        write_text(copy, Path(f).read_text())
        try:
            write_task_file(copy, tables)  # the tables set, and the new text checked to load
        except BaseException:
            copy.unlink(missing_ok=True)
            raise
        texts[f] = copy.read_text()
        say(f"calibrated copy of {f} -> {copy}")
    if not write_task:
        say("task files unchanged (--write-task writes the values into them)")
        return 0
    differ = [f for f, text in texts.items() if Path(f).read_text() != text]
    if differ and not force:
        raise UserError(f"{differ[0]}: its tables differ from the calibrated values; force replaces them "
                        f"(the calibrated copy is in {out})")
    for f, text in texts.items():
        if f in differ:
            write_text(f, text)
            say(f"written to {f}")
    return 0


def write_details(name: str, data: dict, folder) -> Path:
    out = Path(folder) / f"{name}.json"
    write_text(out, json.dumps(data, indent=1, sort_keys=True, default=_jsonable) + "\n")
    return out


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(type(x))


def er_figure(name: str, high: dict, low: dict, regulation: dict | None, folder) -> Path:
    """``FOLDER/<task>_er.png``: the preliminary runs' E_r with the thresholds."""
    from torobo_sim.analysis.figures import er_distribution_figure

    out = Path(folder) / f"{name}_er.png"
    return er_distribution_figure(name, high, low, regulation, out)
