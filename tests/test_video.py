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
