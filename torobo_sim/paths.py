"""Where the repository's data folders are (assets, tasks, models).

The package is installed editable (``pip install -e .``), so these live beside it in the
checkout; ``TOROBO_SIM_ROOT`` points elsewhere if needed.
"""

import os
from pathlib import Path

ROOT = Path(os.environ.get("TOROBO_SIM_ROOT", Path(__file__).resolve().parents[1]))
MJCF_DIR = ROOT / "assets" / "mjcf"
SCENE_XML = MJCF_DIR / "scene.xml"
ROBOT_XML = MJCF_DIR / "torobo.xml"
TASKS_DIR = ROOT / "tasks"


def tasks_dir() -> Path:
    """The folder of task files: ``TOROBO_SIM_TASKS`` if set (a folder of your own tasks),
    else the checkout's tasks/. Read at each call, so a test can point it elsewhere."""
    return Path(os.environ.get("TOROBO_SIM_TASKS") or TASKS_DIR)


MODELS_DIR = ROOT / "models"
ANALYSIS_DIR = ROOT / "analysis"
