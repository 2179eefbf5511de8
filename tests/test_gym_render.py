"""Rendered Gymnasium environments (``torobo_sim.gym.render``): a frame shows the robot and,
during contact, the human's force arrows where the camera sees them (pixel colour); the
meta-prior level draws the regime border; RecordVideo writes an MP4; "human" without a
display is one line. (check_env with render_mode="rgb_array" on every id: tests/test_gym.py.)"""

import os

import gymnasium
import numpy as np
import pytest

import torobo_sim.gym  # noqa: F401
from torobo_sim.errors import UserError
from torobo_sim.gym.render import RENDER_FPS
from torobo_sim.regime import RGB as REGIME_RGB
from torobo_sim.robot.drawing import FORCE_RGB, arrow_length, border_width, project

CONTACT_STEP = 106  # Task 1: free for 100 steps, then the human pulls (over 100 N here)


def _run(env, steps, action):
    env.reset(seed=0)
    for _ in range(steps):
        env.step(action)
    return env.unwrapped


def _arrow_pixels(base, sim, obs, width, height):
    """Pixels (row, col) on each wrist's arrow: 30..90 % of its drawn length along the force."""
    model, data = sim.physics.model.ptr, sim.physics.data.ptr
    out = []
    for p, f in zip(obs.hand_pos, obs.human_force_vec):
        u, length = f / np.linalg.norm(f), arrow_length(np.linalg.norm(f))
        pts = [project(model, data, "arms", p + d * length * u, width, height) for d in np.linspace(0.3, 0.9, 13)]
        out.append([(int(round(r)), int(round(c))) for c, r in pts if 0 <= r < height and 0 <= c < width])
    return out


def _close(pixel, rgb, tol=40):
    return bool(np.all(np.abs(pixel.astype(int) - np.array(rgb)) <= tol))


def test_frame_shows_the_robot_and_the_force_arrows_during_contact():
    env = gymnasium.make("torobo_sim/Task1-v0", render_mode="rgb_array", max_steps=CONTACT_STEP + 2)
    assert env.metadata["render_fps"] == RENDER_FPS == 10
    env.reset(seed=0)
    quiet = env.render()
    assert quiet.shape == (360, 480, 3) and quiet.dtype == np.uint8
    floor = env.unwrapped.view._frames.render(env.unwrapped._sim.physics.data.ptr)  # nothing but the scene
    assert np.mean(np.any(quiet != floor, axis=-1)) < 1e-3  # no force yet: no arrow (GL's first frame varies a little)
    base = _run(env, CONTACT_STEP, np.zeros(4))
    obs = base._obs
    assert np.all(obs.human_force > 50)
    frame = env.render()
    bare = base.view._frames.render(base._sim.physics.data.ptr)  # the same state without the arrows
    # the robot: its white links fill a good part of the frame's middle
    white = np.all(frame[60:300, 150:350] > 200, axis=-1).mean()
    assert white > 0.05
    for pixels in _arrow_pixels(base, base._sim, obs, 480, 360):
        on_arrow = [(r, c) for r, c in pixels if _close(frame[r, c], FORCE_RGB)]
        assert on_arrow, "no pixel of the arrow's colour along a wrist's force"
        assert all(not _close(bare[r, c], FORCE_RGB) for r, c in on_arrow)  # drawn by the arrow, not the scene
    env.close()


def test_meta_prior_frame_has_the_regime_border_and_arrows_in_its_colour():
    env = gymnasium.make("torobo_sim/MetaPrior-Task1-v0", render_mode="rgb_array", max_steps=CONTACT_STEP + 2,
                         render_width=320, render_height=240)
    base = _run(env, CONTACT_STEP - 1, np.array([-1.0]))  # the normalised action's low end: w = w_L
    assert base.rows[-1]["w"] == base.params.w_low
    frame = env.render()
    assert frame.shape == (240, 320, 3)
    b = border_width(240)
    low = REGIME_RGB["low"]
    for edge in (frame[:b], frame[-b:], frame[:, :b], frame[:, -b:]):
        assert np.all(edge == np.array(low, dtype=np.uint8))
    hits = [(r, c) for pixels in _arrow_pixels(base, base._ep.sim, base._ep.obs, 320, 240) for r, c in pixels
            if _close(frame[r, c], low, tol=60)]
    assert hits  # an arrow in the low-w regime's orange
    env.step(np.array([1.0]))  # w_H: the border turns green
    assert np.all(env.render()[:b] == np.array(REGIME_RGB["high"], dtype=np.uint8))
    env.close()


def test_record_video_writes_an_mp4(tmp_path):
    import av
    from gymnasium.wrappers import RecordVideo

    env = gymnasium.make("torobo_sim/Task3-v0", render_mode="rgb_array", max_steps=12)
    env = RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda k: True, disable_logger=True)
    env.reset(seed=1)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(np.zeros(4))
        done = term or trunc
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1
    with av.open(str(videos[0])) as c:
        stream = c.streams.video[0]
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(stream)]
        assert (stream.codec_context.width, stream.codec_context.height) == (480, 360)
        assert float(stream.average_rate) == pytest.approx(RENDER_FPS)
    assert len(frames) == 13  # reset's frame and one per step
    assert frames[0].mean() > 20  # a picture, not a black frame


def test_human_mode_needs_a_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    for env_id in ("torobo_sim/Task1-v0", "torobo_sim/MetaPrior-Task1-v0"):
        with pytest.raises(UserError, match="needs a display") as e:
            gymnasium.make(env_id, render_mode="human")
        assert "\n" not in str(e.value)
        assert gymnasium.make(env_id, max_steps=4).unwrapped.metadata["render_modes"] == ["rgb_array"]
    with pytest.raises(UserError, match="render_mode 'video'"):
        torobo_sim.gym.TaskEnv("task1", render_mode="video")


def test_human_mode_refuses_a_non_interactive_backend(monkeypatch):
    monkeypatch.setenv("DISPLAY", os.environ.get("DISPLAY", ":99"))
    import matplotlib

    monkeypatch.setattr(matplotlib, "get_backend", lambda: "agg")
    with pytest.raises(UserError, match="interactive matplotlib backend"):
        torobo_sim.gym.TaskEnv("task1", render_mode="human")


def test_no_render_mode_renders_nothing():
    env = gymnasium.make("torobo_sim/Task1-v0", max_steps=4)
    env.reset(seed=0)
    assert env.render() is None
    assert env.unwrapped.view._frames is None  # no GL context opened
