"""The package's layers: nothing but the CLI imports the CLI layer (``torobo_sim.commands``),
and library errors name values and parameters, not command-line flags."""

import ast
import re
from pathlib import Path

import torobo_sim

PACKAGE = Path(torobo_sim.__file__).parent


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def _library_files():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if rel.parts[0] != "commands" and rel.name != "cli.py":
            yield rel.as_posix(), path


def test_library_does_not_import_the_cli_layer():
    offenders = [f"{rel}: {m}" for rel, path in _library_files() for m in _imports(path)
                 if m.startswith("torobo_sim.commands")]
    assert offenders == []
    assert any(m.startswith("torobo_sim.runner") for m in _imports(PACKAGE / "commands" / "run.py"))  # the check sees imports


# Library files whose messages still name flags, being rewritten elsewhere; empty
# this set as they are fixed.
FLAGS_PENDING: set[str] = set()


def _raised_strings(path: Path):
    """The string parts of every ``raise X(...)`` in a file."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call):
            for arg in node.exc.args:
                for c in ast.walk(arg):
                    if isinstance(c, ast.Constant) and isinstance(c.value, str):
                        yield node.lineno, c.value


def test_library_errors_name_no_flags():
    flag = re.compile(r"(^|[\s(])--[a-z]")
    offenders = [f"{rel}:{line}: {text!r}" for rel, path in _library_files() if rel not in FLAGS_PENDING
                 for line, text in _raised_strings(path) if flag.search(text)]
    assert offenders == []
    assert any(flag.search(t) for _, t in _raised_strings(PACKAGE / "commands" / "record_kinesthetic.py"))


# --- the flow of data (docs/CONVENTIONS.md, "Flow of data") ------------------------------
# Every import of the package, function-local ones included, as a graph of modules; a lane
# is a rule on that graph. Importing ``a.b.c`` runs ``a`` and ``a.b`` too, so a module also
# reaches its parent packages.

ROOT_PACKAGE = PACKAGE.name  # "torobo_sim"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imported_names(name: str, path: Path):
    """Every module name an import statement of ``path`` names (relative ones resolved;
    ``from a import b`` names ``a.b`` too where that is a module)."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            yield mod
            yield from (f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in MODULES)


def _parents(module: str):
    parts = module.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts) + 1)]


def _graph() -> dict[str, set[str]]:
    """module -> the modules it imports: package modules by full name, others by their top
    package (``torch``, ``mujoco``, ``dm_control``, ...)."""
    graph = {}
    for name, path in MODULES.items():
        out = set()
        for m in _imported_names(name, path):
            if m.split(".")[0] == ROOT_PACKAGE:
                known = [p for p in _parents(m) if p in MODULES]
                out.update(known)
            else:
                out.add(m.split(".")[0])
        out.update(p for p in _parents(name)[:-1] if p in MODULES)
        out.discard(name)
        graph[name] = out
    return graph


GRAPH = _graph()


def _layer(module: str) -> str:
    """The layer of a package module: its subpackage (``logs``, ``runner``, ...), or the
    top-level module's own name; cli.py, commands/ and docgen.py (which documents them) are
    one layer, the CLI; the package's ``__init__`` is ``base``."""
    parts = module.split(".")
    if len(parts) == 1:
        return "base"
    layer = parts[1]
    return "cli" if layer in ("cli", "commands", "docgen") else layer


def _in_layer(layer: str) -> list[str]:
    return [m for m in MODULES if _layer(m) == layer]


def _reach(modules) -> set[str]:
    """Every module (package and outside) that importing ``modules`` may import, through any
    chain of package modules."""
    seen, todo = set(), list(modules)
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo.extend(GRAPH.get(m, ()))
    return seen


def _reached_layers(layer: str) -> set[str]:
    return {_layer(m) for m in _reach(_in_layer(layer)) if m in MODULES} - {layer}


def _outside(layer: str) -> set[str]:
    return {m for m in _reach(_in_layer(layer)) if m not in MODULES}


# Modules every layer may use; they import only each other (and numpy, tomllib, ...).
BASE = {"base", "errors", "checks", "paths", "fileio", "policies", "regime", "params", "datasets", "numerics",
        "progress", "kernel_cache"}
# The chain motion -> robot -> human -> env: each layer imports only the ones before it.
CHAIN = ("motion", "robot", "human", "env")
# Which layers each layer may import (besides BASE): the flow line of docs/CONVENTIONS.md.
ALLOWED = {
    "motion": set(),
    "robot": {"motion"},
    "human": {"motion", "robot"},
    "env": {"motion", "robot", "human"},
    "pvrnn": {"motion"},
    "logs": {"robot"},  # joint names (robot/joints.py, the only place)
    "analysis": {"logs", "motion"},
    "replay": {"logs"},
    "live": {"logs"},
    "video": {"logs", "robot"},
    "runner": {"motion", "robot", "human", "env", "pvrnn", "logs", "live", "analysis"},
    "gym": {"motion", "robot", "human", "env", "pvrnn", "logs", "live", "analysis", "runner"},
    "export": {"logs", "robot", "video"},  # logs to LeRobot / ROS 2 (the videos by the video renderer)
    "bench": {"motion", "robot", "human", "env", "pvrnn", "logs", "live", "analysis", "runner", "gym", "replay",
              "video"},
    "cli": {"motion", "robot", "human", "env", "pvrnn", "logs", "live", "analysis", "runner", "gym", "replay",
            "video", "bench", "export"},
}


def test_the_graph_sees_imports():
    assert "mujoco" in _outside("env") and "dm_control" in _outside("env")
    assert "torch" in _outside("pvrnn")
    assert "torobo_sim.logs.reader" in GRAPH["torobo_sim.analysis.inputs"]
    assert "torobo_sim.logs.rerun_scene" in GRAPH["torobo_sim.live.rerun_sink"]  # a function-local import
    assert {"env", "pvrnn", "logs", "live"} <= _reached_layers("runner")
    assert set(ALLOWED) | BASE == {_layer(m) for m in MODULES}, "a layer of the package has no lane"


def test_every_layer_imports_only_what_its_lane_allows():
    offenders = sorted(f"{m} -> {t}" for m in MODULES if _layer(m) not in BASE for t in GRAPH[m]
                       if t in MODULES and _layer(t) not in BASE | ALLOWED[_layer(m)] | {_layer(m)})
    assert offenders == []


def test_base_modules_import_no_layer():
    offenders = sorted(f"{m} -> {t}" for m in MODULES if _layer(m) in BASE for t in GRAPH[m]
                       if t in MODULES and _layer(t) not in BASE)
    assert offenders == []


def test_motion_robot_human_env_run_one_way():
    for i, layer in enumerate(CHAIN):
        assert _reached_layers(layer) - BASE <= set(CHAIN[:i]), layer


def test_pvrnn_has_no_mujoco():
    assert not {"mujoco", "dm_control"} & _outside("pvrnn")
    assert not _reached_layers("pvrnn") & {"robot", "human", "env", "runner", "gym", "logs", "live"}


def test_logs_have_no_torch_and_no_mujoco():
    assert not {"torch", "mujoco", "dm_control"} & _outside("logs")


def test_analysis_and_replay_read_logs_only():
    for layer in ("analysis", "replay"):
        assert not {"torch", "mujoco", "dm_control"} & _outside(layer), layer
        assert not {"runner", "env", "pvrnn", "gym"} & _reached_layers(layer), layer


def test_viewers_do_not_import_each_other():
    for layer in ("live", "replay", "video"):
        assert not {"live", "replay", "video", "analysis", "runner"} & _reached_layers(layer), layer


def test_env_does_not_import_pvrnn():
    assert "pvrnn" not in _reached_layers("env"), sorted(
        f"{m} -> {t}" for m in _in_layer("env") for t in GRAPH[m] if _layer(t) == "pvrnn")


def test_runner_does_not_import_gym():
    assert "gym" not in _reached_layers("runner"), sorted(
        f"{m} -> {t}" for m in _in_layer("runner") for t in GRAPH[m] if _layer(t) == "gym")


def test_no_import_cycle_between_layers():
    """No two layers import each other, directly or through others."""
    edges = {a: set() for a in ALLOWED.keys() | BASE}
    for m, targets in GRAPH.items():
        edges[_layer(m)].update(_layer(t) for t in targets if t in MODULES and _layer(t) != _layer(m))
    cycles = []
    for a in edges:
        todo, seen = list(edges[a]), set()
        while todo:
            b = todo.pop()
            if b == a:
                cycles.append(a)
                break
            if b not in seen:
                seen.add(b)
                todo.extend(edges[b])
    assert cycles == []
