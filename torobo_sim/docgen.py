"""The docs' generated tables, each from its one source, so copies cannot drift.

A Markdown file holds a generated block between two marker lines:

    <!-- generated: NAME -->
    ...
    <!-- end generated: NAME -->

and ``torobo-sim docs`` (``torobo_sim.commands.docs``) rewrites every block of README.md and
docs/*.md from its source (``--check``: change nothing, list the stale files, exit 1 if any).
Blocks:

- ``commands``: the ``torobo-sim`` subcommands and their one-line help (``cli.COMMANDS``);
- ``command-usage``: each subcommand's usage line, from its own argument parser;
- ``step-fields``, ``states-fields``: the log's fields (``logs.schema``);
- ``task-fields``: the fields of a task file's value sections and ``--set``, their types,
  defaults and ranges (``params.SECTIONS``, the tables ``torobo_sim.checks`` validates by);
- ``pvrnn-profile``: the ER iteration's roofline (probed peak, achieved rate) and where its
  time goes, block by block, from ``docs/benchmarks/pvrnn.json``;
- ``pvrnn-machines``: the ER iteration's efficiency on each machine with a ``bench pvrnn``
  record (``docs/benchmarks/pvrnn.json`` and ``docs/benchmarks/machines/*/pvrnn.json``);
- ``pvrnn-storage``: on each machine whose ``bench pvrnn`` record has it, the float64 weight
  storage ``FastWindow`` chose, the probe's ratio and whole iterations both ways;
- ``study-sizes``: each study's planned runs and network steps, from ``studies/*.toml``;
- ``calibration-human``, ``calibration-regulation``: the calibration records of ``torobo-sim
  calibrate`` (``analysis/calibration/*_human.json``, ``analysis/calibration/*_regulation.json``),
  each candidate tried and the one accepted;
- ``robot-characterization``: the robot's holding, tracking, compliance and the human's cost,
  from ``docs/robot/characterization.json`` (``torobo-sim characterize robot``);
- ``er-characterization``: error regression's iterations and learning rates against fit, and the
  shipped models' error scale, from ``docs/pvrnn/er_characterization.json`` (``torobo-sim
  characterize er``);
- ``baseline-planted``: the regression baseline's metrics beside those of each planted change
  and which metrics caught it, from ``analysis/baseline.json`` (``torobo-sim baseline``);
- ``model-cards-DATA``: the shipped models trained on data ``DATA`` (a card's ``data``), one
  row each, from their cards ``models/*.json`` (written by ``torobo-sim train``): training
  figures, final loss terms and the free-generation quality check;
- ``weights-norm-DATA``: the norm of the trained weights ||theta_0|| of those models, from
  their checkpoints ``models/*.pt`` (the scale online adaptation's step bound is set against);
- ``bench-SUITE``: a benchmark's figures, from ``docs/benchmarks/SUITE.json`` (the output of
  ``torobo-sim bench SUITE --json docs/benchmarks/SUITE.json``);
- ``kernel-side-by-side``: the fast path of this tree against an earlier revision's, timed in
  one run (``bench kernel``), from ``docs/benchmarks/kernel.json``, with the targets of
  ``KERNEL_TARGETS``;
- ``kernel-side-by-side-MACHINE``: the same from another machine's ``bench kernel`` record,
  ``docs/benchmarks/machines/MACHINE/kernel.json``;
- ``kernel-before-after``: the ER kernel's figures (``KERNEL_ROWS``) from ``docs/benchmarks/``
  beside those of the code before the float32 kernel, ``docs/benchmarks/before-kernel/``, both
  from one session on one machine (the after figures kept in ``docs/benchmarks/float32-kernel/``);
- a study's block (its body starts with a ``<!-- study: {...} -->`` header,
  ``analysis.blocks``): written by ``torobo-sim study NAME`` from its logs, never rewritten
  here; ``--check`` lists it when its recorded task, model or policy hashes differ from the
  current files, or its numerics version from the code's (``stale_study_blocks``).

Imports neither torch nor mujoco (the CLI table is read from the command modules' source),
except that the ``task-fields`` block imports the modules that hold the tables and a
``weights-norm-DATA`` block imports torch to read the checkpoints.
"""

from __future__ import annotations

import json
from pathlib import Path

from torobo_sim import paths
from torobo_sim.analysis.blocks import BLOCK  # a generated block: the one pattern, shared with the studies' blocks
from torobo_sim.errors import UserError

BENCH_DIR = paths.ROOT / "docs" / "benchmarks"
CALIBRATION_DIR = paths.ROOT / "analysis" / "calibration"  # ``torobo-sim calibrate``'s records
BASELINE = paths.ROOT / "analysis" / "baseline.json"  # ``torobo-sim baseline``'s output
ROBOT_CHARACTERIZATION = paths.ROOT / "docs" / "robot" / "characterization.json"  # env.characterize's output
ER_CHARACTERIZATION = paths.ROOT / "docs" / "pvrnn" / "er_characterization.json"  # pvrnn.characterize's output
BEFORE_KERNEL = "before-kernel"  # under BENCH_DIR: the same suites run on the code before the float32 kernel
AFTER_KERNEL = "float32-kernel"  # under BENCH_DIR: the suites' output right after it, in the same session
# (figure, suite, key before, key after, target): before the change the fast path was float64 only, so
# its batched and lockstep figures are float64; after, they are float32 (``fast_precision``). A
# target is (">=" or "<=", value) on the after figure, or None.
KERNEL_ROWS = (
    ("ER iteration, the fast path (ms; before float64, after float32)", "pvrnn", "fast_ms", "fast_ms", None),
    ("ER iteration, float64 (ms)", "pvrnn", "fast_ms", "fast_float64_ms", None),
    ("ER iteration, float32 (ms)", "pvrnn", None, "fast_ms", ("<=", 0.21)),
    ("ER step, 30 iterations, float64 (ms)", "pvrnn", "er_step_ms", "er_step_ms", None),
    ("ER step, 30 iterations, float32 (ms)", "pvrnn", None, "er_step_float32_ms", None),
    ("4 models one step each, float64 (ms)", "pvrnn", "four_models_step_ms", "four_models_step_ms", None),
    ("batched ER step B = 4 over B = 1 (after: float32)", "pvrnn", "batched_ratio_to_1.4", "batched_ratio_to_1.4",
     ("<=", 2.0)),
    ("batched ER step B = 8 over B = 1 (after: float32)", "pvrnn", "batched_ratio_to_1.8", "batched_ratio_to_1.8",
     ("<=", 3.0)),
    ("training epoch, TBPTT-100 (s)", "pvrnn", "train_epoch_default_s", "train_epoch_default_s", None),
    ("training epoch, full BPTT (s)", "pvrnn", "train_epoch_full_bptt_s", "train_epoch_full_bptt_s", ("<=", 0.23)),
    ("one Task 1 episode, float64 (x real time)", "loop", "x_real_time", "x_real_time", None),
    ("one Task 1 episode, float32 (x real time)", "loop", None, "x_real_time_float32", (">=", 15.0)),
    ("4 episodes in lockstep, each (after: float32; x real time)", "loop", "lockstep4_x_real_time",
     "lockstep4_x_real_time", (">=", 8.0)),
)
# bench kernel's targets: the ER iteration's fraction of this core's probed peak, per precision,
# and the recommended setting's Task 1 episode over the earlier revision's float64 one
KERNEL_TARGETS = {"fraction_of_peak": 0.20, "episode_ratio": 4.0}


def doc_files(root: Path = paths.ROOT) -> list[Path]:
    """README.md and every docs/*.md."""
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def _table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _listed(items) -> str:
    """``a``, ``a and b``, ``a, b and c``: items as a sentence lists them."""
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


# --- sources ---------------------------------------------------------------------------

def commands_table() -> str:
    from torobo_sim.cli import COMMANDS

    return _table(("command", "what it does"), [(f"`torobo-sim {name}`", _cell(help_))
                                              for name, (_module, help_) in COMMANDS.items()])


def command_usage() -> str:
    """A code block of every subcommand's usage, as ``torobo-sim COMMAND --help`` prints it
    (100 columns wide, whatever the terminal)."""
    import argparse

    from torobo_sim.cli import COMMANDS, build_parser

    lines = []
    for name in COMMANDS:
        parser = build_parser(load=name)
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[name]
        sub.formatter_class = lambda prog: argparse.HelpFormatter(prog, width=100)
        usage = sub.format_usage().strip().removeprefix("usage: ").split("\n")
        lines += [usage[0]] + [line[len("usage: "):] for line in usage[1:]]
    return "```text\n" + "\n".join(lines) + "\n```\n"


def _fields_table(fields) -> str:
    from torobo_sim.logs import schema

    kinds = {schema.F.TYPE_UINT32: "uint32", schema.F.TYPE_DOUBLE: "double", schema.F.TYPE_STRING: "string"}
    rows = []
    for name, type_, label, meaning in fields:
        kind = ("repeated " if label == schema.F.LABEL_REPEATED else "") + kinds[type_]
        rows.append((f"`{name}`", kind, _cell(meaning)))
    return _table(("field", "type", "meaning"), rows)


def step_fields_table() -> str:
    from torobo_sim.logs.schema import STEP_FIELDS

    return _fields_table(STEP_FIELDS)


def states_fields_table() -> str:
    from torobo_sim.logs.schema import STATES_FIELDS

    return _fields_table(STATES_FIELDS)


def task_fields_table() -> str:
    from torobo_sim.env.task import TASK_FIELDS
    from torobo_sim.params import SECTIONS

    rows = []
    tables = {"task": TASK_FIELDS, **{name: cls.FIELDS for name, cls in SECTIONS.items()}}
    for section, fields in tables.items():
        for name, f in fields.items():
            kind = {float: "number", int: "integer", str: "string", bool: "boolean"}[f.kind]
            default = "required" if f.required else "off" if f.default is None else f"`{f.default}`"
            rows.append((f"`[{section}]`", f"`{name}`", kind, default, _cell(f.expected()), f.unit))
    return _table(("section", "field", "type", "default", "valid values", "unit"), rows)


def _num(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        a = abs(v)
        return f"{v:.3g}" if a < 10 else f"{v:,.1f}" if a < 1000 else f"{v:,.0f}"
    return _cell(str(v))


def _leaves(data, prefix=""):
    """(dotted key, value) of every scalar leaf; lists of repeats are left out (medians stay)."""
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            yield from _leaves(value, name + ".")
        elif not isinstance(value, list):
            yield name, value


def _read_json(path: Path, what: str):
    """A generated block's JSON source; a one-line UserError naming ``path`` (and ``what`` it
    should be) if it is missing or not JSON."""
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: no such {what}") from None
    except json.JSONDecodeError as e:
        raise UserError(f"{path}: not JSON ({e})") from None


def _bench(suite: str, bench_dir: Path) -> dict:
    """The figures of ``bench_dir/SUITE.json`` (a suite's ``--json`` output)."""
    path = bench_dir / f"{suite}.json"
    data = _read_json(path, f"benchmark file (the JSON output of benchmark suite {suite!r})")
    if not isinstance(data, dict) or suite not in data or not isinstance(data[suite], dict):
        raise UserError(f"{path}: expected the JSON output of benchmark suite {suite!r} (a top-level key {suite!r})")
    return data[suite]


def _records(bench_dir: Path, machine: str = "") -> Path:
    """The folder of this machine's benchmark records (``bench_dir``) or of another machine's,
    ``bench_dir/machines/MACHINE``."""
    return bench_dir / "machines" / machine if machine else bench_dir


def _link(record: Path, bench_dir: Path) -> str:
    """A Markdown link to a record under ``bench_dir``, from a page in ``bench_dir``'s parent."""
    rel = record.relative_to(bench_dir.parent).as_posix()
    return f"[`docs/{rel}`]({rel})"


def bench_block(name: str, bench_dir: Path = BENCH_DIR) -> tuple[str, Path]:
    """The suite and the record's folder of a ``bench-SUITE`` block (``bench_dir``) or of a
    ``bench-SUITE-MACHINE`` one (``bench_dir/machines/MACHINE``: the same benchmark run on
    another machine); suite names have no hyphen."""
    suite, _, machine = name[len("bench-"):].partition("-")
    return suite, _records(bench_dir, machine)


def bench_table(suite: str, bench_dir: Path = BENCH_DIR, where: Path | None = None) -> str:
    """One benchmark's figures: every scalar of its ``--json`` output, key by key, from
    ``where/SUITE.json`` (default ``bench_dir``; ``bench_block``)."""
    where = bench_dir if where is None else where
    rows = [(f"`{key}`", _num(value)) for key, value in _leaves(_bench(suite, where))]
    return f"From {_link(where / f'{suite}.json', bench_dir)}:\n\n" + _table(("figure", "value"), rows)


def kernel_table(bench_dir: Path = BENCH_DIR) -> str:
    """``KERNEL_ROWS`` before (``bench_dir/BEFORE_KERNEL``) and after (``bench_dir/AFTER_KERNEL``), and
    whether the after figure meets its target."""
    sides = [{suite: dict(_leaves(_bench(suite, d))) for suite in ("pvrnn", "loop")}
             for d in (bench_dir / BEFORE_KERNEL, bench_dir / AFTER_KERNEL)]
    num = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)  # noqa: E731
    rows = []
    for label, suite, kb, ka, target in KERNEL_ROWS:
        vb = sides[0][suite].get(kb) if kb else None
        va = sides[1][suite].get(ka)
        ratio = va / vb if num(va) and num(vb) and vb else None
        met = "-"
        if target is not None:
            op, goal = target
            met = f"{op} {goal:g}: " + ("-" if not num(va) else "met" if (va >= goal if op == ">=" else va <= goal)
                                        else "not met")
        rows.append((label, "-" if vb is None else _num(vb), "-" if va is None else _num(va),
                     "-" if ratio is None else f"{ratio:.2f}", met))
    return (f"From `docs/benchmarks/{AFTER_KERNEL}/` (after) and `docs/benchmarks/{BEFORE_KERNEL}/` (before):\n\n"
            + _table(("figure", "before", "after", "after / before", "target"), rows))


def kernel_side_by_side(bench_dir: Path = BENCH_DIR, machine: str = "") -> str:
    """``bench kernel``'s figures (``bench_dir/kernel.json``, or with ``machine`` the same
    benchmark run on another machine, ``bench_dir/machines/MACHINE/kernel.json``): per precision
    the ER iteration before and after, its fraction of the probed peak against
    ``KERNEL_TARGETS``, and the Task 1 episode as a multiple of real time and of the earlier
    revision's float64 episode."""
    where = _records(bench_dir, machine)
    k = _bench("kernel", where)
    b, a, goal = k["before"], k["after"], KERNEL_TARGETS
    cpu = k["cpu"]
    head = (f"From {_link(where / 'kernel.json', bench_dir)}: revision `{k['before_revision']}` (before) and "
            f"this tree (after), " + _pairing(k) + f"; {_cell(cpu['model'])}, "
            f"SIMD {_cell(cpu['simd_flags'] or '-')}, numba compiling for `{cpu['numba_target']}`; probed peak "
            + ", ".join(f"{p} {_num(k['peak_gflops'][p])} GFLOP/s" for p in ("float64", "float32"))
            + _probe_note(k) + f"; the episode is {k['episode_steps']:,} Task 1 steps.\n\n")
    met = lambda ok: "met" if ok else "not met"  # noqa: E731
    precs = list(a["iteration_ms"])  # this tree's precisions; the earlier tree may lack some ("-")
    dtype_of = lambda p: k.get("peak_dtype", {}).get(p, p)  # noqa: E731 - the float type whose peak p is measured against
    before_ms = lambda p: (f"{_num(b['iteration_ms'][p])} ms ({100 * b['fraction_of_peak'][p]:.1f} %)"  # noqa: E731
                           if p in b["iteration_ms"] else "-")
    rows = []
    for p in precs:
        fa = a["fraction_of_peak"][p]
        vs = (_faster(k["ratio"]["iteration_before_over_after"][p]) if p in b["iteration_ms"]
              else _faster(k["ratio"]["iteration_float64_over"][p]) + " than float64 after")
        rows.append((f"ER iteration, {p}", before_ms(p), f"{_num(a['iteration_ms'][p])} ms ({100 * fa:.1f} %)", vs,
                     f">= {100 * goal['fraction_of_peak']:.0f} % of peak: {met(fa >= goal['fraction_of_peak'])}"))
    for p in precs:
        r = k["ratio"]["episode_after_over_before_float64"][p]
        rows.append((f"Task 1 episode, {p} (x real time)",
                     _num(b["episode_x_real_time"][p]) if p in b["episode_x_real_time"] else "-",
                     _num(a["episode_x_real_time"][p]), f"{r:.2f}x the float64 before",
                     f">= {goal['episode_ratio']:g}x: {met(r >= goal['episode_ratio'])}"))
    for p in precs:
        rows.append((f"Task 1 episode, {p}: ms per step outside ER",
                     _num(b["episode_outside_er_ms_per_step"][p]) if p in b["episode_outside_er_ms_per_step"] else "-",
                     _num(a["episode_outside_er_ms_per_step"][p]), "-", "-"))
    need = b["episode_ms_per_step"]["float64"] / goal["episode_ratio"]
    foot = (f"\nThe episode target asks for at most {_num(need)} ms per network step (the earlier float64 step, "
            f"{_num(b['episode_ms_per_step']['float64'])} ms, over {goal['episode_ratio']:g}); outside ER this "
            f"tree's steps take " + _listed(f"{_num(a['episode_outside_er_ms_per_step'][p])} ms ({p})" for p in precs)
            + ".")
    er = k.get("episode_er")
    if er:  # the roofline's bound on the episode (kernel.json from before this field: no bound)
        caps = {p: episode_bound(b["episode_ms_per_step"]["float64"], a["episode_outside_er_ms_per_step"][p],
                                 er["iterations_per_step"], er["macs_per_iteration"], k["peak_gflops"][dtype_of(p)])
                for p in precs}
        foot += (f" Its ER step is {er['iterations_per_step']} iterations on a {er['window']}-step window "
                 f"({er['macs_per_iteration']:,} multiply-adds each). Even at the probed peak, with this tree's "
                 "time outside ER, the episode could run at most "
                 + _listed(f"{caps[p]['at_peak']:.2f}x ({p})" for p in caps)
                 + " the float64 before; with ER taking no time at all, at most "
                 + _listed(f"{caps[p]['er_free']:.2f}x ({p})" for p in caps) + ".")
        best = max(c["at_peak"] for c in caps.values())
        foot += (f" The {goal['episode_ratio']:g}x target lies "
                 + ("above the at-peak bound in every precision: no ER kernel alone can reach it."
                    if goal["episode_ratio"] > best else "within the at-peak bound."))
        roof = k.get("mul_add_roof_gflops")
        if roof:  # the bound for a kernel that keeps its bits (a record from before this roof: none)
            exact = {p: episode_bound(b["episode_ms_per_step"]["float64"], a["episode_outside_er_ms_per_step"][p],
                                      er["iterations_per_step"], er["macs_per_iteration"], roof[dtype_of(p)])["at_peak"]
                     for p in precs}
            foot += (" With an ER iteration at the multiply-then-add roof (the most a kernel without fused "
                     "multiply-adds, as the bit-exact ones are, can do), at most "
                     + _listed(f"{exact[p]:.2f}x ({p})" for p in exact) + f": the {goal['episode_ratio']:g}x target lies "
                     + _within(precs, [p for p in precs if exact[p] >= goal["episode_ratio"]]) + ".")
    return head + _table(("figure", "before", "after", "after against before", "target"), rows) + foot + "\n"


def _pairing(k: dict) -> str:
    """How a ``bench kernel`` record alternated the two trees, in words (a record from before
    its workers stayed up alternated whole rounds, and its ratios are of medians)."""
    if "iterations_timed_per_round" not in k:
        return f"alternated in one run, {k['rounds']} rounds, medians"
    return (f"alternated measurement by measurement in one run, {k['rounds']} rounds of "
            f"{k['iterations_timed_per_round']} iteration timings and one episode per tree and precision, "
            "medians; each after-against-before figure is the median of the ratios of measurements paired in time")


def _within(precs: list, reach: list) -> str:
    """Which of ``precs`` a bound lets reach a target (``reach``), in words."""
    if not reach:
        return "above that bound in every precision"
    return "within it in every precision" if len(reach) == len(precs) else f"within it in {_listed(reach)} only"


def _probe_note(k: dict) -> str:
    """How a ``bench kernel`` record's peaks were probed: the vector width, and the
    multiply-then-add roof beside them (a record from before that probe: LLVM's vectoriser, at
    its default width)."""
    if "peak_width_bits" not in k:
        return " (a loop vectorised by LLVM, at its default width)"
    widths = k["peak_width_bits"]
    width = (f"{widths['float64']}-bit vectors" if widths["float64"] == widths["float32"]
             else _listed(f"{widths[p]}-bit vectors ({p})" for p in ("float64", "float32")))
    return (f" ({width}); multiply-then-add roof " + ", ".join(f"{p} {_num(k['mul_add_roof_gflops'][p])} GFLOP/s"
                                                       for p in ("float64", "float32")))


def _roof_cells(r: dict) -> tuple:
    """A ``bench pvrnn`` record's roofline entry for one precision as table cells: the probed peak
    with its vector width, the fraction of it, the multiply-then-add roof and the fraction of that
    ("-" in a record from before that probe, whose peak is LLVM's vectoriser's at its default width)."""
    width = f"{r['probe_width_bits']}-bit" if "probe_width_bits" in r else "vectorised loop"
    roof = r.get("mul_add_roof_gflops")
    return (f"{_num(r['peak_gflops'])} ({width})", f"{100 * r['fraction_of_peak']:.1f} %",
            _num(roof) if roof else "-", f"{100 * r['fraction_of_mul_add_roof']:.1f} %" if roof else "-")


ROOF_COLUMNS = ("probed peak GFLOP/s (vectors)", "of the peak", "multiply-then-add roof GFLOP/s", "of that roof")


def _faster(ratio: float) -> str:
    """A time ratio (the other's time over this one's) in words: "1.25x faster" or "1.09x slower"."""
    return f"{ratio:.2f}x faster" if ratio >= 1 else f"{1 / ratio:.2f}x slower"


def episode_bound(before_ms: float, outside_ms: float, iterations: int, macs: int, peak_gflops: float) -> dict:
    """The most an episode can be sped up over a step of ``before_ms`` while its step outside ER
    takes ``outside_ms``: with ER at the probed peak (``iterations`` ER iterations of ``macs``
    multiply-adds, 2 floating-point operations each, at ``peak_gflops``),

        at_peak = t_before / (t_outside + iterations * 2 * macs / peak),   er_free = t_before / t_outside.
    """
    er_ms = iterations * 2 * macs / (peak_gflops * 1e9) * 1e3
    return {"at_peak": before_ms / (outside_ms + er_ms), "er_free": before_ms / outside_ms}


def _iteration_ms(data: dict) -> dict:
    """precision -> ms per ER iteration of a ``bench pvrnn`` record (one from before
    float64-fastexp has two)."""
    ms = {"float64": data["fast_float64_ms"], "float32": data["fast_ms"]}
    if "fast_float64_fastexp_ms" in data:
        ms["float64-fastexp"] = data["fast_float64_fastexp_ms"]
    return ms


def pvrnn_profile(bench_dir: Path = BENCH_DIR) -> str:
    """The ER iteration's roofline and profile, from ``bench_dir/pvrnn.json`` (``roofline``,
    ``profile``): per precision the probed peak, the achieved rate and its fraction, and each
    block's share of the iteration with the milliseconds it stands for."""
    data = _bench("pvrnn", bench_dir)
    roof, prof = data.get("roofline"), data.get("profile")
    if not roof or not prof:
        raise UserError(f"{bench_dir / 'pvrnn.json'}: no 'roofline' and 'profile' (made by an older pvrnn benchmark: "
                        "run it again into this file)")
    ms = _iteration_ms(data)
    cpu = roof["cpu"]
    head = (f"From [`docs/benchmarks/pvrnn.json`](benchmarks/pvrnn.json): {_cell(cpu['model'])}, SIMD "
            f"{_cell(cpu['simd_flags'] or '-')}, numba {cpu['numba']} compiling for `{cpu['numba_target']}`; one "
            f"iteration is {roof['macs_per_iteration']:,} multiply-adds (forward and backward, counted from the "
            "model's sizes).\n\n")
    rows = [(p, _num(ms[p]), _num(roof[p]["gflops"]), *_roof_cells(roof[p])) for p in ms]
    t1 = _table(("precision", "ms / iteration", "GFLOP/s", *ROOF_COLUMNS), rows)
    blocks = list(prof["float64"]["blocks"])
    rows = [(b, *(f"{100 * prof[p]['blocks'][b]:.1f} % ({1e3 * ms[p] * prof[p]['blocks'][b]:.0f} us)"
                  for p in ("float64", "float32"))) for b in blocks]
    rows += [(f"**{k.replace('_', '-')}**", *(f"{100 * prof[p][k]:.1f} %" for p in ("float64", "float32")))
             for k in ("recurrence", "time_parallel", "adam")]
    return head + t1 + "\n" + _table(("block", "float64", "float32"), rows)


def _pvrnn_records(bench_dir: Path):
    """Each ``bench pvrnn`` record, this tree's ``bench_dir/pvrnn.json`` first and then each
    ``bench_dir/machines/NAME/pvrnn.json``: (its figures, the machine in words, a link to it);
    a one-line UserError for a record without a roofline."""
    for f in [bench_dir / "pvrnn.json"] + sorted((bench_dir / "machines").glob("*/pvrnn.json")):
        data = _bench("pvrnn", f.parent)
        if not data.get("roofline"):
            raise UserError(f"{f}: no 'roofline' (made by an older pvrnn benchmark: run it again into this file)")
        cpu = data["roofline"]["cpu"]
        rel = f.relative_to(bench_dir.parent).as_posix()
        yield data, f"{_cell(cpu['model'])} (`{cpu['numba_target']}`)", f"[`{rel}`]({rel})"


def pvrnn_machines(bench_dir: Path = BENCH_DIR) -> str:
    """The ER iteration's efficiency on each machine with a ``bench pvrnn`` record: this tree's
    ``bench_dir/pvrnn.json`` and each ``bench_dir/machines/NAME/pvrnn.json`` (the same benchmark
    run on another machine), per precision the milliseconds, the achieved and the probed rate,
    and the 20 % target of the kernel work (``KERNEL_TARGETS``)."""
    target = KERNEL_TARGETS["fraction_of_peak"]
    rows = []
    for data, machine, where in _pvrnn_records(bench_dir):
        roof = data["roofline"]
        ms = _iteration_ms(data)
        for p in ms:
            frac = roof[p]["fraction_of_peak"]
            rows.append((f"{machine}, {where}", p, _num(ms[p]),
                         _num(roof[p]["gflops"]), *_roof_cells(roof[p]), "met" if frac >= target else "not met"))
    return _table(("machine, record", "precision", "ms / iteration", "GFLOP/s", *ROOF_COLUMNS,
                   f">= {100 * target:.0f} % of peak"), rows)


def pvrnn_storage(bench_dir: Path = BENCH_DIR) -> str:
    """Per machine with a ``bench pvrnn`` record that has ``storage`` (the records of
    ``pvrnn_machines``): the float64 weight storage ``FastWindow`` chose there, the probe's time
    ratio of float64 over float32 storage, the same ratio for whole ER iterations, and whether
    the chosen storage is the faster one in them; then the records made before the choice."""
    rows, older = [], []
    for data, machine, where in _pvrnn_records(bench_dir):
        st = data.get("storage")
        if st is None:
            older.append(where)
            continue
        rows.append((f"{machine}, {where}", st["chosen"],
                     f"{st['probe_float64_over_float32']:.2f}", f"{st['iteration_float64_over_float32']:.2f}",
                     "yes" if st["chosen_is_faster"] else "no"))
    head = ("machine, record", "float64 weights stored in", "float64 / float32 storage, probe",
            "float64 / float32 storage, whole iterations", "chosen is the faster")
    table = _table(head, rows) if rows else "No record has the storage figures yet.\n"
    return table + (f"\nMade before `FastWindow` chose (float32 storage throughout): {_listed(older)}.\n"
                    if older else "")


def study_sizes_table() -> str:
    """Each shipped study's planned runs and network steps (``runner.study.study_size``), and
    the total of the studies that run into their own folder (those sharing another study's
    folder reuse its runs)."""
    from torobo_sim.runner.study import load_study, study_names, study_out, study_size

    rows, total_runs, total_steps = [], 0, 0
    studies = {n: load_study(n) for n in study_names()}
    own = {n: study_out(s) for n, s in studies.items()}
    for n, s in studies.items():
        runs, steps = study_size(s)
        owner = next((m for m, folder in own.items() if m != n and folder == own[n]
                      and (paths.ROOT / "runs" / "studies" / m) == own[n]), None)
        if owner is None:
            total_runs, total_steps = total_runs + runs, total_steps + steps
        rows.append((f"`{n}`", f"{runs:,}", f"{steps:,}", f"the `{owner}` study's" if owner else "its own"))
    rows.append(("all (own runs only)", f"{total_runs:,}", f"{total_steps:,}", ""))
    return _table(("study", "runs", "network steps", "runs in"), rows)


def _cards_of(data: str, models_dir: Path | None = None) -> list[tuple[Path, dict]]:
    """(path, card) of each model card ``models_dir/*.json`` (default ``models/``) whose ``data``
    is ``data``, by name; a one-line UserError if there is none."""
    models_dir = paths.ROOT / "models" if models_dir is None else models_dir
    cards = [(f, _read_json(f, "model card")) for f in sorted(models_dir.glob("*.json"))]
    cards = [(f, c) for f, c in cards if isinstance(c, dict) and c.get("data") == data]
    if not cards:
        raise UserError(f"{models_dir}: no model card with data {data!r}")
    return cards


def model_cards_table(data: str, models_dir: Path | None = None) -> str:
    """One row per shipped model card (``models_dir/*.json``) whose ``data`` is ``data``: its
    epochs and wall time, the last epoch's per-step loss terms, and the quality check of its
    free generation (the pass/fail columns only where the card's bar applies)."""
    cards = _cards_of(data, models_dir)
    head = ["model", "epochs", "wall s", "F/step", "recon/step", "KL1", "KL2", "period", "counts A/B/C/D"]
    rows, bars = [], []
    for path, c in cards:
        try:
            q, f = c["quality"], c["final_loss_terms"]
            bars.append(bool(q.get("bar_applies", True)))
            rows.append([c["name"], f"{c['epochs']}", f"{c['wall_time_s']:.0f}", f"{f['loss']:.4f}", f"{f['recon']:.4f}",
                         f"{f['kl1']:.3f}", f"{f['kl2']:.3f}", f"{q['period']}",
                         "/".join(str(q["primitive_counts"][k]) for k in "ABCD"),
                         f"{q['fit_fraction']:.2f}", f"{q['mean_tv']:.3f}", f"{q['forbidden_fraction']:.3f}",
                         _num(bool(q["passes"]))])
        except KeyError as e:
            raise UserError(f"{path}: a model card without field {e.args[0]!r}") from None
        except (TypeError, ValueError, AttributeError) as e:
            raise UserError(f"{path}: not a model card ({e})") from None
    if any(bars):  # the pass/fail columns only where a card's bar applies
        head += ["fit", "mean TV", "forbidden", "passes"]
    else:
        rows = [r[:len(head)] for r in rows]
    return f"From the model cards `models/*.json` with data `{data}`:\n\n" + _table(head, rows)


def weights_norm_table(data: str, models_dir: Path | None = None) -> str:
    """||theta_0||, the norm of every trained weight (``pvrnn.adapt.flatten``: the vector online
    adaptation moves), of each shipped model whose card's ``data`` is ``data``, read from its
    checkpoint (``pvrnn.checkpoint.load_model``)."""
    import numpy as np

    from torobo_sim.pvrnn.adapt import flatten
    from torobo_sim.pvrnn.checkpoint import load_model

    rows = []
    for pt in (f.with_suffix(".pt") for f, _c in _cards_of(data, models_dir)):
        theta, _ = flatten(load_model(pt)[0].state_dict())
        rows.append([pt.stem, f"{theta.size}", f"{float(np.linalg.norm(theta)):.1f}"])
    return (f"From the checkpoints `models/*.pt` whose card has data `{data}`:\n\n"
            + _table(["model", "weights", "norm of theta_0"], rows))


def _g(v) -> str:
    """A calibration figure as recorded (shortest form: 107.0 -> 107, 86.5 -> 86.5)."""
    return f"{v:g}"


def _calibration_records(cal_dir: Path | None, part: str) -> list[Path]:
    """The records ``<task>_<part>.json`` of ``torobo-sim calibrate`` in ``cal_dir`` (default
    ``CALIBRATION_DIR``), by name; a one-line UserError if there is none."""
    cal_dir = CALIBRATION_DIR if cal_dir is None else cal_dir
    files = sorted(cal_dir.glob(f"*_{part}.json"))
    if not files:
        raise UserError(f"{cal_dir}: no {part} calibration record (*_{part}.json)")
    return files


def calibration_human_table(cal_dir: Path | None = None) -> str:
    """The human's calibration, per record ``cal_dir/<task>_human.json`` (``torobo-sim calibrate
    TASK --part human``): per effort gain K_I tried, the mean human share over the models, each
    model's, and the largest force any run reached; the accepted value in bold."""
    parts = []
    for path in _calibration_records(cal_dir, "human"):
        rec = _read_json(path, "human calibration record (torobo-sim calibrate TASK --part human)")
        rows = []
        try:
            chosen = rec["human"]["integral_gain"] if rec["accepted"] else None
            for c in rec["tried"]:
                bold = (lambda x: f"**{x}**") if c["integral_gain"] == chosen else (lambda x: x)
                rows.append((bold(_g(c["integral_gain"])), bold(f"{c['share_mean']:.3f}"),
                             ", ".join(f"{v:.3f}" for v in c["share_per_run"]), f"{max(c['max_force_per_run']):.0f} N"))
        except (KeyError, TypeError, ValueError) as e:
            raise UserError(f"{path}: not a human calibration record ({type(e).__name__}: {e})") from None
        verdict = f"accepted K_I = {_g(chosen)}" if chosen is not None else "no candidate accepted"
        parts.append(f"From `analysis/calibration/{path.name}`: {verdict}.\n\n"
                     + _table(("K_I", "mean share", "per model", "max force"), rows))
    return "\n".join(parts)


def calibration_regulation_table(cal_dir: Path | None = None) -> str:
    """The regulation's calibration, one row per task (``cal_dir/<task>_regulation.json``): the
    stage and candidate accepted, the thresholds and temperature set, the E_r signal, and per
    model run its median dwell high / low (steps), H->L switches and bounce-back fraction."""
    rows = []
    for path in _calibration_records(cal_dir, "regulation"):
        rec = _read_json(path, "regulation calibration record")
        try:
            reg = rec["regulation"]
            acc = next((c for c in rec["tried"] if c["passes"]), None) if rec["accepted"] else None
            if acc is None:
                rows.append((path.name.removesuffix("_regulation.json"), "none accepted", "-", "-", "-", "-", "-"))
                continue
            rule = "online E_r" if acc["stage"] else "the study's rule"
            runs = ", ".join(f"{_g(r['median_dwell_high'])}/{_g(r['median_dwell_low'])}/{r['n_high_to_low']}/"
                             f"{_g(r['bounce_fraction'])}" for r in acc["runs"])
            rows.append((path.name.removesuffix("_regulation.json"),
                         f"stage {acc['stage']} ({rule}), candidate ({_g(acc['q_high'])}, {_g(acc['q_low'])})",
                         _g(reg["thr_high"]), _g(reg["thr_low"]), _g(reg["temp"]), reg["er_signal"], runs))
        except (KeyError, TypeError, ValueError) as e:
            raise UserError(f"{path}: not a regulation calibration record ({type(e).__name__}: {e})") from None
    return ("From `analysis/calibration/<task>_regulation.json`. Per run: median dwell high / low (steps), "
            "H->L switches, bounce-back fraction.\n\n"
            + _table(("task", "accepted at", "Thr_H", "Thr_L", "Temp", "E_r signal", "preliminary adaptive runs (4 models)"),
                     rows))


def robot_characterization(path: Path | None = None) -> str:
    """The robot's measured characteristics (``path``, default
    ``docs/robot/characterization.json``, written by ``torobo-sim characterize robot``):
    holding and tracking against the bounds the tests check, tracking without the feedforward,
    steady pulls at the left wrist, the scripted human imposing primitive B, and how closely a
    kinesthetic recording followed the human."""
    path = ROBOT_CHARACTERIZATION if path is None else path
    rec = _read_json(path, "robot characterization (torobo-sim characterize)")

    def f3(v):
        return f"{v:.3g}"

    try:
        b, tr, nf, pr = rec["bounds"], rec["tracking"], rec["tracking_without_feedforward"], rec["protocol"]
        prims = list(tr)
        per = "/".join(prims)

        def each(table, key):
            return " / ".join(f3(table[p][key]) for p in prims)

        measured = _table(("quantity", "measured", "bound its test checks"), [
            (f"hold posture, {_g(pr['hold_s'])} s, no human: max drift", f"{f3(rec['hold_drift_rad'])} rad", f"< {_g(b['hold_drift_rad'])} rad"),
            (f"tracking RMS, observed joints, no human, primitives {per}", f"{each(tr, 'rms_rad')} rad",
             f"< {_g(b['tracking_rms_rad'])} rad"),
            (f"excess torque tracking a primitive, no human (mean), {per}", f"{each(tr, 'excess_torque_nm')} N*m",
             f"< {_g(b['tracking_excess_torque_nm'])} N*m"),
            ("excess torque holding still, no human (max)", f"{f3(rec['holding_excess_torque_nm'])} N*m",
             f"< {_g(b['holding_excess_torque_nm'])} N*m"),
            (f"without the feedforward: tracking RMS, {per}", f"{each(nf, 'rms_rad')} rad", "-"),
            (f"without the feedforward: excess torque (mean), {per}", f"{each(nf, 'excess_torque_nm')} N*m", "-")])
        pull = _table(("force at the wrist", "shoulder / elbow displacement", "hand moved", "excess torque"), [
            (name, f"{f3(v['shoulder_rad'])} / {f3(v['elbow_rad'])} rad", f"{100 * v['hand_moved_m']:.1f} cm",
             f"{v['excess_torque_nm']:.1f} N*m") for name, v in rec["steady_pull"].items()])
        human = _table(("human stiffness K", "mean excess torque", "max observed-joint displacement"), [
            (f"{k} N/m", f"{v['excess_torque_nm']:.1f} N*m", f"{f3(v['max_displacement_rad'])} rad")
            for k, v in rec["human_imposes"].items()])
        skip, steps = pr["human_steps"]
        how = (f"A constant force at `{pr['pull_site']}` for {_g(pr['pull_s'])} s against the robot holding its posture:",
               f"The default task's scripted human imposing primitive {pr['human_primitive']} on a robot that holds "
               f"still (steps {skip}-{steps}), at three stiffnesses:")
        kin = dict(rec["kinesthetic_correlation"])
        recording = kin.pop("recording")
        corr = ", ".join(f"{j} {v:.2f}" for j, v in kin.items())
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise UserError(f"{path}: not a robot characterization ({type(e).__name__}: {e})") from None
    return ("From `docs/robot/characterization.json` (`torobo-sim characterize robot`; the sha256 of "
            "every input it read is recorded there, and `tests/test_characterize.py` fails when one changed).\n\n"
            + measured + f"\n{how[0]}\n\n" + pull + f"\n{how[1]}\n\n" + human
            + f"\nThe kinesthetic recording `{recording}`: the correlation of the robot's recorded angles with "
            f"the human's intention, per observed joint: {corr}.\n")


def er_characterization(path: Path | None = None) -> str:
    """Error regression's settings and error scale (``path``, default
    ``docs/pvrnn/er_characterization.json``, written by ``torobo-sim characterize er``): per
    (iterations, lr) the mean E_r and one-step prediction error at w = 1 and w = 0.01 (the task
    files' setting in bold), which lr fits best at each iteration count, and per shipped model
    the E_r of unperturbed PFSM steps."""
    path = ER_CHARACTERIZATION if path is None else path
    rec = _read_json(path, "error regression characterization (torobo-sim characterize er)")
    try:
        rows, best, default = [], {}, rec["default"]
        ws = [k for k in rec["settings"][0] if k.startswith("w=")]
        for r in rec["settings"]:
            mark = (lambda x: f"**{x}**") if (r["iterations"], r["lr"]) == (default["iterations"], default["lr"]) \
                else (lambda x: x)
            rows.append([mark(r["iterations"]), mark(_g(r["lr"]))]
                        + [f"{r[w][k]:.4f}" for w in ws for k in ("e_r", "pred_mae")])
            for w in ws:
                b = best.setdefault((w, r["iterations"]), r)
                if r[w]["pred_mae"] < b[w]["pred_mae"]:
                    best[(w, r["iterations"])] = r
        head = ["iterations", "lr"] + [f"{name}, {w.replace('=', ' = ')}" for w in ws for name in ("E_r", "pred. MAE")]
        its = sorted({r["iterations"] for r in rec["settings"]})
        lines = [f"- lowest prediction error at {w.replace('=', ' = ')}, per iteration count: "
                 + ", ".join(f"{i}: lr {_g(best[(w, i)]['lr'])}" for i in its) for w in ws]
        lrs = sorted({r["lr"] for r in rec["settings"]})
        by = {(r["iterations"], r["lr"]): r for r in rec["settings"]}
        falls = all(by[(a, lr)][w]["pred_mae"] > by[(b, lr)][w]["pred_mae"]
                    for w in ws for lr in lrs for a, b in zip(its, its[1:]))
        lines.append("- the prediction error falls with every step up in iterations, at every lr and w: "
                     + ("yes" if falls else "no"))
        lower = all(r[ws[-1]]["e_r"] < r[ws[0]]["e_r"] for r in rec["settings"])
        lines.append(f"- E_r at {ws[-1].replace('=', ' = ')} below E_r at {ws[0].replace('=', ' = ')} in every row: "
                     + ("yes" if lower else "no"))
        scale = [[f"`{m}`"] + [f"{v[w]['median']:.2g} ({v[w]['p10']:.2g}-{v[w]['p90']:.2g})" for w in ws]
                 for m, v in rec["error_scale"].items()]
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise UserError(f"{path}: not an error regression characterization ({type(e).__name__}: {e})") from None
    return (f"From `docs/pvrnn/er_characterization.json` (`torobo-sim characterize er`, seed {rec['seed']}; the "
            "sha256 of every input is recorded there, and `tests/test_characterize.py` fails when one changed). "
            f"`{rec['settings_model']}`, 100 PFSM steps then the imposed cycles {rec['imposed']}; means over steps "
            "100-299; the task files' setting in bold:\n\n" + _table(head, rows) + "\n" + "\n".join(lines)
            + "\n\nE_r of 300 unperturbed PFSM steps (steps 100-299, the task files' setting), median (p10-p90):\n\n"
            + _table(["model"] + [f"E_r, {w.replace('=', ' = ')}" for w in ws], scale))


def baseline_planted_table(path: Path | None = None) -> str:
    """The regression baseline (``path``, default ``analysis/baseline.json``): per metric with a
    tolerance, its baseline value, the allowed drift (``analysis.regression.allowed_drift``) and, for each
    planted change, the value it gave and whether that metric caught it."""
    from torobo_sim.analysis.regression import allowed_drift

    path = BASELINE if path is None else path
    rec = _read_json(path, "regression baseline (torobo-sim baseline)")
    try:
        base, tols, planted, run = rec["metrics"], rec["tolerances"], rec["planted"], rec["run"]
        names = list(planted)
        head = ["metric", "baseline", "allowed"] + [f"{n}" for n in names]
        rows = []
        for m, tol in tols.items():
            allowed = allowed_drift(tol, base[m])
            cells = []
            for n in names:
                caught = any(line.startswith(f"{m}:") for line in planted[n]["caught_by"])
                v = planted[n]["metrics"][m]
                cells.append(f"**{_num(v)}** (caught)" if caught else _num(v))
            rows.append([f"`{m}`", _num(base[m]), _num(allowed)] + cells)
        what = f"{run['task']}, {run['model']}, {run['policy']}, seed {run['seed']}, {run['steps']} steps"
    except (KeyError, TypeError, ValueError) as e:
        raise UserError(f"{path}: not a regression baseline ({type(e).__name__}: {e})") from None
    return f"From `analysis/baseline.json` (the run: {what}):\n\n" + _table(head, rows)


def render(name: str, bench_dir: Path = BENCH_DIR) -> str:
    """The body of block ``name``."""
    fixed = {"commands": commands_table, "command-usage": command_usage, "step-fields": step_fields_table, "states-fields": states_fields_table,
             "task-fields": task_fields_table, "kernel-before-after": lambda: kernel_table(bench_dir),
             "study-sizes": study_sizes_table, "pvrnn-profile": lambda: pvrnn_profile(bench_dir),
             "pvrnn-machines": lambda: pvrnn_machines(bench_dir),
             "pvrnn-storage": lambda: pvrnn_storage(bench_dir),
             "kernel-side-by-side": lambda: kernel_side_by_side(bench_dir),
             "calibration-human": calibration_human_table, "calibration-regulation": calibration_regulation_table,
             "baseline-planted": baseline_planted_table, "robot-characterization": robot_characterization,
             "er-characterization": er_characterization}
    if name in fixed:
        return fixed[name]()
    if name.startswith("kernel-side-by-side-"):
        return kernel_side_by_side(bench_dir, name[len("kernel-side-by-side-"):])
    if name.startswith("bench-"):
        suite, where = bench_block(name, bench_dir)
        return bench_table(suite, bench_dir, where)
    if name.startswith("model-cards-"):
        return model_cards_table(name[len("model-cards-"):])
    if name.startswith("weights-norm-"):
        return weights_norm_table(name[len("weights-norm-"):])
    raise UserError(f"unknown generated block {name!r}: expected commands, command-usage, step-fields, states-fields, "
                    "task-fields, kernel-before-after, kernel-side-by-side, study-sizes, pvrnn-profile, pvrnn-machines, pvrnn-storage, "
                    "calibration-human, "
                    "calibration-regulation, baseline-planted, robot-characterization, er-characterization, bench-SUITE, "
                    "bench-SUITE-MACHINE, "
                    "kernel-side-by-side-MACHINE, model-cards-DATA or weights-norm-DATA")


def regenerate(text: str, where: str = "", bench_dir: Path = BENCH_DIR) -> str:
    """``text`` with every generated block rewritten from its source (a study's block is
    left as its study wrote it)."""
    from torobo_sim.analysis.blocks import is_study_block

    def one(m):
        if is_study_block(m.group("body")) or (not m.group("body").strip() and _study_of(m.group("name"))):
            return m.group(0)  # a study's block, or its place before the study first ran
        try:
            body = render(m.group("name"), bench_dir)
        except UserError as e:
            raise UserError(f"{where}: {e}" if where else str(e)) from None
        return m.group(1) + body + m.group(4)
    return BLOCK.sub(one, text)


def regenerated(files=None, bench_dir: Path = BENCH_DIR) -> dict:
    """path -> new text, for each file whose generated blocks differ from their sources."""
    out = {}
    for path in files or doc_files():
        if path.is_file():
            text = path.read_text(encoding="utf-8")
            new = regenerate(text, str(path), bench_dir)
            if new != text:
                out[path] = new
    return out


def stale(files=None, bench_dir: Path = BENCH_DIR) -> list[str]:
    """The files whose generated blocks differ from their sources."""
    return [str(p) for p in regenerated(files, bench_dir)]


def _study_of(block: str):
    from torobo_sim.runner.study import block_owner

    return block_owner(block)


def pending_study_blocks(files=None) -> list[str]:
    """One line per empty block that a study writes (its place, not yet generated)."""
    out = []
    for path in files or study_block_files():
        if path.is_file():
            for m in BLOCK.finditer(path.read_text(encoding="utf-8")):
                owner = None if m.group("body").strip() else _study_of(m.group("name"))
                if owner:
                    out.append(f"{path}: block {m.group('name')} (study {owner}): not generated yet")
    return out


def study_block_files(root: Path = paths.ROOT) -> list[Path]:
    """Where study blocks may stand: the doc files and analysis/REPRODUCTION.md."""
    return [*doc_files(root), root / "analysis" / "REPRODUCTION.md"]


def stale_study_blocks(files=None) -> list[str]:
    """One line per study block whose recorded inputs or numerics version no longer match
    (``analysis.blocks.stale_blocks``; task files from ``paths.tasks_dir()``). A block not
    generated yet is not stale: ``pending_study_blocks`` lists those."""
    from torobo_sim.analysis.blocks import stale_blocks

    return stale_blocks(files or study_block_files())
