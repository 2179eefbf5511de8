"""Test-session set-up: MuJoCo picks its OpenGL backend when it is first imported, and test
modules import it at collection; default it to headless EGL first, as the CLI does."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
