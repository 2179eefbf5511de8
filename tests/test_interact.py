"""interact, headless: a drag injected the way MuJoCo's viewer makes one on a mouse drag
(select a body, ``mjv_initPerturb``, then ``mjv_movePerturb`` as the mouse moves) goes
through the same path as the mouse's (viewer.perturb -> ViewerLink -> PerturbationHuman ->
mjv_applyPerturbForce), moves the arm, raises E_r and the excess torque, and is logged."""

import mujoco
import numpy as np
import pytest

from torobo_sim import paths
from torobo_sim.cli import main
from torobo_sim.logs import schema
from torobo_sim.logs.reader import iter_topic, read_run, read_transforms
from torobo_sim.logs.scene import rotate
from torobo_sim.runner.interact import HeadlessViewer, run_interactive

MODEL = paths.MODELS_DIR / "pfsm_seed0.pt"
STEPS, GRAB, LET_GO = 90, 30, 70  # network steps: the drag runs over steps 30..69
GRAB_POINT = (0.0, 0.0, 0.15)  # on the left forearm, in its frame: 11 cm from the wrist's grasp site


class ScriptedMouse:
    """What the viewer does for a person: a double-click selects the left forearm at its
    grasp point, Ctrl + right-drag starts a translation perturbation, each mouse move moves
    its reference point (here: upward on the screen, a little every network step)."""

    def __init__(self):
        self.scene = self.camera = self.option = None

    def __call__(self, t, viewer, sim):
        m, d = sim.physics.model.ptr, sim.physics.data.ptr
        if self.scene is None:
            self.scene, self.camera, self.option = mujoco.MjvScene(m, maxgeom=2000), mujoco.MjvCamera(), mujoco.MjvOption()
            self.camera.type, self.camera.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, m.camera("arms").id
        mujoco.mjv_updateScene(m, d, self.option, None, self.camera, mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        p = viewer.perturb
        with viewer.lock():
            if t == GRAB:
                p.select = m.body("left_arm/link_5").id
                p.localpos[:] = GRAB_POINT
                mujoco.mjv_initPerturb(m, d, self.scene, p)
                p.active = int(mujoco.mjtPertBit.mjPERT_TRANSLATE)
            elif GRAB < t < LET_GO:
                mujoco.mjv_movePerturb(m, d, mujoco.mjtMouse.mjMOUSE_MOVE_V, 0.0, -0.004, self.scene, p)
            elif t == LET_GO:
                p.active = 0


def _session(tmp_path, name, mouse):
    viewer = HeadlessViewer()
    res = run_interactive("task1", MODEL, tmp_path / f"{name}.mcap", steps=STEPS, viewer=viewer,
                          realtime=False, on_step=mouse)
    return res, viewer, read_run(res.path)


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("interact")
    return _session(tmp, "dragged", ScriptedMouse()), _session(tmp, "untouched", None)


def test_the_drag_moves_the_arm_and_is_the_logged_human_force(sessions):
    (res, viewer, log), (_, _, calm) = sessions
    s, c = log.steps, calm.steps
    assert res.steps == STEPS and res.ended == "steps" and viewer.syncs >= STEPS * 5  # synced at 50 Hz
    force = s["human_force"]
    during = slice(GRAB + 1, LET_GO)  # row t: the force over the physics of step t (the drag starts at GRAB)
    assert np.all(force[:GRAB] == 0) and np.all(force[LET_GO:] == 0) and np.all(c["human_force"] == 0)
    assert np.all(force[during] > 1.0) and np.all(force[during] <= res.max_force * 1.0001)
    assert set(s["phase"][during]) == {"interaction"} and set(s["phase"][:GRAB]) == {"free"}
    assert np.all(np.isnan(s["human_share"]))  # the person's intent is not known
    assert np.all(s["human_force_vec"][during, 3:] == 0)  # only the dragged (left) arm is pushed
    # the left arm left the path it follows untouched; the right arm is hardly affected
    moved = np.abs(s["q_true"][during, :2] - c["q_true"][during, :2]).max()
    assert moved > np.deg2rad(5), moved
    # the force is drawn from the grab point (its mean over the physics steps between the
    # poses of steps t and t + 1), not from the wrist's grasp site
    names, _times, pos, quat = read_transforms(res.path)
    b = names.index("left_arm/link_5")
    point = lambda t, local: pos[t, b] + rotate(quat[t, b], local)  # noqa: E731
    for t in range(GRAB + 1, LET_GO):
        grab = 0.5 * (point(t, GRAB_POINT) + point(t + 1, GRAB_POINT))
        wrist = 0.5 * (point(t, [0, 0, 0.04]) + point(t + 1, [0, 0, 0.04]))
        drawn = s["hand_pos"][t, :3]
        assert np.linalg.norm(drawn - grab) < 0.01 < 0.08 < np.linalg.norm(drawn - wrist)


def test_the_drag_raises_e_r_and_the_excess_torque(sessions):
    (_, _, log), (_, _, calm) = sessions
    s, c = log.steps, calm.steps
    during = slice(GRAB + 5, LET_GO + 5)
    assert s["recon_error_avg"][during].mean() > 1.5 * c["recon_error_avg"][during].mean()  # 12.7x when written
    assert s["excess_torque"][during].mean() > 5 * c["excess_torque"][during].mean()  # 47x when written
    assert np.array_equal(s["recon_error_avg"][: GRAB + 1], c["recon_error_avg"][: GRAB + 1])  # same until touched


def test_the_session_log_is_a_run_log_with_foxglove_arrows_and_an_overlay(sessions):
    (res, viewer, log), _ = sessions
    assert log.run["mode"] == "interact" and log.run["human"]["max_force"] == res.max_force
    arrows = [len(m.entities[0].arrows) for _t, m in iter_topic(res.path, [schema.HUMAN_FORCE_TOPIC])]
    assert len(arrows) == STEPS and sum(arrows) >= LET_GO - GRAB - 1
    assert arrows[GRAB + 1] == 1 and arrows[0] == 0 and arrows[LET_GO] == 0
    names, values = viewer.texts[0][2], viewer.texts[0][3]
    assert "E_r" in names and "excess torque" in names and "meta-prior w" in names
    assert f"{log.steps['recon_error_avg'][-1]:.4f}" in values
    assert len(viewer.figures) == 2


def test_interact_refuses_bad_input(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "i.mcap"
    for args, words in ((["task1", "--model", str(MODEL), "--out", str(out)], "display"),
                        (["task9", "--model", str(MODEL), "--out", str(out)], "unknown task"),
                        (["task1", "--model", str(tmp_path / "none.pt"), "--out", str(out)], "none.pt"),
                        (["task3", "--model", str(MODEL), "--out", str(out)], "trained on"),
                        (["task1", "--model", str(MODEL), "--out", str(out), "--max-force", "-1"], "max_force"),
                        (["task1", "--model", str(MODEL), "--out", str(tmp_path / "no" / "i.mcap")], "does not exist")):
        assert main(["interact", *args]) == 2, args
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and words in err, err
    out.write_bytes(b"keep")
    assert main(["interact", "task1", "--model", str(MODEL), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and out.read_bytes() == b"keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["i.mcap"]


def test_scripted_hand_is_optional_as_a_second_hand(tmp_path):
    res = run_interactive("task1", MODEL, tmp_path / "two.mcap", steps=115, viewer=HeadlessViewer(),
                          realtime=False, scripted_hand=True)
    s = read_run(res.path).steps
    assert np.all(s["human_force"][:100] == 0) and np.all(s["human_force"][102:] > 1.0)  # task1: it grasps at step 100
    assert set(s["phase"][103:]) == {"interaction"} and set(s["primitive"][103:]) == {"A"}
    assert read_run(res.path).run["human"]["scripted_second_hand"] is True


def test_bench_interact_needs_a_display_and_says_so_in_one_line(capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["bench", "interact", "--quick"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "needs a display" in err[0] and "xvfb-run" in err[0]


def test_the_overlay_reaches_the_viewer_off_the_loop_and_the_newest_wins():
    import threading

    from torobo_sim.runner.interact import OverlaySender

    class SlowViewer(HeadlessViewer):  # as MuJoCo's: the overlay calls wait for the next frame
        def __init__(self):
            super().__init__()
            self.frame, self.shown = threading.Event(), []

        def set_texts(self, texts):
            self.frame.wait(5.0)
            self.shown.append(texts)

    viewer = SlowViewer()
    sender = OverlaySender(viewer)
    for k in range(5):
        sender.set_texts([k])  # never waits on the viewer
    viewer.frame.set()
    sender.close()
    assert viewer.shown[-1] == [4] and len(viewer.shown) <= 2  # the newest; older ones dropped
