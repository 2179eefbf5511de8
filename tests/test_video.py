"""render RUN.mcap --video: an MP4 of a 100-step log that PyAV decodes back with one frame
per step (or per 1/fps), the regime as the frame's colour; the /tf fallback poses the robot
as the joint angles do; bad input is one line, exit 2, nothing written."""

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import av
import numpy as np
import pytest

from torobo_sim import paths
from torobo_sim.cli import main
from torobo_sim.regime import RGB as REGIME_RGB
from conftest import STUDY  # the shipped task files, by name

STEPS = 100
SMALL = ["--width", "320", "--height", "240"]


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    """A 100-step Task 3 run: the human guides from the first step, w switches."""
    from torobo_sim.runner.closed_loop import run_episode

    out = tmp_path_factory.mktemp("video") / "run.mcap"
    run_episode("task3", paths.MODELS_DIR / "task3_seed0.pt", steps=STEPS, out_path=out)
    return out


def decode(path):
    with av.open(str(path)) as c:
        stream = c.streams.video[0]
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
        return frames, stream.codec_context.name, float(stream.average_rate)


def test_video_of_a_100_step_log_has_one_frame_per_step(run_log, tmp_path):
    from torobo_sim.logs.reader import read_run

    out = tmp_path / "run.mp4"
    assert main(["render", str(run_log), "--video", str(out), *SMALL]) == 0
    frames, codec, rate = decode(out)
    assert len(frames) == STEPS and frames[0].shape == (240, 320, 3) and codec == "h264" and rate == 10
    w = read_run(run_log).steps["w"]
    assert len(set(np.round(w, 6))) == 2  # both regimes occur
    for k in range(STEPS):  # the frame's border is the colour of the step's regime
        corner = frames[k][1:3, 1:3].reshape(-1, 3).mean(0)
        want = REGIME_RGB["high" if w[k] >= np.sqrt(1.0 * 0.001) else "low"]
        assert np.abs(corner - want).max() < 40, (k, corner, want)
    assert not [p for p in tmp_path.iterdir() if p.name != "run.mp4"]  # no temp file left


def test_fps_resamples_simulated_time(run_log, tmp_path):
    out = tmp_path / "fast.mp4"
    assert main(["render", str(run_log), "--video", str(out), "--fps", "25", *SMALL]) == 0
    frames, _, rate = decode(out)
    assert len(frames) == 250 and rate == 25  # 10 s of simulated time at 25 frames a second


def test_link_poses_draw_the_robot_as_the_joint_angles_do(run_log):
    import mujoco

    from torobo_sim.logs.reader import read_transforms
    from torobo_sim.robot import model as rm
    from torobo_sim.video.episode import Poser, load_episode

    ep = load_episode(run_log)
    names, _t, pos, quat = read_transforms(run_log)
    by_tf = dataclasses.replace(ep, joints=None, links=(names, pos, quat))
    images = []
    for episode in (ep, by_tf):
        model = rm.load_model()
        data = mujoco.MjData(model)
        poser = Poser(model, data, episode)
        try:
            renderer = mujoco.Renderer(model, height=120, width=160)
        except Exception:  # noqa: BLE001
            pytest.skip("no headless GL here")
        with renderer:
            poser.pose(60)
            renderer.update_scene(data, camera="arms")
            images.append(renderer.render().astype(int))
    assert np.abs(images[0] - images[1]).mean() < 0.5  # the same picture, up to rounding
    assert images[0].std() > 10  # and not an empty one


def test_render_video_refuses_bad_input(run_log, tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n not a log")
    keep = tmp_path / "keep.mp4"
    keep.write_bytes(b"keep")
    from torobo_sim.analysis import synthetic

    bare = synthetic.write_simulated(tmp_path / "bare.mcap", STUDY["task3"], "m", "adaptive", steps=20)  # no robot logged
    cases = [
        ([str(tmp_path / "none.mcap"), "--video", str(tmp_path / "a.mp4")], "no such log file"),
        ([str(junk), "--video", str(tmp_path / "a.mp4")], "junk.mcap"),
        ([str(bare), "--video", str(tmp_path / "a.mp4")], "neither joint angles nor link poses"),
        ([str(run_log), "--video", str(keep)], "--force"),
        ([str(run_log), "--video", str(tmp_path / "a.avi")], ".mp4"),
        ([str(run_log), "--video", str(tmp_path / "a.mp4"), "--fps", "0"], "fps 0"),
        ([str(run_log), "--video", str(tmp_path / "a.mp4"), "--camera", "nope"], "nope"),
        ([str(run_log), "--video", str(tmp_path / "a.mp4"), "--width", "321"], "even"),
        ([str(run_log), "--video", str(tmp_path / "no" / "a.mp4")], "does not exist"),
        ([str(run_log)], "--video"),
        (["--video", str(tmp_path / "a.mp4")], "run log"),
        ([str(run_log), "--video", str(tmp_path / "a.mp4"), "--out", str(tmp_path / "a.png")], "--out"),
    ]
    for args, words in cases:
        assert main(["render", *args]) == 2, args
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and words in err, (args, err)
    assert keep.read_bytes() == b"keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bare.mcap", "junk.mcap", "keep.mp4"]


def test_no_display_for_the_gl_backend_is_one_line(run_log, tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MUJOCO_GL"] = "glfw"  # an on-screen backend, with no display to open
    r = subprocess.run([sys.executable, "-m", "torobo_sim.cli", "render", str(run_log), "--video",
                        str(tmp_path / "a.mp4"), *SMALL], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "cannot render headless with MUJOCO_GL=glfw" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not list(Path(tmp_path).iterdir())


def test_force_arrows_up_to_150_n_stay_inside_the_frame(run_log):
    """Issue 25: arrows left the frame at 140 N and hid in the forearm at 30 N. Every 150 N
    arrow, in any axis direction from either wrist at any step of the log (Task 3: the arms
    raised), ends inside the arms camera's frame above the plot strip (the bottom 20 %);
    every force shows at least ARROW_BASE beyond the wrist."""
    import mujoco

    from torobo_sim.logs.reader import read_run
    from torobo_sim.robot import drawing
    from torobo_sim.robot import model as rm

    assert drawing.arrow_length(1e-3) == pytest.approx(drawing.ARROW_BASE, abs=1e-5) and drawing.ARROW_BASE >= 0.1
    assert drawing.arrow_length(150.0) == drawing.arrow_length(400.0) == pytest.approx(0.33)
    assert "150 N" in drawing.legend_text()
    model = rm.load_model()
    data = mujoco.MjData(model)
    data.qpos[:] = rm.hold_posture(model)
    mujoco.mj_forward(model, data)
    hands = read_run(run_log).steps["hand_pos"].reshape(-1, 2, 3)
    width, height = 960, 720
    directions = np.vstack([np.eye(3), -np.eye(3)])
    for p in hands.reshape(-1, 3):
        for u in directions:
            c, r = drawing.project(model, data, "arms", p + drawing.arrow_length(150.0) * u, width, height)
            assert 0 <= c < width and 0 <= r < 0.8 * height, (p, u, c, r)


def test_strip_plots_have_y_ticks(run_log):
    from torobo_sim.video.episode import PLOTS, OverlayPainter, load_episode

    painter = OverlayPainter(load_episode(run_log), 640, 480)
    assert painter.ticks("w") == [(0.001, "0.001"), (1.0, "1")]
    top_torque = float(np.nanmax(painter.ep.series["excess_torque"]))
    assert painter.ticks("excess_torque") == [(0.0, "0"), (top_torque, f"{top_torque:.3g}")]
    assert [v for v, _ in painter.ticks("regulator_input")][1:3] == [painter.ep.regulation["thr_low"],
                                                                      painter.ep.regulation["thr_high"]]
    strip = np.asarray(painter.strip)
    top, bottom = painter._plot_rows
    h = painter.small.size
    for (key, _), (x0, _) in zip(PLOTS, painter.panels):  # light label pixels at the top and bottom ticks
        for y0 in (top + 1, bottom - h - 1):
            box = strip[y0:y0 + h, x0 + 7:x0 + 7 + 3 * h, :3]
            assert (box.min(axis=-1) > 150).any(), (key, y0)


def test_a_drawn_arrow_is_as_long_as_arrow_length():
    """The arrow's pixels reach the projection of its tip, arrow_length(|F|) from the wrist
    (MuJoCo draws a connector arrow to half its from-to distance: MJ_ARROW_DRAWN)."""
    import mujoco

    from torobo_sim.robot import drawing
    from torobo_sim.robot import model as rm

    model = rm.load_model()
    data = mujoco.MjData(model)
    data.qpos[:] = rm.hold_posture(model)
    mujoco.mj_forward(model, data)
    p, up = np.array([0.6, 0.0, 1.2]), np.array([0.0, 0.0, 1.0])
    with drawing.FrameRenderer(model, 480, 360) as frames:
        img = frames.render(data, [p], [100.0 * up]).astype(int)
    rows = np.nonzero(np.all(np.abs(img - np.array(drawing.FORCE_RGB)) <= 60, axis=-1))[0]
    _, r0 = drawing.project(model, data, "arms", p, 480, 360)
    _, r1 = drawing.project(model, data, "arms", p + drawing.arrow_length(100.0) * up, 480, 360)
    drawn = (rows.max() - rows.min()) / (r0 - r1)
    assert 0.85 < drawn < 1.1, drawn
