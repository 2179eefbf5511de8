"""``render()`` of the Gymnasium environments: the robot as the simulation poses it now, the
human's force arrows and (meta-prior level) the active regime's border, drawn by the
video's own drawing (``robot.drawing.FrameRenderer``, ``draw_border``) from scene.xml's
``arms`` camera.

- ``render_mode="rgb_array"``: ``render()`` returns the frame, (height, width, 3) uint8.
  Headless, with ``MUJOCO_GL=egl`` (or osmesa) set before mujoco is imported.
- ``render_mode="human"``: each ``reset``/``step`` shows the frame in a window (matplotlib's
  interactive backend) at ``metadata["render_fps"]``; ``render()`` returns None. It needs a
  display: without one (no DISPLAY / WAYLAND_DISPLAY, or a non-interactive matplotlib
  backend) the environment refuses in one line when it is made.

``metadata["render_fps"]`` is the network rate (10 Hz): one frame per environment step.
The class's ``metadata["render_modes"]`` names both modes (what ``gymnasium.make`` checks);
an instance's names those this machine can show (``available_modes``: "human" only with a
display), so Gymnasium's ``check_env``, which makes every declared mode, passes headless.
"""

from __future__ import annotations

import os

import numpy as np

from torobo_sim.errors import UserError
from torobo_sim.robot.model import NETWORK_DT

RENDER_MODES = ("rgb_array", "human")
RENDER_FPS = round(1.0 / NETWORK_DT)  # 10: one frame per network step
METADATA = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}
DEFAULT_SIZE = (480, 360)  # width, height (pixels)


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def available_modes() -> list[str]:
    """The render modes this machine can show: "rgb_array", and "human" with a display."""
    return [m for m in RENDER_MODES if m != "human" or has_display()]


def check_render_mode(render_mode) -> str | None:
    """``render_mode`` itself (None, 'rgb_array' or 'human'), or one UserError line; 'human'
    also needs a display and an interactive matplotlib backend."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise UserError(f"render_mode {render_mode!r}: expected one of {', '.join(RENDER_MODES)} (or None)")
    if render_mode == "human":
        if not has_display():
            raise UserError("render_mode 'human' needs a display (DISPLAY is not set); "
                            "use render_mode='rgb_array' to get the frames headless")
        import matplotlib

        backend = matplotlib.get_backend().lower()
        if backend in ("agg", "pdf", "ps", "svg", "cairo", "template") or backend.startswith("module://matplotlib_inline"):
            raise UserError(f"render_mode 'human' needs an interactive matplotlib backend (MPLBACKEND is {backend!r}); "
                            "unset MPLBACKEND or use render_mode='rgb_array'")
    return render_mode


def check_size(width, height) -> tuple[int, int]:
    for name, v in (("render_width", width), ("render_height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 16 <= v <= 4096:
            raise UserError(f"{name} = {v!r}: expected an integer 16..4096 (pixels)")
    return int(width), int(height)


class EnvView:
    """The frames of one environment: ``frame(sim, obs, regime_rgb)`` draws the simulation
    ``sim`` (``env.sim.Simulation``) with the forces of its observation ``obs`` and, where
    ``regime_rgb`` is given, the regime border; ``show(frame)`` puts it in the window
    ('human'). One MuJoCo renderer serves every episode (each one's model is scene.xml's)."""

    def __init__(self, render_mode, width: int, height: int, camera: str = "arms"):
        self.mode = check_render_mode(render_mode)
        self.width, self.height = check_size(width, height)
        self.camera = camera
        self._frames = None
        self._window = None

    def frame(self, sim, obs, regime_rgb=None) -> np.ndarray:
        from torobo_sim.robot.drawing import FORCE_RGB, FrameRenderer, border_width, draw_border

        model, data = sim.physics.model.ptr, sim.physics.data.ptr
        if self._frames is None:
            self._frames = FrameRenderer(model, self.width, self.height, self.camera)
        pixels = self._frames.render(data, obs.hand_pos, obs.human_force_vec,
                                     FORCE_RGB if regime_rgb is None else regime_rgb)
        if regime_rgb is not None:
            pixels = draw_border(pixels, regime_rgb, border_width(self.height))
        return pixels

    def show(self, pixels: np.ndarray) -> None:
        import matplotlib.pyplot as plt

        if self._window is None or not plt.fignum_exists(self._window[0].number):
            fig, ax = plt.subplots(figsize=(self.width / 100, self.height / 100), dpi=100)
            ax.set_axis_off()
            fig.subplots_adjust(0, 0, 1, 1)
            self._window = (fig, ax.imshow(pixels))
            plt.show(block=False)
        else:
            self._window[1].set_data(pixels)
        plt.pause(1.0 / RENDER_FPS)

    def close(self) -> None:
        if self._frames is not None:
            self._frames.close()
            self._frames = None
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window[0])
            self._window = None
