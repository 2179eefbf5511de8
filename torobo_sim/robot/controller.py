"""Force-feedback (impedance) controller with gravity/bias compensation.

Reference (dof i, network step n, physics step k = 0..S-1, tau = k dt, S = 50, dt = 0.002 s,
T = S dt = 0.1 s): the targets q*_n arrive once per network step and are interpolated
linearly at the physics rate, each corner rounded over the first r = R dt (R = 10, 20 ms)
so the reference is C1 and its acceleration can be fed forward:

    a_n       = (v_n - v_{n-1}) / r,   v_n = (q*_n - q*_{n-1} - v_{n-1} r / 2) / (T - r / 2)
    q_ref(tau)= q*_{n-1} + v_{n-1} tau + a_n tau^2 / 2                       tau <= r
              = q*_{n-1} + v_{n-1} r + a_n r^2 / 2 + v_n (tau - r)            tau >  r
    qdot_ref  = d q_ref / d tau               (so q_ref(T) = q*_n exactly at every knot)

Control law, at every physics step:

    tau_fb    = Kp (q_ref - q) - Kd (qdot - qdot_ref)                 feedback (impedance)
    tau       = clip(tau_fb + qfrc_bias + tau_ff, -tau_max, tau_max)
    tau_ff    = M(q) a_n  for tau < r, else 0                         acceleration feedforward

``qfrc_bias`` is MuJoCo's gravity + Coriolis/centrifugal generalised force at the current
state; ``tau_max`` are the motors' real torque limits.

Excess torque (N*m, one value per network step), see ``excess_torque``:

    E_n = (1/S) * sum_{k=0}^{S-1} || tau_fb,k[observed] ||_2

the mean over the network step's S physics steps of the Euclidean norm of the 4-vector of
feedback torques on the observed joints (no compensation, no feedforward, before clipping).
"""

from __future__ import annotations

import mujoco
import numpy as np
from numba import njit

from torobo_sim import kernel_cache
from torobo_sim.robot import model as rm
from torobo_sim.robot.joints import ALL_JOINTS

# The [controller] section (gain_scale) is ``torobo_sim.params.ControllerParams``.

# Gains per joint: (Kp in N*m/rad, Kd in N*m*s/rad). Observed joints are soft enough that a
# 20-60 N pull at the wrist visibly moves the arm; posture joints are stiffer.
GAINS: dict[str, tuple[float, float]] = {
    "torso/joint_2": (3000.0, 150.0), "torso/joint_3": (2000.0, 100.0),
    "head/joint_1": (20.0, 1.0), "head/joint_2": (20.0, 1.0),
}
for _side in ("left_arm", "right_arm"):
    GAINS.update({
        f"{_side}/joint_1": (150.0, 20.0),   # observed: shoulder flexion
        f"{_side}/joint_2": (600.0, 30.0),
        f"{_side}/joint_3": (300.0, 15.0),
        f"{_side}/joint_4": (60.0, 6.0),     # observed: elbow flexion
        f"{_side}/joint_6": (100.0, 4.0),
        f"{_side}/joint_7": (100.0, 4.0),
    })


RAMP_STEPS = 10  # R: physics steps over which each reference corner is rounded


@njit(cache=True)
def _control_kernel(k, dt, ramp, qpos, qvel, bias, ctrl, qs, v0, v1, a, tau_ff,
                    kp, kd, lo, hi, obs, acc):
    """One physics step of the impedance law (module docstring); adds the observed
    feedback-torque norm to ``acc[0]``."""
    t = k * dt
    r = ramp * dt
    in_ramp = k < ramp
    s = 0.0
    for i in range(qpos.shape[0]):
        if in_ramp:
            qr = qs[i] + v0[i] * t + 0.5 * a[i] * t * t
            vr = v0[i] + a[i] * t
            ff = tau_ff[i]
        else:
            qr = qs[i] + v0[i] * r + 0.5 * a[i] * r * r + v1[i] * (t - r)
            vr = v1[i]
            ff = 0.0
        fb = kp[i] * (qr - qpos[i]) - kd[i] * (qvel[i] - vr)
        tau = fb + bias[i] + ff
        if tau < lo[i]:
            tau = lo[i]
        elif tau > hi[i]:
            tau = hi[i]
        ctrl[i] = tau
        if obs[i]:
            s += fb * fb
    acc[0] += np.sqrt(s)


def excess_torque(feedback_norm_sum: float, substeps: int = rm.SUBSTEPS) -> float:
    """E_n = (1/S) sum_k ||tau_fb,k[observed]||_2 (N*m): the mean, over the network step's
    S physics steps, of the Euclidean norm of the feedback torques Kp (q* - q) - Kd (qdot -
    qdot*) on the four observed joints (compensation and feedforward excluded)."""
    return feedback_norm_sum / substeps


class ImpedanceController:
    """Holds targets and gains for one MjData; ``physics_step(k)`` writes ``data.ctrl``.

    Call ``set_target(q_star)`` once per network step (full (nv,) joint targets), then for
    k = 0..S-1: ``mj_step1``, ``physics_step(k)``, ``mj_step2``.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, accel_feedforward: bool = True):
        if model.nu != model.nv or any(model.jnt_dofadr[model.actuator_trnid[a, 0]] != a for a in range(model.nu)):
            raise RuntimeError("controller expects actuator i to drive dof i")
        self.model, self.data = model, data
        self.accel_feedforward = accel_feedforward
        self.kp = np.array([GAINS[n][0] for n in ALL_JOINTS])
        self.kd = np.array([GAINS[n][1] for n in ALL_JOINTS])
        lim = rm.torque_limits(model)
        self.lo, self.hi = lim[:, 0].copy(), lim[:, 1].copy()
        self.obs_dofs = rm.observed_dof_index(model)
        self.obs_mask = np.zeros(model.nv, dtype=np.bool_)
        self.obs_mask[self.obs_dofs] = True
        self.jnt_range = model.jnt_range.copy()
        # cached views into MjData (fixed memory)
        self._qpos, self._qvel, self._bias, self._ctrl = data.qpos, data.qvel, data.qfrc_bias, data.ctrl
        self.qs = np.zeros(model.nv)
        self.v0 = np.zeros(model.nv)
        self.v1 = np.zeros(model.nv)
        self.a = np.zeros(model.nv)
        self.tau_ff = np.zeros(model.nv)
        self.acc = np.zeros(1)
        self.target = np.zeros(model.nv)

    def set_gains_observed(self, kp: float | None = None, kd: float | None = None) -> None:
        """Override Kp/Kd on the observed joints (kinesthetic teaching: kp = kd = 0)."""
        if kp is not None:
            self.kp[self.obs_dofs] = kp
        if kd is not None:
            self.kd[self.obs_dofs] = kd

    def reset(self, q: np.ndarray) -> None:
        """Start from rest at posture ``q`` (targets = q, zero target velocity)."""
        self.target[:] = np.clip(q, self.jnt_range[:, 0], self.jnt_range[:, 1])
        self.qs[:] = self.target
        self.v0[:] = 0.0
        self.v1[:] = 0.0
        self.a[:] = 0.0
        self.tau_ff[:] = 0.0
        self.acc[0] = 0.0

    def set_target(self, q_star: np.ndarray) -> None:
        """New joint targets (nv,) for the coming network step; clipped to the joint limits."""
        q_star = np.clip(q_star, self.jnt_range[:, 0], self.jnt_range[:, 1])
        T, r = rm.NETWORK_DT, RAMP_STEPS * rm.PHYSICS_DT
        self.qs[:] = self.target
        self.v0[:] = self.v1
        self.v1[:] = (q_star - self.qs - self.v0 * (r / 2)) / (T - r / 2)
        self.a[:] = (self.v1 - self.v0) / r
        if self.accel_feedforward:
            mujoco.mj_mulM(self.model, self.data, self.tau_ff, self.a)
        else:
            self.tau_ff[:] = 0.0
        self.target[:] = q_star
        self.acc[0] = 0.0

    def kernel_args(self) -> tuple:
        """``_control_kernel``'s arguments after k, for this network step (``physics_step``,
        and the compiled physics loop of ``env.sim``, which calls the kernel itself)."""
        return (rm.PHYSICS_DT, RAMP_STEPS, self._qpos, self._qvel, self._bias, self._ctrl, self.qs, self.v0,
                self.v1, self.a, self.tau_ff, self.kp, self.kd, self.lo, self.hi, self.obs_mask, self.acc)

    def physics_step(self, k: int) -> None:
        """Write data.ctrl for substep k (after mj_step1, before mj_step2)."""
        _control_kernel(k, *self.kernel_args())

    physics_step.kernel = _control_kernel  # what it runs, for a loop that compiles it in (env.sim)

    def excess_torque(self) -> float:
        """Excess torque of the network step just simulated (see ``excess_torque``)."""
        return excess_torque(float(self.acc[0]))

    def feedback_torque(self) -> np.ndarray:
        """The feedback torques (nv,) at the current state, at the end of a network step (where
        the reference has reached its knot: q_ref = q*, qdot_ref = v_n):

            tau_fb = Kp (q* - q) - Kd (qdot - v_n)

        a read-out of what the joint torque sensors feel beyond compensation (sensory
        precision, ``torobo_sim.pvrnn.precision``); it changes nothing."""
        return self.kp * (self.target - self._qpos) - self.kd * (self._qvel - self.v1)


def held_at_posture(model: mujoco.MjModel) -> tuple[mujoco.MjData, ImpedanceController, np.ndarray]:
    """A fresh MjData at the hold posture (forward kinematics done) and an
    ImpedanceController reset to it; returns (data, controller, hold qpos)."""
    data = mujoco.MjData(model)
    q = rm.hold_posture(model)
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    controller = ImpedanceController(model, data)
    controller.reset(q)
    return data, controller, q


kernel_cache.guard(globals())  # numba caches on this file alone: recompile when a source it imports changed
