"""The robot in its hold posture, rendered headless with MuJoCo (``MUJOCO_GL=egl`` unless
set) from a camera of scene.xml to a PNG (``torobo-sim render --out``; docs/scene.png)."""

from __future__ import annotations

import io
import os

from torobo_sim.errors import UserError
from torobo_sim.fileio import atomic_write, check_output_path

MIN_SIZE, MAX_SIZE = 16, 4096  # pixels, each side


def render_posture(out, width: int = 960, height: int = 720, camera: str = "arms", force: bool = False) -> dict:
    """Write ``out`` (PNG, temp file renamed when complete; an existing file only with
    ``force``): the hold posture (``robot.model.hold_posture``) seen from ``camera``, ``width``
    x ``height`` pixels. Returns {"out", "width", "height", "camera"}."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco
    from PIL import Image

    from torobo_sim.robot import model as rm
    from torobo_sim.robot.drawing import offscreen_renderer

    if not (MIN_SIZE <= width <= MAX_SIZE and MIN_SIZE <= height <= MAX_SIZE):
        raise UserError(f"width {width}, height {height}: each must be {MIN_SIZE}..{MAX_SIZE}")
    out = check_output_path(out, force)
    model = rm.load_model()
    if camera not in [model.camera(i).name for i in range(model.ncam)]:
        raise UserError(f"camera {camera!r}: no such camera in the scene")
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    data = mujoco.MjData(model)
    data.qpos[:] = rm.hold_posture(model)
    mujoco.mj_forward(model, data)
    with offscreen_renderer(model, height, width) as renderer:  # one-line error without GL
        renderer.update_scene(data, camera=camera)
        pixels = renderer.render()
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format="PNG")
    with atomic_write(out) as f:
        f.write(buf.getvalue())
    return {"out": out, "width": width, "height": height, "camera": camera}
