"""The dm_control task loop: robot (impedance controller) + scripted human, driven by a
task (``torobo_sim.env.task``). One environment step = one network step (10 Hz) = 50 physics steps (500 Hz).

``make_env(task, ...)`` returns a ``dm_control.rl.control.Environment``:

- action: the 4 target angles (rad) of ``OBSERVED_JOINTS``, clipped to the joint limits;
  the other 12 joints hold the MJCF's ``hold`` keyframe;
- observations: ``q_obs`` (4, rad), ``qdot_obs`` (4, rad/s), ``excess_torque`` (scalar, N*m, see
  ``torobo_sim.robot.controller``), ``human_force_vec`` (2, 3, N, world: each wrist's human force, mean
  over the step's physics steps), ``human_force`` (2, N: its per-wrist norm), ``hand_pos``
  (2, 3, m, world, grasp sites at the end of the step); ``observation_spec()`` works before
  the first ``reset()`` (the dm_control-to-Gymnasium bridges call it first);
- the schedule: ``env.task.schedule(t)`` gives (phase, imposed primitive) of network step
  t: phase "free" | "interaction", primitive "" (none) or "A"-"D" (in less-constrained
  segments the primitive the human is currently performing); ``env.task.step_index`` is
  the step the next action will run.

``Simulation`` is the same loop without dm_env's TimeStep wrapping (for the runner and
the kinesthetic recorder): ``reset()`` / ``step(q_target)`` return an ``Observation``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections import OrderedDict

os.environ.setdefault("MUJOCO_GL", "egl")  # headless; before dm_control picks a GL backend

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import mujoco as dm_mujoco
from numba import njit
from dm_control.rl import control
from dm_env import specs

from torobo_sim import kernel_cache
from torobo_sim.errors import UserError
from torobo_sim.env import mujoco_c
from torobo_sim.human.plans import schedule_plan
from torobo_sim.human.scripted import ScriptedHuman, _human_kernel
from torobo_sim.paths import SCENE_XML
from torobo_sim.robot import model as rm
from torobo_sim.robot.controller import ImpedanceController, _control_kernel
from torobo_sim.robot.joints import OBSERVED_JOINTS


# name -> shape of each observation of ``ToroboTask`` (in ``get_observation``'s order).
OBSERVATION_SHAPES = OrderedDict(q_obs=(4,), qdot_obs=(4,), excess_torque=(), human_force=(2,),
                                 human_force_vec=(2, 3), hand_pos=(2, 3))


class SimulationDiverged(UserError):
    """The physics went non-finite or unstable; the message names the network step, the
    physics step within it and the simulated time at which it happened."""


# A joint this far beyond its MJCF range (rad) means the simulation has gone unstable (the
# limit constraints let a joint through by under 0.02 rad in normal runs: 0.016 rad at most in
# 600 steps of Task 3, none in Task 1).
JOINT_LIMIT_MARGIN = 0.2
# What ``_state_fault`` reports, by code.
_FAULTS = {1: "non-finite motor torque (ctrl)", 2: "non-finite human force (xfrc_applied)",
           3: "non-finite joint angle (qpos)", 4: "non-finite joint velocity (qvel)",
           5: f"a joint beyond its range by more than {JOINT_LIMIT_MARGIN} rad",
           6: "MuJoCo found the state unstable (bad qpos/qvel/qacc) and reset it"}


@njit(cache=True)
def _forces_fault(ctrl, xfrc) -> int:
    """0, or the ``_FAULTS`` code of a non-finite torque (1) or human force (2)."""
    for v in ctrl:
        if not math.isfinite(v):
            return 1
    for v in xfrc.ravel():
        if not math.isfinite(v):
            return 2
    return 0


@njit(cache=True)
def _state_fault(qpos, qvel, qadr, lo, hi, margin, warnings, bad, bad0) -> int:
    """0, or the ``_FAULTS`` code of a non-finite qpos (3) or qvel (4), of a hinge joint
    beyond [lo - margin, hi + margin] (5), or of MuJoCo's count of the ``bad`` warnings having
    grown beyond ``bad0`` (6)."""
    n = 0
    for i in bad:
        n += warnings[i]
    if n > bad0:
        return 6
    for v in qpos:
        if not math.isfinite(v):
            return 3
    for v in qvel:
        if not math.isfinite(v):
            return 4
    for i in range(qadr.size):
        q = qpos[qadr[i]]
        if q < lo[i] - margin or q > hi[i] + margin:
            return 5
    return 0


@njit(cache=True)
def _physics_steps(nstep, m, d, control, human, ctrl, xfrc, qpos, qvel, qadr, lo, hi, margin, warnings, bad, bad0):
    """``nstep`` physics steps in one compiled call, each as ``ToroboPhysics.step``'s Python loop
    runs it: ``mj_step1`` (``mujoco_c``; ``m``, ``d`` the mjModel and mjData addresses), the
    controller (``_control_kernel(k, *control)``), the human (``_human_kernel(k, *human)``),
    the forces' check, ``mj_step2``, the state's check. Returns (0, nstep), or (the fault's
    ``_FAULTS`` code, the physics step k it was found at), the step's second half not run after
    a force fault, as in the Python loop."""
    for k in range(nstep):
        mujoco_c.mj_step1(m, d)
        _control_kernel(k, *control)
        _human_kernel(k, *human)
        code = _forces_fault(ctrl, xfrc)
        if code:
            return code, k
        mujoco_c.mj_step2(m, d)
        code = _state_fault(qpos, qvel, qadr, lo, hi, margin, warnings, bad, bad0)
        if code:
            return code, k
    return 0, nstep


@dataclasses.dataclass(frozen=True)
class Observation:
    step: int                 # network steps completed
    time: float               # simulated s
    q: np.ndarray             # (4,) rad, OBSERVED_JOINTS order: the true angles
    q_seen: np.ndarray        # (4,) rad: what the joint sensors read (q itself with ideal sensors)
    qdot: np.ndarray          # (4,) rad/s, OBSERVED_JOINTS order
    excess_torque: float      # N*m
    human_force: np.ndarray   # (2,) N
    human_force_vec: np.ndarray  # (2, 3) N, world
    hand_pos: np.ndarray      # (2, 3) m, world


class ToroboPhysics(dm_mujoco.Physics):
    """dm_control Physics whose ``step(n)`` runs n physics steps of the fused inner loop:
    mj_step1 -> impedance controller -> scripted human -> mj_step2 (raw mujoco API). With the
    scripted human itself (not an injected one, whose ``physics_step`` is Python) and MuJoCo's
    C library at hand (``env.mujoco_c``), the n steps run in one compiled call
    (``_physics_steps``); otherwise in a Python loop of the same calls, to the same bits.

    Named read-outs of the last ``step``: ``human_force_vec()`` (2, 3, N, world: each wrist's
    human force, mean over the physics steps) and ``human_force()`` (2, N: its norm)."""

    controller: ImpedanceController | None = None
    human: ScriptedHuman | None = None
    network_step = 0  # the network step the next ``step`` executes (set by the task), for errors
    allow_compiled = True  # False: always the Python loop (same bits; to compare the two)

    def compiled(self) -> bool:
        """Whether ``step`` runs in one compiled call: MuJoCo's C library is at hand and the
        controller's and the human's ``physics_step`` are the kernels themselves (not an injected
        human's, nor a patched or overridden one, which must run as written)."""
        return (self.allow_compiled and mujoco_c.AVAILABLE
                and getattr(self.controller.physics_step, "kernel", None) is _control_kernel
                and getattr(self.human.physics_step, "kernel", None) is _human_kernel)

    def bind(self, controller: ImpedanceController, human: ScriptedHuman) -> None:
        self.controller, self.human = controller, human
        self._m, self._d = self.model.ptr, self.data.ptr
        self._force_mean = np.zeros((2, 3))
        m = self._m
        limited = [j for j in range(m.njnt) if m.jnt_limited[j] and m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        self._lim_adr = np.array([m.jnt_qposadr[j] for j in limited], dtype=np.int64)
        self._lim_lo = np.array([m.jnt_range[j, 0] for j in limited])
        self._lim_hi = np.array([m.jnt_range[j, 1] for j in limited])
        self._bad = np.array([int(w) for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                                               mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADCTRL)])
        self._warnings = self._d.warning.number  # a view: MuJoCo's warning counts (it resets a bad state)

    def _diverged(self, k: int, nstep: int, t0: float, code: int):
        """SimulationDiverged at physics step k of this network step (time from its start ``t0``)."""
        t = t0 + (k + 1) * rm.PHYSICS_DT
        return SimulationDiverged(f"simulation diverged at network step {self.network_step}, physics step "
                                  f"{k + 1} of {nstep} (t = {t:.3f} s): {_FAULTS[code]}")

    def reset_readouts(self) -> None:
        self._force_mean[:] = 0.0

    def human_force_vec(self) -> np.ndarray:
        return self._force_mean.copy()

    def human_force(self) -> np.ndarray:
        return np.linalg.norm(self._force_mean, axis=1)

    def step(self, nstep: int = 1) -> None:
        """``nstep`` physics steps; after each, the torques, the human's force and the state
        are checked (``_forces_fault``, ``_state_fault``, MuJoCo's bad-state warnings): the
        first fault raises SimulationDiverged naming the network step, the physics step and
        the time."""
        m, d = self._m, self._d
        self.human.force_sum[:] = 0.0
        checks = (d.ctrl, d.xfrc_applied, d.qpos, d.qvel, self._lim_adr, self._lim_lo, self._lim_hi,
                  JOINT_LIMIT_MARGIN, self._warnings, self._bad, int(self._warnings[self._bad].sum()))
        t0 = float(d.time)
        if self.compiled():
            code, k = _physics_steps(nstep, m._address, d._address, self.controller.kernel_args(),
                                     self.human.kernel_args(), *checks)
        else:
            code, k = self._python_steps(nstep, *checks)
        if code:
            raise self._diverged(k, nstep, t0, code)
        np.divide(self.human.force_sum, nstep, out=self._force_mean)
        mujoco.mj_forward(m, d)

    def _python_steps(self, nstep, u, xfrc, qpos, qvel, adr, lo, hi, margin, warnings, bad, bad0):
        """``_physics_steps`` as a Python loop of the same calls, where ``compiled()`` is False."""
        m, d = self._m, self._d
        step1, step2 = mujoco.mj_step1, mujoco.mj_step2
        ctrl, human = self.controller.physics_step, self.human.physics_step
        for k in range(nstep):
            step1(m, d)
            ctrl(k)
            human(k)
            code = _forces_fault(u, xfrc)
            if code:
                return code, k
            step2(m, d)
            code = _state_fault(qpos, qvel, adr, lo, hi, margin, warnings, bad, bad0)
            if code:
                return code, k
        return 0, nstep


class ToroboTask(control.Task):
    """The task as a dm_control Task (see the module docstring). ``task``: a
    ``torobo_sim.env.task.Task`` (its schedule, ``human`` and ``controller`` sections);
    ``human``: optional factory ``human(model, data, scripted) -> human`` of the human that
    acts on the arms, given the task's scripted human (which it may keep as a second hand);
    default the scripted human itself. A human has ``reset``, ``set_intention``,
    ``physics_step``, ``force_sum`` and ``site_ids`` (``torobo_sim.human.scripted``)."""

    def __init__(self, task, human_seed: int | None = None, kinesthetic: bool = False, human=None):
        self.spec = task
        self.kinesthetic = bool(kinesthetic)
        self.make_human = human
        self.gain_scale = float(task.controller.gain_scale)
        self.human_seed = int(task.human.seed if human_seed is None else human_seed)
        self.n_steps = task.total_steps
        self.plan, self.labels = schedule_plan(task.primitives, seed=self.human_seed)
        self.step_index = 0
        self._excess = 0.0
        self._bound = None

    # --- schedule -------------------------------------------------------------------
    def schedule(self, t: int) -> tuple[str, str]:
        """(phase, imposed primitive) of network step t ('free', '' beyond the schedule)."""
        if 0 <= t < self.n_steps:
            return self.spec.phases[t], str(self.labels[t])
        return "free", ""

    def intention(self, t: int) -> np.ndarray:
        """The human's intended normalised 4-vector for the end of network step t (NaN
        where it does not hold the arms)."""
        if 0 <= t < self.n_steps:
            return self.plan[t].copy()
        return np.full(4, np.nan)

    # --- dm_control Task API -----------------------------------------------------------
    def bind(self, physics: ToroboPhysics) -> None:
        """Build the controller and the human on ``physics`` (once per physics)."""
        if self._bound is not physics:
            m, d = physics.model.ptr, physics.data.ptr
            self.controller = ImpedanceController(m, d, accel_feedforward=not self.kinesthetic)
            self.controller.kp *= self.gain_scale
            self.controller.kd *= self.gain_scale
            if self.kinesthetic:
                self.controller.set_gains_observed(0.0, 0.0)
            self.scripted = ScriptedHuman(m, d, self.spec.human)
            self.human = self.scripted if self.make_human is None else self.make_human(m, d, self.scripted)
            physics.bind(self.controller, self.human)
            self._obs_q = rm.joint_qpos_index(m, OBSERVED_JOINTS)
            self._obs_v = rm.joint_dof_index(m, OBSERVED_JOINTS)
            self._posture = rm.hold_posture(m)
            self._lo = m.jnt_range[self._obs_q, 0].copy()
            self._hi = m.jnt_range[self._obs_q, 1].copy()
            self._bound = physics

    def initialize_episode(self, physics):
        self.bind(physics)
        d = physics.data.ptr
        d.qpos[:] = self._posture
        d.qvel[:] = 0.0
        d.xfrc_applied[:] = 0.0
        mujoco.mj_forward(physics.model.ptr, d)
        self.controller.reset(self._posture)
        self.human.reset()
        physics.reset_readouts()
        physics.network_step = 0
        self.step_index = 0
        self._excess = 0.0

    def before_step(self, action, physics):
        a = np.asarray(action, dtype=float).reshape(4)
        physics.network_step = self.step_index
        if not np.all(np.isfinite(a)):
            raise SimulationDiverged(f"simulation diverged at network step {self.step_index} "
                                     f"(t = {float(physics.data.time):.3f} s): non-finite target angles {a.tolist()}")
        target = self._posture.copy()
        target[self._obs_q] = np.clip(a, self._lo, self._hi)
        self.controller.set_target(target)
        t = self.step_index
        x = self.plan[t] if t < self.n_steps else None
        self.human.set_intention(x)

    def after_step(self, physics):
        # the state was checked at every physics step (ToroboPhysics.step)
        self._excess = self.controller.excess_torque()
        self.step_index += 1

    def action_spec(self, physics):
        self.bind(physics)
        return specs.BoundedArray((4,), np.float64, self._lo, self._hi, name="q_target")

    def observation_spec(self, physics):
        """The observations' shapes and dtypes, known before the first reset."""
        return OrderedDict((name, specs.Array(shape, np.float64, name=name)) for name, shape in OBSERVATION_SHAPES.items())

    def get_observation(self, physics):
        self.bind(physics)
        d = physics.data.ptr
        return OrderedDict(
            q_obs=d.qpos[self._obs_q].copy(),
            qdot_obs=d.qvel[self._obs_v].copy(),
            excess_torque=np.float64(self._excess),
            human_force=physics.human_force(),
            human_force_vec=physics.human_force_vec(),
            hand_pos=d.site_xpos[self.human.site_ids].copy(),
        )

    def get_reward(self, physics):
        return 0.0

    def get_termination(self, physics):
        return 1.0 if self.step_index >= self.n_steps else None


def make_physics() -> ToroboPhysics:
    physics = ToroboPhysics.from_xml_path(str(SCENE_XML))
    rm.load_model(SCENE_XML)  # checks joint order and timestep
    return physics


def make_env(task, human_seed: int | None = None, kinesthetic: bool = False, human=None) -> control.Environment:
    """dm_control Environment for ``task`` (one step = one network step = 50 physics
    steps). ``kinesthetic``: Kp = Kd = 0 on the observed joints (gravity compensation only);
    ``human``: as ``ToroboTask``'s."""
    return control.Environment(make_physics(), ToroboTask(task, human_seed=human_seed, kinesthetic=kinesthetic,
                                                          human=human), n_sub_steps=rm.SUBSTEPS)


class Simulation:
    """The same loop as ``make_env`` for the runner / recorder: ``reset()``, ``step(q)``,
    ``schedule(t)``, ``link_poses()``, ``geometry()``. ``sensors``: the joint sensors the
    network reads through (``robot.sensors.JointSensors``; None: ideal), read once per
    observation into ``Observation.q_seen``; ``human``: as ``ToroboTask``'s."""

    network_hz = 1.0 / rm.NETWORK_DT
    physics_hz = 1.0 / rm.PHYSICS_DT
    observed_joints = OBSERVED_JOINTS
    operator = None  # the operator of a [human.population] (``human.population``; set by runner.episode)

    def __init__(self, task, human_seed: int | None = None, sensors=None, kinesthetic: bool = False, human=None):
        self.physics = make_physics()
        self.sensors = sensors
        self.task = ToroboTask(task, human_seed=human_seed, kinesthetic=kinesthetic, human=human)
        self.task.bind(self.physics)
        self._links = rm.robot_links(self.physics.model.ptr)  # the links link_poses() reads, looked up once

    @property
    def human(self):
        """The human acting on the arms (the scripted one unless another was injected)."""
        return self.task.human

    def _observation(self) -> Observation:
        o = self.task.get_observation(self.physics)
        q, t = o["q_obs"], self.task.step_index
        return Observation(step=t, time=float(self.physics.data.time), q=q,
                           q_seen=q if self.sensors is None else self.sensors.read(q, t), qdot=o["qdot_obs"],
                           excess_torque=float(o["excess_torque"]), human_force=o["human_force"],
                           human_force_vec=o["human_force_vec"], hand_pos=o["hand_pos"])

    def reset(self) -> Observation:
        mujoco.mj_resetData(self.physics.model.ptr, self.physics.data.ptr)
        self.task.initialize_episode(self.physics)
        return self._observation()

    def step(self, q_target) -> Observation:
        self.task.before_step(q_target, self.physics)
        self.physics.step(rm.SUBSTEPS)
        self.task.after_step(self.physics)
        return self._observation()

    def schedule(self, t: int) -> tuple[str, str]:
        return self.task.schedule(t)

    def intention(self, t: int) -> np.ndarray:
        return self.task.intention(t)

    def link_poses(self):
        return rm.link_poses(self.physics.model.ptr, self.physics.data.ptr, self._links)

    def geometry(self) -> list[dict]:
        return rm.geom_table(self.physics.model.ptr)


kernel_cache.guard(globals())  # numba caches on this file alone: recompile when a source it imports changed
