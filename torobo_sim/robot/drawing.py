"""The robot drawn with MuJoCo, the one drawing every rendered view shares: an episode's
video from its log (``video.episode``) and the Gymnasium environments' ``render()``
(``gym``). A camera of scene.xml sees the MuJoCo model posed as given; the human's force at
each wrist is an arrow; the active regime is a coloured border.

``FrameRenderer(model, width, height, camera, quality)`` draws frames of one size;
``offscreen_renderer`` opens MuJoCo's renderer or says in one line why the GL backend
(``MUJOCO_GL``) cannot. Headless rendering needs ``MUJOCO_GL=egl`` (or osmesa) set before
mujoco is first imported.
"""

from __future__ import annotations

import os

import numpy as np

from torobo_sim.errors import UserError

QUALITIES = ("fast", "full")  # fast: no shadows, no anti-aliasing; full: scene.xml's own settings
ARROW_RADIUS = 0.015  # m
# Force arrows: every force shows ARROW_BASE beyond the wrist (so 30 N does not hide in the
# forearm), then ARROW_PER_N per N up to FORCE_MAX, so that 0-150 N stays inside the frame
# of the arms camera (tests/test_video.py); stronger forces are drawn at FORCE_MAX's length.
ARROW_BASE = 0.12  # m
ARROW_PER_N = 0.0014  # m per N
FORCE_MAX = 150.0  # N
# MuJoCo (4.0.1) draws a connector arrow (mjv_connector) to half of its from-to distance; the
# connector is given 1 / MJ_ARROW_DRAWN of the length wanted (tests/test_video.py measures it).
MJ_ARROW_DRAWN = 0.5
# The arrows' colour where no regime colours them (the robot-level environments): tab:red.
FORCE_RGB = (214, 39, 40)


def border_width(height: int) -> int:
    """The regime border's width in pixels for a frame ``height`` pixels tall."""
    return max(4, height // 70)


def draw_border(pixels: np.ndarray, rgb, width: int) -> np.ndarray:
    """``pixels`` (H, W, 3) uint8 with a ``width``-pixel border of colour ``rgb`` (in place;
    returned)."""
    c = np.asarray(rgb, dtype=np.uint8)
    pixels[:width], pixels[-width:], pixels[:, :width], pixels[:, -width:] = c, c, c, c
    return pixels


def arrow_length(force: float) -> float:
    """The drawn length (m) of a force of magnitude F (N):

        L(F) = ARROW_BASE + ARROW_PER_N * min(F, FORCE_MAX)
    """
    return ARROW_BASE + ARROW_PER_N * min(float(force), FORCE_MAX)


def legend_text() -> str:
    """What the arrows' length means, for a legend."""
    return (f"arrows: {100 * ARROW_BASE:.0f} cm + {1000 * ARROW_PER_N:g} mm/N "
            f"(150 N = {100 * arrow_length(150.0):g} cm, capped at {FORCE_MAX:g} N)")


def add_force_arrows(scene, hand_pos, force_vec, rgb) -> int:
    """The human's force at each wrist (``force_vec`` (2, 3) N, world, acting at ``hand_pos``
    (2, 3) m) as an arrow along it, ``arrow_length(|F|)`` long, in the MuJoCo scene, coloured
    ``rgb``. Returns the arrows added."""
    import mujoco

    added = 0
    for p, f in zip(np.asarray(hand_pos, float), np.asarray(force_vec, float)):
        magnitude = float(np.linalg.norm(f))
        if magnitude < 1e-6 or scene.ngeom >= scene.maxgeom:
            continue
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                            np.array([*(c / 255 for c in rgb), 1.0], dtype=np.float32))
        reach = arrow_length(magnitude) / MJ_ARROW_DRAWN
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_ARROW, ARROW_RADIUS, p, p + reach * f / magnitude)
        scene.ngeom += 1
        added += 1
    return added


class FrameRenderer:
    """Frames ``width`` x ``height`` of ``model`` from ``camera``: ``render(data, hand_pos,
    force_vec, arrow_rgb, scale)`` -> (H, W, 3) uint8, the model as ``data`` poses it with the
    force arrows. ``quality`` 'fast' draws without shadows and anti-aliasing (on a software
    OpenGL such as Mesa's llvmpipe about 0.05 s a 960x720 frame, against 0.4 s), 'full' as
    scene.xml sets. The model's offscreen buffer is enlarged to fit (rendering only)."""

    def __init__(self, model, width: int, height: int, camera: str = "arms", quality: str = "fast"):
        if quality not in QUALITIES:
            raise UserError(f"quality {quality!r}: expected one of {', '.join(QUALITIES)}")
        cameras = [model.camera(i).name for i in range(model.ncam)]
        if camera not in cameras:
            raise UserError(f"camera {camera!r}: no such camera in the scene (expected one of {', '.join(cameras)})")
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        if quality == "fast":
            model.vis.quality.offsamples = 0
        self.model, self.width, self.height, self.camera, self.quality = model, width, height, camera, quality
        self.renderer = offscreen_renderer(model, height, width)

    def render(self, data, hand_pos=None, force_vec=None, arrow_rgb=FORCE_RGB) -> np.ndarray:
        import mujoco

        r = self.renderer
        r.update_scene(data, camera=self.camera)
        if self.quality == "fast":
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        if hand_pos is not None and force_vec is not None:
            add_force_arrows(r.scene, hand_pos, force_vec, arrow_rgb)
        return r.render()

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def project(model, data, camera: str, point, width: int, height: int) -> tuple[float, float]:
    """The pixel (column, row) at which ``camera`` sees the world ``point`` in a ``width`` x
    ``height`` frame (pinhole: f = (H / 2) / tan(fovy / 2); MuJoCo cameras look along -z)."""
    cam = model.camera(camera).id
    rel = np.asarray(data.cam_xmat[cam]).reshape(3, 3).T @ (np.asarray(point, float) - data.cam_xpos[cam])
    f = 0.5 * height / np.tan(np.deg2rad(model.cam_fovy[cam]) / 2)
    return 0.5 * width + f * rel[0] / -rel[2], 0.5 * height - f * rel[1] / -rel[2]


def offscreen_renderer(model, height: int, width: int):
    """A ``mujoco.Renderer``, or one UserError line where the GL backend (MUJOCO_GL) cannot
    open: an on-screen backend (glfw) without a display, no EGL/OSMesa library."""
    import warnings

    import mujoco

    backend = os.environ.get("MUJOCO_GL", "")
    try:
        from mujoco.rendering.classic import gl_context

        chosen = gl_context._MUJOCO_GL or "glfw"  # fixed when mujoco was first imported
    except (ImportError, AttributeError):
        chosen = backend
    if chosen != (backend or "glfw"):
        raise UserError(f"cannot render headless: mujoco was imported with MUJOCO_GL={chosen!r} before "
                        f"MUJOCO_GL={backend!r} was set; set MUJOCO_GL before importing mujoco")
    if backend == "glfw" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UserError("cannot render headless with MUJOCO_GL=glfw: it needs a display (DISPLAY is not set); "
                        "use MUJOCO_GL=egl or osmesa")
    try:
        with warnings.catch_warnings():  # glfw reports through warnings as well as the exception
            warnings.simplefilter("ignore")
            return mujoco.Renderer(model, height=height, width=width)
    except Exception as e:  # noqa: BLE001 - no GL for this MUJOCO_GL: one line
        raise UserError(f"cannot render headless with MUJOCO_GL={backend}: "
                        f"{str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
