"""Interactive mode: the person at MuJoCo's viewer is the human.

MuJoCo's mouse perturbation is the guiding force: double-click an arm link to select it,
then Ctrl + right-drag pulls it (Ctrl + left-drag twists it). The viewer keeps the drag in its
``mjvPerturb``; the physics loop turns it into a force with MuJoCo's own
``mjv_applyPerturbForce`` (the spring the viewer itself uses) at every physics step, on the
selected arm body only, capped at the task's human ``max_force``. That force is the human
force of the run: it moves the arm against the impedance controller, so the PV-RNN's
observations leave its predictions, E_r rises, the regulator may drop w, and the excess
torque rises. The PV-RNN, its error regression and the regulator run at the network rate
(10 Hz of simulated time, paced to the wall clock), and w, E_r and the excess torque are
drawn over the viewer (text and two figures).

Data path, the same for the mouse and for the headless test:

    viewer.perturb (edited by the mouse, or by a script through mjv_initPerturb /
    mjv_movePerturb, as the viewer does)
      -> ViewerLink (every ``SYNC_EVERY`` physics steps: copied under the viewer's lock,
         viewer synced, time paced)
      -> PerturbationHuman.physics_step (mjv_applyPerturbForce, cap, per-arm force)
      -> the observation's human force -> the step record -> the MCAP log,
    and the overlay (w, E_r, excess torque) back to the viewer from a thread of its own
    (``OverlaySender``: the viewer's overlay calls wait for its next frame, which under
    software OpenGL is slower than the 10 Hz loop).

The scripted human is off; ``scripted_hand=True`` keeps it as a second hand (the task's
schedule), its force added to the person's.
"""

from __future__ import annotations

import contextlib
import copy
import math
import os
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torobo_sim import regime as regimes
from torobo_sim.errors import UserError
from torobo_sim.runner.episode import StepHooks

SYNC_EVERY = 10  # physics steps between viewer syncs: 50 Hz at 500 Hz physics
ARMS = ("left_arm/", "right_arm/")
DEFAULT_MAX_STEPS = 36_000  # one hour at 10 Hz
HISTORY = 100  # network steps shown in the viewer's figures
VIEW_LOOKAT, VIEW_DISTANCE, VIEW_AZIMUTH, VIEW_ELEVATION = (0.3, 0.0, 0.85), 2.6, 141.0, -14.0


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class PerturbationHuman:
    """Stands in for ``ScriptedHuman`` in the physics loop (same interface: ``reset``,
    ``set_intention``, ``physics_step``, ``force``, ``force_sum``, ``site_ids``, ``body_ids``).

    ``pert`` is the perturbation in force now (an ``mjvPerturb``, set by ``ViewerLink``).
    Per physics step: the robot's external forces are cleared, the second hand (if any)
    applies its own, then ``mjv_applyPerturbForce`` gives the perturbation's wrench on the
    selected body (force at the grab point and its moment about the body's centre of mass),
    scaled down to at most ``max_force`` N, added to that body's ``xfrc_applied``. Its force
    is counted as the human force of the arm the body belongs to (left, right); bodies that
    are not arm links are not pushed. ``point_sum`` / ``pushed`` give the mean grab point."""

    def __init__(self, model, data, max_force: float, second_hand=None, on_physics_step=None):
        import mujoco

        from torobo_sim.robot import model as rm

        if not (math.isfinite(max_force) and max_force > 0):
            raise UserError(f"max_force {max_force}: must be a positive number of newtons")
        self._mj = mujoco
        self.model, self.data, self.max_force = model, data, float(max_force)
        self.second_hand, self.on_physics_step = second_hand, on_physics_step
        self.site_ids = np.array([model.site(s).id for s in rm.HAND_SITES])
        self.body_ids = np.array([model.site_bodyid[i] for i in self.site_ids])
        self.robot_bodies = rm.robot_body_ids(model)
        self.arm_of = np.full(model.nbody, -1)
        for b in range(model.nbody):
            for side, prefix in enumerate(ARMS):
                if model.body(b).name.startswith(prefix):
                    self.arm_of[b] = side
        self.pert = mujoco.MjvPerturb()
        mujoco.mjv_defaultPerturb(self.pert)
        self.force = np.zeros((2, 3))
        self.force_sum = np.zeros((2, 3))  # summed over physics steps; the physics loop zeroes it
        self.point_sum = np.zeros((2, 3))
        self.pushed = np.zeros(2, dtype=int)
        self.active = False

    @property
    def follows_schedule(self) -> bool:
        """Whether the task's schedule describes what this human does: only through the
        scripted second hand; the person's intent is not known."""
        return self.second_hand is not None

    def reset(self) -> None:
        self.force[:] = 0.0
        self.data.xfrc_applied[self.robot_bodies] = 0.0
        if self.second_hand is not None:
            self.second_hand.reset()

    def set_intention(self, x) -> None:
        if self.second_hand is not None:
            self.second_hand.set_intention(x)

    def begin_network_step(self) -> None:
        """Start counting a new network step's grab points."""
        self.point_sum[:] = 0.0
        self.pushed[:] = 0

    def perturbation_wrench(self):
        """(arm 0/1 or -1, wrench (6,) N and N*m, grab point (3,) world) of ``pert`` now."""
        p, d = self.pert, self.data
        sel = int(p.select)
        if not p.active or sel <= 0 or sel >= self.model.nbody or self.arm_of[sel] < 0:
            return -1, None, None
        row = d.xfrc_applied[sel].copy()
        d.xfrc_applied[sel] = 0.0
        self._mj.mjv_applyPerturbForce(self.model, d, p)  # writes the perturbation into the row
        wrench = d.xfrc_applied[sel].copy()
        d.xfrc_applied[sel] = row
        norm = float(np.linalg.norm(wrench[:3]))
        if norm > self.max_force:
            wrench *= self.max_force / norm
        point = d.xpos[sel] + d.xmat[sel].reshape(3, 3) @ p.localpos
        return int(self.arm_of[sel]), wrench, point

    def physics_step(self, k: int) -> None:
        if self.on_physics_step is not None:
            self.on_physics_step(k)
        d = self.data
        d.xfrc_applied[self.robot_bodies] = 0.0
        self.force[:] = 0.0
        if self.second_hand is not None:
            if k == 0:
                self.second_hand.force_sum[:] = 0.0
            self.second_hand.physics_step(k)
            self.force += self.second_hand.force
        arm, wrench, point = self.perturbation_wrench()
        if arm >= 0:
            d.xfrc_applied[int(self.pert.select)] += wrench
            self.force[arm] += wrench[:3]
            self.point_sum[arm] += point
            self.pushed[arm] += 1
        self.active = arm >= 0
        self.force_sum += self.force


class HeadlessViewer:
    """The viewer's interface without a window (tests, scripts): a perturbation that a
    script edits as the mouse does, a no-op sync, and the last overlay set."""

    def __init__(self):
        import mujoco

        self.perturb = mujoco.MjvPerturb()
        mujoco.mjv_defaultPerturb(self.perturb)
        self.texts, self.figures = [], []
        self.viewport = mujoco.MjrRect(0, 0, 1280, 800)
        self.syncs = 0
        self._running = True

    def lock(self):
        return contextlib.nullcontext()

    def sync(self, state_only: bool = False) -> None:
        self.syncs += 1

    def is_running(self) -> bool:
        return self._running

    def set_texts(self, texts) -> None:
        self.texts = texts

    def set_figures(self, figures) -> None:
        self.figures = figures

    def close(self) -> None:
        self._running = False


class ViewerLink:
    """Called by the physics loop at every physics step k; every ``SYNC_EVERY`` steps it
    copies the viewer's perturbation into the human (under the viewer's lock), syncs the
    viewer, and (``realtime``) sleeps so that simulated time keeps up with the wall clock
    (never ahead of it; a loop that falls behind just runs slower)."""

    def __init__(self, viewer, human: PerturbationHuman, data, realtime: bool = True):
        self.viewer, self.human, self.data, self.realtime = viewer, human, data, realtime
        self._t0_wall = self._t0_sim = None

    def __call__(self, k: int) -> None:
        if k % SYNC_EVERY:
            return
        with self.viewer.lock():
            self.human.pert = copy.copy(self.viewer.perturb)
        self.viewer.sync()
        if self.realtime:
            now, sim_t = time.perf_counter(), float(self.data.time)
            if self._t0_wall is None:
                self._t0_wall, self._t0_sim = now, sim_t
            ahead = (sim_t - self._t0_sim) - (now - self._t0_wall)
            if ahead > 0:
                time.sleep(ahead)
            elif ahead < -0.5:  # fell behind (slow step): re-anchor instead of racing to catch up
                self._t0_wall, self._t0_sim = now, sim_t


class OverlaySender:
    """Hands the overlay to the viewer from a thread of its own. MuJoCo's ``set_texts`` and
    ``set_figures`` wait for the viewer's next frame (they release the GIL while they wait);
    under software OpenGL (Xvfb, no GPU) a frame of this scene takes about half a second, and
    calling them from the loop held the 10 Hz loop to about 2 Hz. The loop only leaves the
    newest overlay here (``set_texts``, ``set_figures``, as the viewer's); the thread passes it
    on, dropping any older one it has not passed on yet (the viewer shows the newest).
    ``close`` passes on the last one and waits for the thread."""

    def __init__(self, viewer):
        self.viewer = viewer
        self._pending: dict = {}
        self._closed = False
        self._cv = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="interact-overlay", daemon=True)
        self._thread.start()

    @property
    def viewport(self):
        return self.viewer.viewport

    def set_texts(self, texts) -> None:
        self._put("texts", texts)

    def set_figures(self, figures) -> None:
        self._put("figures", figures)

    def _put(self, key: str, value) -> None:
        with self._cv:
            self._pending[key] = value
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._pending and not self._closed:
                    self._cv.wait()
                if not self._pending:
                    return
                items, self._pending = self._pending, {}
            try:
                if "texts" in items:
                    self.viewer.set_texts(items["texts"])
                if "figures" in items:
                    self.viewer.set_figures(items["figures"])
            except Exception:  # noqa: BLE001 - the window was closed under it: nothing left to draw on
                return

    def close(self, timeout: float = 5.0) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()
        self._thread.join(timeout)


class Overlay:
    """w, E_r, the excess torque and the force, as text and two figures over the viewer: the
    E_r the regulator reads (``regulator_input``: the window-mean E_r, or its online form
    where the task says so) against its two thresholds, and the excess torque."""

    def __init__(self, regulation):
        self.regulation = regulation
        self.thresholds = (float(regulation.thr_low), float(regulation.thr_high))
        self.er, self.tau = deque(maxlen=HISTORY), deque(maxlen=HISTORY)

    @staticmethod
    def _figure(title, lines, y_max):
        """An mjvFigure of ``lines`` [(values, rgb, name)] over the last HISTORY steps; the y
        range starts at [0, y_max] and extends to the data."""
        import mujoco

        fig = mujoco.MjvFigure()
        mujoco.mjv_defaultFigure(fig)
        fig.title = title
        fig.flg_extend = 1
        fig.flg_legend = 1
        fig.gridsize = [2, 3]
        fig.figurergba[:] = [0.1, 0.1, 0.1, 0.6]
        fig.range[0] = [-(HISTORY - 1), 0]
        fig.range[1] = [0, y_max]
        fig.xlabel = "network steps"
        for i, (values, rgb, name) in enumerate(lines):
            n = len(values)
            fig.linepnt[i] = n
            fig.linergb[i] = rgb
            fig.linename[i] = name
            fig.linedata[i][: 2 * n: 2] = np.arange(n) - (n - 1)
            fig.linedata[i][1: 2 * n: 2] = values
        return fig

    def update(self, viewer, record: dict, force_lr) -> None:
        import mujoco

        self.er.append(record.get("regulator_input", record["recon_error_avg"]))
        self.tau.append(record["excess_torque"])
        regime = regimes.name_of(record["w"], self.regulation.w_high, self.regulation.w_low)
        names = "step\nmeta-prior w\nregime\nE_r\nE_r the regulator reads\nexcess torque\nforce left / right"
        values = (f"{record['step']}\n{record['w']:.3g}\n{regime}\n{record['recon_error_avg']:.4f}\n"
                  f"{self.er[-1]:.4f}\n{record['excess_torque']:.2f} N*m\n{force_lr[0]:.1f} / {force_lr[1]:.1f} N")
        viewer.set_texts([(mujoco.mjtFontScale.mjFONTSCALE_150, mujoco.mjtGridPos.mjGRID_TOPLEFT, names, values)])
        vp = viewer.viewport
        if vp is None:
            return
        w, h = max(1, vp.width // 3), max(1, vp.height // 4)
        left = vp.left + vp.width - w
        er_rgb = [c / 255 for c in regimes.RGB[regime]]
        lo, hi = self.thresholds
        n = len(self.er)
        er = self._figure("E_r the regulator reads",
                          [(list(self.er), er_rgb, "E_r"), ([lo] * n, [0.6, 0.6, 0.6], "Thr_L"),
                           ([hi] * n, [0.9, 0.9, 0.9], "Thr_H")], 1.5 * hi)
        tau = self._figure("excess torque (N*m)", [(list(self.tau), [0.3, 0.6, 1.0], "excess torque")], 5.0)
        viewer.set_figures([(mujoco.MjrRect(left, vp.bottom + h, w, h), er), (mujoco.MjrRect(left, vp.bottom, w, h), tau)])


@dataclass
class InteractResult:
    path: Path
    steps: int
    ended: str
    wall_s: float
    switches: int
    max_force: float = 0.0


def require_display() -> None:
    if not has_display():
        raise UserError("interact needs a display for MuJoCo's viewer (DISPLAY is not set); "
                        "run it on a desktop or under xvfb-run")


def launch_viewer(model, data):
    """MuJoCo's passive viewer on the simulation's model and data; UserError without a display."""
    require_display()
    import mujoco.viewer

    try:
        viewer = mujoco.viewer.launch_passive(model, data, show_left_ui=False, show_right_ui=False)
    except Exception as e:  # noqa: BLE001 - no GLFW window: one line
        raise UserError(f"cannot open MuJoCo's viewer on DISPLAY={os.environ.get('DISPLAY')}: {e}") from None
    with viewer.lock():  # a free camera that starts where scene.xml's "arms" camera looks from
        viewer.cam.lookat[:], viewer.cam.distance = VIEW_LOOKAT, VIEW_DISTANCE
        viewer.cam.azimuth, viewer.cam.elevation = VIEW_AZIMUTH, VIEW_ELEVATION
    return viewer


def close_viewer(viewer) -> None:
    """Close the viewer and wait for its thread, so the interpreter never exits under it."""
    viewer.close()
    for th in threading.enumerate():
        if "_launch_internal" in th.name:
            th.join(timeout=3.0)


class _InteractHooks(StepHooks):
    """What ``interact`` adds to the episode's step: the script's drag and the grab points
    before the physics, where the person pushed in the row, and the overlay."""

    def __init__(self, viewer, human: PerturbationHuman, overlay: Overlay, on_step=None, sender=None):
        self.viewer, self.human, self.overlay, self.on_step = viewer, human, overlay, on_step
        self.sender = sender or viewer  # where the overlay goes (an OverlaySender: off the loop)

    def before_env_step(self, t: int, sim) -> None:
        if self.on_step is not None:
            self.on_step(t, self.viewer, sim)
        self.human.begin_network_step()

    def complete(self, row: dict) -> None:
        row.update(_where_pushed(row, self.human))

    def after_row(self, row: dict) -> None:
        self.overlay.update(self.sender, row, np.linalg.norm(np.reshape(row["human_force_vec"], (2, 3)), axis=1))


def run_interactive(task, model_path, out_path, policy: str = "adaptive", seed: int = 0, steps: int | None = None,
                    force: bool = False, viewer=None, scripted_hand: bool = False, max_force: float | None = None,
                    realtime: bool = True, on_step=None, overrides: dict | None = None) -> InteractResult:
    """Run the PV-RNN live against the person's perturbations, logged to ``out_path``.

    The episode is the closed loop's (``runner.episode``: checks, simulation seen through the
    task's sensors, ER, regulator, metadata, the one step) with the person injected as the
    human (``PerturbationHuman``; the scripted human kept as a second hand if
    ``scripted_hand``). ``viewer``: an object with the viewer's interface (``HeadlessViewer``
    in tests), or None to open MuJoCo's viewer (needs a display). ``on_step(t, viewer, sim)``:
    called before each network step's physics (a script that drags, as a person would). Ends
    after ``steps`` network steps (default one hour), when the viewer is closed, or on
    SIGINT/SIGTERM; ``overrides``: ``--set`` values, as for a run (e.g. a sensor fault, which the
    network then sees through the sensor model). The log is finished with every completed step, also when the simulation
    diverges, and an early end writes the schema's interrupted record.
    """
    from torobo_sim.env.sim import SimulationDiverged
    from torobo_sim.runner.episode import build_episode
    from torobo_sim.runner.interrupt import StopFlag

    if max_force is not None and not (math.isfinite(max_force) and max_force > 0):
        raise UserError(f"max_force {max_force:g}: must be a positive number of newtons")
    if steps is not None and int(steps) <= 0:
        raise UserError(f"steps {steps}: must be positive")
    made = []

    def person(model, data, scripted):
        """The person, capped at ``max_force`` or the task's [human] max_force."""
        cap = float(scripted.params.max_force if max_force is None else max_force)
        made.append(PerturbationHuman(model, data, cap, second_hand=scripted if scripted_hand else None))
        return made[-1]

    ep = build_episode(task, model_path, policy=policy, seed=seed,
                       steps=DEFAULT_MAX_STEPS if steps is None else steps, out_path=out_path, force=force,
                       overrides=overrides, past_schedule=True, human=person, mode="interact")
    task, human = ep.task, made[0]
    cap = human.max_force
    ep.metadata["human"] = {"kind": "mouse perturbation (MuJoCo viewer)", "max_force": cap,
                            "scripted_second_hand": bool(scripted_hand),
                            **({"scripted": task.human.as_dict()} if scripted_hand else {})}
    own_viewer = viewer is None
    if own_viewer:
        require_display()  # before the log is created
    m, d = ep.sim.physics.model.ptr, ep.sim.physics.data.ptr
    ended = ""
    t0 = time.perf_counter()
    ep.open_log()
    sender = None
    try:
        ep.reset()
        if own_viewer:
            viewer = launch_viewer(m, d)
        human.on_physics_step = ViewerLink(viewer, human, d, realtime=realtime)
        sender = OverlaySender(viewer)
        ep.hooks = _InteractHooks(viewer, human, Overlay(task.regulation), on_step, sender)
        with StopFlag() as stop:
            while not ep.finished:
                if stop.stopped:
                    ended = f"signal {stop.signal_name}"
                    ep.mark_interrupted("signal", stop.signal_name or "")
                    break
                if not viewer.is_running():
                    ended = "viewer closed"
                    ep.mark_interrupted("viewer closed")
                    break
                try:
                    ep.step()
                except SimulationDiverged as e:
                    ended = f"diverged: {e}"
                    ep.mark_interrupted("diverged", detail=str(e))
                    break
    except BaseException:
        ep.discard_log()
        raise
    finally:
        if sender is not None:
            sender.close()
        if own_viewer and viewer is not None:
            close_viewer(viewer)
    ep.close_log()
    return InteractResult(path=ep.out_path, steps=ep.done, ended=ended or "steps", wall_s=time.perf_counter() - t0,
                          switches=ep.switches, max_force=cap)


def _where_pushed(row: dict, human: PerturbationHuman) -> dict:
    """Row t's phase and force origin after its env step: 'interaction' where anyone pushed
    (the row's phase otherwise), and per dragged arm the mean grab point over the step's
    physics in ``hand_pos`` (an undragged arm keeps its wrist at the observation)."""
    out = {}
    if np.any(np.linalg.norm(np.reshape(row["human_force_vec"], (2, 3)), axis=1) > 1e-9):
        out["phase"] = "interaction"
    points = np.array(row["hand_pos"], dtype=float).reshape(2, 3)
    for arm in range(2):
        if human.pushed[arm]:
            points[arm] = human.point_sum[arm] / human.pushed[arm]
    out["hand_pos"] = points
    return out
