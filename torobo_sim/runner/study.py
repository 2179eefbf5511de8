"""Studies as specs: every result the docs publish comes from a study under ``studies/``.

A study file is a sweep spec (``runner.sweep_spec``, the format of ``torobo-sim sweep``) plus a
``[study]`` table saying what to compute from its logs and where to write it::

    [study]
    description = "one line for torobo-sim study --help"
    compute = "analyze"              # reproduce | analyze | sweep | compare
    table = "sensor_faults"          # analyze: a table of analysis.study_tables.TABLES
    doc = "docs/experiments.md"      # the document, relative to the checkout
    block = "sensor-faults"          # the generated block in it ({task}: one block per task)
    figure = "docs/sweeps/x.png"     # optional: where the figure goes (sweep)
    against = "full"                 # compare: the study whose logs are the reference
    out = "runs/studies/full"        # optional: the run folder (default runs/studies/NAME); two
                                     # studies with the same conditions share their runs
    pool = true                      # analyze: all conditions' runs as one set (default: one
                                     # analysis per condition)
    select = {tasks = ["mytask"]}    # optional: only these tasks' runs feed the result
    summary = [{doc = "README.md", block = "what-came-out"}]  # reproduce: a short account, too
    [study.conditions.noise_002]     # optional: one sweep per condition, into OUT/NAME/:
    set = {"sensor.noise_std" = 0.02}  # its fixed overrides, and any spec key replaced
    tasks = ["mytask"]

``run_study`` runs every condition on the sweep engine (Ray, local or ``address``; resumable:
a run whose finished log is in the folder is not run again), refuses to write anything while
a run is missing, then computes and writes the block (``analysis.blocks``: its header records
the spec's hash, the task files', models' and policy files' hashes, the numerics version and
every input log's sha256) and the figure. Relative paths in a study are taken from the
checkout (``paths.ROOT``). With one analysis per condition (``compute = "analyze"``, no
``pool``), the conditions are analysed side by side in worker processes of this machine
(``analyze_conditions``): the logs are this machine's files, so a Ray cluster's other nodes
could not read them, and each result is the one the same analysis gives alone.
"""

from __future__ import annotations

import contextlib
import copy
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

from torobo_sim import paths
from torobo_sim.errors import UserError
from torobo_sim.fileio import atomic_write, sha256_file
from torobo_sim.numerics import NUMERICS_VERSION
from torobo_sim.policies import LEARNED_PREFIX, is_learned, policy_file

STUDY_KEYS = ("description", "compute", "table", "doc", "block", "figure", "against", "conditions", "out", "pool",
              "select", "summary")
COMPUTES = ("reproduce", "analyze", "sweep", "compare")
CONDITION_KEYS = ("label", "set", "tasks", "models", "policies", "seeds", "steps", "grid")


def studies_dir() -> Path:
    """The folder of study files: ``TOROBO_SIM_STUDIES`` if set, else the checkout's studies/."""

    return Path(os.environ.get("TOROBO_SIM_STUDIES") or paths.ROOT / "studies")


def study_names(folder: Path | None = None) -> list[str]:
    """The studies (file stems of ``*.toml``), sorted."""
    folder = folder or studies_dir()
    return sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []


@dataclass(frozen=True)
class Study:
    name: str
    path: Path
    spec: dict            # the sweep spec (no [study])
    table: dict           # the [study] table
    sha256: str           # of the study file's bytes (the spec hash in its blocks)

    @property
    def description(self) -> str:
        return str(self.table.get("description", ""))


def _root_path(p: str) -> str:
    return p if Path(p).is_absolute() else str(paths.ROOT / p)


def _rooted(spec: dict) -> dict:
    """The spec with relative model globs and policy files taken from the checkout."""
    spec = copy.deepcopy(spec)
    if "models" in spec:
        m = spec["models"]
        spec["models"] = _root_path(m) if isinstance(m, str) else [_root_path(x) if isinstance(x, str) else x for x in m]
    if isinstance(spec.get("policies"), list):
        spec["policies"] = [LEARNED_PREFIX + _root_path(str(policy_file(p))) if isinstance(p, str) and is_learned(p)
                            else p for p in spec["policies"]]
    return spec


def load_study(name, folder: Path | None = None) -> Study:
    """A study by name (``studies_dir()/NAME.toml``) or path, its [study] table checked."""
    p = Path(name)
    path = p if p.suffix == ".toml" and p.is_file() else (folder or studies_dir()) / f"{name}.toml"
    if not path.is_file():
        known = ", ".join(study_names(folder)) or "none"
        raise UserError(f"study {name!r}: no such study (studies: {known})")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: not valid TOML ({e})") from None
    table = data.pop("study", None)
    if not isinstance(table, dict):
        raise UserError(f"{path}: no [study] table (what to compute and where to write it)")
    unknown = sorted(set(table) - set(STUDY_KEYS))
    if unknown:
        raise UserError(f"{path}: [study] unknown key {unknown[0]!r} (expected {', '.join(STUDY_KEYS)})")
    for key in ("compute", "doc", "block"):
        if not isinstance(table.get(key), str) or not table[key]:
            raise UserError(f"{path}: [study] {key}: expected a text value")
    if table["compute"] not in COMPUTES:
        raise UserError(f"{path}: [study] compute = {table['compute']!r}: expected one of {', '.join(COMPUTES)}")
    if table["compute"] == "analyze":
        from torobo_sim.analysis.study_tables import TABLES

        if table.get("table") not in TABLES:
            raise UserError(f"{path}: [study] table = {table.get('table')!r}: expected one of {', '.join(TABLES)}")
    sel = table.get("select", {})
    if not isinstance(sel, dict) or set(sel) - {"tasks"} or not all(
            isinstance(v, list) and all(isinstance(x, str) for x in v) for v in sel.values()):
        raise UserError(f"{path}: [study] select: expected {{tasks = [task names]}}")
    summary = table.get("summary")
    if summary is not None and (table["compute"] != "reproduce" or not isinstance(summary, list) or not all(
            isinstance(x, dict) and set(x) == {"doc", "block"} and all(isinstance(v, str) and v for v in x.values())
            for x in summary)):
        raise UserError(f"{path}: [study] summary: expected a list of {{doc = \"FILE\", block = \"NAME\"}} "
                        "(compute = 'reproduce' only)")
    if table["compute"] == "compare" and not isinstance(table.get("against"), str):
        raise UserError(f"{path}: [study] against: expected the reference study's name")
    conds = table.get("conditions", {})
    if not isinstance(conds, dict) or not all(isinstance(c, dict) for c in conds.values()):
        raise UserError(f"{path}: [study.conditions]: expected one table per condition")
    for cname, cond in conds.items():
        bad = sorted(set(cond) - set(CONDITION_KEYS))
        if bad:
            raise UserError(f"{path}: condition {cname!r}: unknown key {bad[0]!r} (expected {', '.join(CONDITION_KEYS)})")
        if not isinstance(cond.get("set", {}), dict):
            raise UserError(f"{path}: condition {cname!r}: set: expected a table of SECTION.KEY = value")
    return Study(name=path.stem, path=path, spec=data, table=table, sha256=sha256_file(path))


def conditions(study: Study) -> list[tuple[str, dict, dict]]:
    """(name, sweep spec, fixed overrides) of each condition; one unnamed ('') without any."""
    conds = study.table.get("conditions") or {}
    if not conds:
        return [("", _rooted(study.spec), {})]
    out = []
    for name, cond in conds.items():
        spec = {**study.spec, **{k: v for k, v in cond.items() if k not in ("set", "label")}}
        out.append((name, _rooted(spec), dict(cond.get("set", {}))))
    return out


def design_tasks(name: str = "full", folder: Path | None = None) -> list[str] | None:
    """The task names of a study's design (every condition's tasks that the task folder has;
    default the ``full`` study, whose runs ``reproduce`` expects), or None without that study
    file."""
    from torobo_sim.env.task import load_task

    if not ((folder or studies_dir()) / f"{name}.toml").is_file():
        return None
    study = load_study(name, folder)
    names = set()
    for _c, spec, _f in conditions(study):
        for t in spec.get("tasks", []):
            try:
                names.add(load_task(t).name)
            except UserError:  # not in this task folder (TOROBO_SIM_TASKS): not a task of its design
                pass
    return sorted(names)


def study_size(study: Study) -> tuple[int, int]:
    """(runs, network steps) the study plans: per condition, tasks x models x policies x seeds
    x grid points, each run the spec's ``steps`` or its task's length (``check_spec``; nothing
    loaded but the task files)."""
    from torobo_sim.env.task import load_task
    from torobo_sim.runner.sweep_spec import check_spec, grid_points

    runs = steps = 0
    for name, spec, _fixed in conditions(study):
        s = check_spec(spec, f"{study.path}" + (f" condition {name}" if name else ""))
        per_task = len(s["models"]) * len(s["policies"]) * len(s["seeds"]) * len(grid_points(s["grid"]))
        for t in s["tasks"]:
            runs += per_task
            steps += per_task * int(s["steps"] or load_task(t).total_steps)
    return runs, steps


def study_out(study: Study, out=None) -> Path:
    """The study's run folder: ``out``, else its [study] out, else runs/studies/NAME (relative
    to the checkout)."""
    if out is not None:
        return Path(out)
    return Path(_root_path(str(study.table.get("out") or Path("runs") / "studies" / study.name)))


def selected(study: Study, runs) -> list:
    """The run plans (or analysis runs) of ``runs`` whose task [study] select keeps (all without)."""
    tasks = (study.table.get("select") or {}).get("tasks")
    return [r for r in runs if tasks is None or r.task in tasks]


def check_study(study: Study) -> None:
    """Every condition's spec checked (one line naming the study and condition), nothing run."""
    from torobo_sim.runner.sweep_spec import check_spec

    for name, spec, _fixed in conditions(study):
        check_spec(spec, f"{study.path}" + (f" condition {name}" if name else ""))


def study_doc(study: Study, root: Path = paths.ROOT, doc: str | None = None) -> Path:
    """The study's document (or ``doc``), relative paths taken from ``root``."""
    d = Path(doc or study.table["doc"])
    return d if d.is_absolute() else Path(root) / d


def guest_blocks(study: Study, root: Path = paths.ROOT) -> list[str]:
    """The block names other studies (of the same folder) write into this study's document,
    in study-name order: what a whole-file study (REPRODUCTION.md) keeps when it rewrites its
    file."""
    mine = study_doc(study, root).resolve()
    out = []
    for n in study_names(study.path.parent):
        if n == study.name:
            continue
        try:
            t = tomllib.loads((study.path.parent / f"{n}.toml").read_text()).get("study", {})
        except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
            continue
        if isinstance(t.get("doc"), str) and isinstance(t.get("block"), str) and \
                study_doc(study, root, t["doc"]).resolve() == mine:
            out.append(t["block"])
    return out


GUEST_HEADING = ("## Beyond the study: the open questions\n\n"
                 "Each block below is written by its own study (`torobo-sim study NAME`, docs/studies.md) from "
                 "its own logs, and kept as it is when the study that writes the file above rewrites it. An "
                 "empty block is a study not run yet.")


def check_targets(study: Study, root: Path = paths.ROOT) -> None:
    """Before any run: the document holds the study's block markers (a whole-file output
    needs none; a per-task block ``{task}``, one for each task of the study), and a compare
    study's reference study has its run folder. One-line UserError otherwise."""
    from torobo_sim.env.task import load_task

    t = study.table
    if t["compute"] == "compare":
        ref = study_out(load_study(t["against"], study.path.parent))
        if not ref.is_dir():
            raise UserError(f"{study.path}: against = {t['against']!r}: its run folder {ref} does not exist "
                            f"(run torobo-sim study {t['against']} first)")
    targets = []  # (document as written in the study, block names it must hold)
    if t["compute"] != "reproduce":
        wanted = {t["block"]}
        if "{task}" in t["block"]:
            tasks = {load_task(x).name for _c, spec, _f in conditions(study) for x in spec["tasks"]}
            wanted = {t["block"].replace("{task}", x) for x in tasks}
        targets.append((t["doc"], wanted))
    targets += [(x["doc"], {x["block"]}) for x in t.get("summary", [])]
    for rel, wanted in targets:
        _check_markers(study, study_doc(study, root, rel), rel, wanted)


def _check_markers(study: Study, doc: Path, rel: str, wanted: set) -> None:
    from torobo_sim.analysis.blocks import BLOCK

    if not doc.is_file():
        raise UserError(f"{study.path}: doc = {rel!r}: no such document")
    names = {m.group("name") for m in BLOCK.finditer(doc.read_text(encoding="utf-8"))}
    missing = sorted(wanted - names)
    if missing:
        raise UserError(f"{doc}: no generated block {missing[0]!r}: put the lines <!-- generated: {missing[0]} --> and "
                        f"<!-- end generated: {missing[0]} --> where its result belongs")


def run_study(name, out=None, address: str | None = None, max_parallel: int | None = None,
              progress: bool = True, folder: Path | None = None, root: Path = paths.ROOT) -> dict:
    """Run the study's sweeps (only what is not done yet), then compute and write its block(s)
    and figure. Returns {'study', 'out', 'runs', 'ran', 'blocks', 'figure'}; UserError (nothing
    written) if any run is not done after this call (run it again to resume)."""
    from torobo_sim.runner.sweep import run_sweep

    study = load_study(name, folder)
    check_study(study)
    check_targets(study, root)
    out = study_out(study, out)
    out.mkdir(parents=True, exist_ok=True)
    plans, ran, missing = [], 0, []
    for cname, spec, fixed in conditions(study):
        plan, outcomes = run_sweep(spec, out / cname if cname else out, where=f"{study.path}", address=address,
                                   max_parallel=max_parallel, progress=progress, fixed=fixed)
        plans.append((cname, plan))
        ran += sum(o.status == "done" for o in outcomes)
        missing += [f"{r.label} ({o.status})" for r, o in ((o.run, o) for o in outcomes) if o.status != "done"]
        if any(o.status in ("interrupted", "not run") for o in outcomes):
            break  # stopped (SIGINT / SIGTERM): no later condition starts
    if missing:
        raise UserError(f"study {study.name}: {len(missing)} run(s) not done, e.g. {missing[0]}; nothing written "
                        "(run the study again: it resumes)")
    blocks, figure = compute_and_write(study, out, plans, root, max_parallel=max_parallel, progress=progress)
    return {"study": study.name, "out": out, "runs": sum(len(p.runs) for _c, p in plans), "ran": ran,
            "blocks": blocks, "figure": figure}


def block_info(study: Study, plans, logs) -> dict:
    """The header of the study's blocks: spec hash, task/model/policy hashes, numerics, logs."""
    from torobo_sim.analysis.blocks import file_hashes

    runs = [r for _c, plan_runs in plans for r in plan_runs]
    return {"study": study.name, "spec_sha256": study.sha256, "numerics_version": NUMERICS_VERSION,
            "tasks": {Path(r.task_file).name: sha256_file(r.task_file) for r in runs},
            "models": file_hashes({r.model for r in runs}),
            "policies": file_hashes({policy_file(r.policy) for r in runs if is_learned(r.policy)}),
            "logs": {Path(p).name: sha256_file(p) for p in sorted(logs)}}


def analyze_conditions(jobs, max_parallel: int | None = None, progress: bool = False) -> dict:
    """``jobs``: [(condition, logs, analysis folder)] -> {condition: ``pipeline.analyze`` result},
    in the jobs' order. Up to ``max_parallel`` (default: this machine's CPUs) analyses at once,
    each in a worker process of its own (spawned: nothing of this process's state is shared);
    one job, or one CPU, runs here. A worker's error is raised here, and no job not yet started
    starts after it, nor after Ctrl-C (the running ones, in this process group, get it too).
    ``progress``: a bar on stderr, one tick per condition analysed."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    import multiprocessing

    from tqdm import tqdm

    from torobo_sim.analysis.pipeline import analyze

    if max_parallel is not None and max_parallel < 1:
        raise UserError(f"max_parallel {max_parallel}: expected a positive number of analyses at once")
    workers = min(len(jobs), max_parallel or os.cpu_count() or 1)
    with tqdm(total=len(jobs), desc="analysing conditions", unit="condition", disable=not progress,
              dynamic_ncols=True) as bar:
        if workers <= 1:
            out = {}
            for c, logs, folder in jobs:
                out[c] = analyze(logs, folder, force=True)
                bar.update()
            return out
        # at most ``workers`` jobs submitted at a time, each taken by an idle worker at once: the
        # executor would otherwise queue one more, which then starts after an error or Ctrl-C
        pending, running, out = list(reversed(jobs)), {}, {}
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            def submit():
                c, logs, folder = pending.pop()
                running[pool.submit(analyze, logs, folder, force=True)] = c
            try:
                while pending and len(running) < workers:
                    submit()
                while running:
                    done, _ = wait(running, return_when=FIRST_COMPLETED)
                    for f in done:
                        out[running.pop(f)] = f.result()
                        bar.update()
                        if pending:
                            submit()
                return {c: out[c] for c, _logs, _folder in jobs}
            except BaseException:
                pool.shutdown(wait=True, cancel_futures=True)
                raise


def compute_and_write(study: Study, out: Path, plans, root: Path = paths.ROOT, max_parallel: int | None = None,
                      progress: bool = False):
    """Compute the study's result from its logs and write its block(s) and figure; returns
    (blocks written as 'DOC#NAME', figure path or None). ``max_parallel``, ``progress``: the
    conditions' analyses at once, and their bar (``analyze_conditions``)."""
    from torobo_sim.analysis import blocks, study_tables

    t = study.table
    doc = study_doc(study, root)
    plans = [(c, p, selected(study, p.runs)) for c, p in plans]
    logs = [r.out for _c, _p, runs in plans for r in runs]
    info = block_info(study, [(c, runs) for c, _p, runs in plans], logs)
    written, figure = [], None
    kind = t["compute"]
    if kind == "reproduce":
        from torobo_sim.analysis.reproduction import reproduce

        from torobo_sim.analysis.reproduction import summary_lines

        guests = guest_blocks(study, root)
        tail = blocks.carried_blocks(doc.read_text(encoding="utf-8") if doc.is_file() else "", guests)
        with contextlib.chdir(root):  # the logs as paths relative to the checkout, in the committed metrics
            result = reproduce(Path(os.path.relpath(out, root)), doc.parent, force=True, allow_incomplete=False,
                               command=f"torobo-sim study {study.name}")
        body = doc.read_text(encoding="utf-8")
        blocks.write_block(doc, t["block"], info, body, whole_file=True, tail=tail, tail_heading=GUEST_HEADING)
        written.append(f"{doc}#{t['block']}")
        for target in t.get("summary", []):
            sdoc = study_doc(study, root, target["doc"])
            blocks.write_block(sdoc, target["block"], info, "\n".join(summary_lines(result)) + "\n")
            written.append(f"{sdoc}#{target['block']}")
    elif kind == "analyze":
        from torobo_sim.analysis.pipeline import analyze

        if t.get("pool"):
            results = {"": analyze(logs, out / "analysis", force=True)}
        else:
            results = analyze_conditions([(c, [r.out for r in runs], plan.out_dir / "analysis") for c, plan, runs in plans],
                                         max_parallel, progress)
        body = study_tables.TABLES[t["table"]](results, study)
        blocks.write_block(doc, t["block"], info, body)
        written.append(f"{doc}#{t['block']}")
    elif kind == "sweep":
        from torobo_sim.analysis.sweep import analyze_sweep

        if len(plans) != 1:
            raise UserError(f"{study.path}: compute = 'sweep' takes one sweep (no conditions)")
        res = analyze_sweep(plans[0][1].out_dir, force=True)
        if t.get("figure") and res["figures"]:
            figure = Path(t["figure"]) if Path(t["figure"]).is_absolute() else root / t["figure"]
            src = res["out_dir"] / next(iter(res["figures"].values()))
            with atomic_write(figure) as f:
                f.write(src.read_bytes())
        body = study_tables.sweep_block(res, study, figure, doc)
        blocks.write_block(doc, t["block"], info, body)
        written.append(f"{doc}#{t['block']}")
    else:  # compare
        from torobo_sim.analysis.inputs import load_runs

        reference = study_out(load_study(t["against"], study.path.parent))
        mine = load_runs(logs, states=False)
        theirs = selected(study, load_runs([reference], states=False))
        for task in sorted({r.task for r in mine}):
            body = study_tables.agreement_block([r for r in mine if r.task == task],
                                                [r for r in theirs if r.task == task], study, reference)
            name = t["block"].replace("{task}", task)
            blocks.write_block(doc, name, {**info, "logs": {**info["logs"], **{
                r.path.name: r.sha256 for r in theirs if r.task == task}}}, body)
            written.append(f"{doc}#{name}")
    return written, figure


def block_owner(block: str, folder: Path | None = None) -> str | None:
    """The study whose [study] block (a ``{task}`` pattern matching it) or one of whose summary
    blocks is ``block``, or None."""
    import re

    for n in study_names(folder):
        try:
            name = tomllib.loads(((folder or studies_dir()) / f"{n}.toml").read_text()).get("study", {}).get("block")
        except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError, AttributeError):
            continue
        if isinstance(name, str) and re.fullmatch(re.escape(name).replace(re.escape("{task}"), r"[\w-]+"), block):
            return n
        if any(isinstance(x, dict) and x.get("block") == block for x in summary_targets(n, folder)):
            return n
    return None


def summary_targets(name: str, folder: Path | None = None) -> list:
    """The [study] summary targets of a study file, unchecked ([] if unreadable)."""
    try:
        t = tomllib.loads(((folder or studies_dir()) / f"{name}.toml").read_text()).get("study", {})
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        return []
    x = t.get("summary", []) if isinstance(t, dict) else []
    return x if isinstance(x, list) else []


def help_lines(folder: Path | None = None) -> list[str]:
    """'NAME  description' of each study (for ``torobo-sim study --help``)."""
    out = []
    for n in study_names(folder):
        try:  # the description alone (nothing checked: --help stays fast)
            d = str(tomllib.loads(((folder or studies_dir()) / f"{n}.toml").read_text()).get("study", {})
                    .get("description", ""))
        except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError, AttributeError):
            d = "(unreadable)"
        out.append(f"{n}: {d}")
    return out
