"""Make docs/interact.png: ``torobo-sim interact`` under Xvfb, a person's drag played with
real X mouse events (xdotool), the screenshot taken mid-drag (ImageMagick's ``import``).

    apt-get install -y xvfb xdotool imagemagick
    xvfb-run -s "-screen 0 1280x800x24" .venv/bin/python docs/interact_screenshot.py OUT.png [RUN.mcap]

The mouse goes where the left forearm is on screen at that moment (its grab point projected
through the viewer's camera), double-clicks it (select), then holds Ctrl + the right button and
moves up and outward, as a person pulls the arm (clicking again until the viewer has
selected it: the arm moves, and a click can miss); the session's log shows the pull as the human
force. Nothing here is used by the package.
"""

from __future__ import annotations

import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from torobo_sim import paths
from torobo_sim.runner.interact import run_interactive

GRAB_POINT = np.array([0.0, 0.0, 0.15])  # on the left forearm, in its frame
SELECT_FROM, DRAG_STEPS, SHOT_AFTER, STEPS = 25, 36, 34, 120  # network steps
def xdo(*args) -> None:
    subprocess.run(["xdotool", *map(str, args)], check=True)


def pixel(viewer, model, data, point) -> tuple[int, int]:
    """Window pixel of a world point, through the viewer's free camera (pinhole, fovy)."""
    cam = viewer.cam
    az, el = math.radians(cam.azimuth), math.radians(cam.elevation)
    forward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    eye = np.array(cam.lookat) - cam.distance * forward
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    v = np.asarray(point) - eye
    vp = viewer.viewport
    f = 0.5 * vp.height / math.tan(math.radians(model.vis.global_.fovy) / 2)
    x = vp.width / 2 + f * v @ right / (v @ forward)
    y = vp.height / 2 - f * v @ up / (v @ forward)
    return int(round(x)), int(round(y))


class Person:
    """Double-clicks the left forearm (again each step until the viewer has selected a left
    arm link: the arm moves, and a click can miss), then drags it for DRAG_STEPS steps."""

    def __init__(self, shot: Path):
        self.shot, self.start, self.selected_at = shot, None, None

    def __call__(self, t, viewer, sim):
        m, d = sim.physics.model.ptr, sim.physics.data.ptr
        b = m.body("left_arm/link_5").id
        here = pixel(viewer, m, d, d.xpos[b] + d.xmat[b].reshape(3, 3) @ GRAB_POINT)
        if t < SELECT_FROM:
            return
        if self.selected_at is None:
            with viewer.lock():
                sel = int(viewer.perturb.select)
            if sel > 0 and m.body(sel).name.startswith("left_arm/"):
                self.selected_at, self.start = t, here
                xdo("mousemove", *here, "keydown", "ctrl", "mousedown", 3)
            else:  # a double click: both presses in one burst, as one poll of the viewer sees them
                xdo("mousemove", *here, "mousedown", 1, "mouseup", 1, "mousedown", 1, "mouseup", 1)
            return
        k = t - self.selected_at
        if k <= DRAG_STEPS:
            xdo("mousemove", self.start[0] + 4 * k, self.start[1] - 5 * k)
            if k == SHOT_AFTER:
                subprocess.run(["import", "-window", "root", "-crop",
                                f"{viewer.viewport.width}x{viewer.viewport.height}+0+0", "+repage", str(self.shot)],
                               check=True)
            if k == DRAG_STEPS:
                xdo("mouseup", 3, "keyup", "ctrl")


def main(argv):
    shot = Path(argv[0])
    log = Path(argv[1]) if len(argv) > 1 else Path(tempfile.mkdtemp()) / "interact.mcap"
    res = run_interactive("task1", paths.MODELS_DIR / "pfsm_seed0.pt", log, steps=STEPS, force=True,
                          on_step=Person(shot))
    from torobo_sim.logs.reader import read_run

    s = read_run(res.path).steps
    print(f"{shot}: {res.steps} steps; peak human force {s['human_force'].max():.1f} N, E_r up to "
          f"{s['recon_error_avg'][SELECT_FROM:].max():.4f}, excess torque up to {s['excess_torque'][SELECT_FROM:].max():.1f} "
          f"N*m, w down to {s['w'].min():g}; log {res.path}")
    return 0 if s["human_force"].max() > 0 else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
