"""The package's layers: nothing but the CLI imports the CLI layer (``torobo_sim.commands``)."""

import ast
from pathlib import Path

import torobo_sim

PACKAGE = Path(torobo_sim.__file__).parent


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def test_library_does_not_import_the_cli_layer():
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if rel.parts[0] == "commands" or rel.name == "cli.py":
            continue
        offenders += [f"{rel}: {m}" for m in _imports(path) if m.startswith("torobo_sim.commands")]
    assert offenders == []
    assert any(m.startswith("torobo_sim.runner") for m in _imports(PACKAGE / "commands" / "run.py"))  # the check sees imports
