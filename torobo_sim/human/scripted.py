"""The scripted human: holds both forearms and guides each toward where its own intended
motion puts that hand, the way a person guides a compliant arm.

Per physics step, for each hand h (grasp site p_h, velocity v_h, position error
e_h = p*_h - p_h), ``guiding_force``:

    F_h = clip_norm((1 + K_I a_h) K e_h + D (v*_h - v_h), F_max)       guidance, capped
    da_h/dt = ||e_h(t - tau_r)|| - a_h / tau_I                         effort, delayed, leaky

The spring-damper is the person's arm impedance. The effort a_h is how a person raises it
while the arm lags behind where they mean it to be: it integrates the size of the lag seen
a reaction delay tau_r ago and relaxes with time constant tau_I. The force always points
where the person means the hand to go, and the effort only scales it. The effort is frozen
while the force is at its cap (no wind-up) and reset when the hand lets go. K_I = 0 gives
the plain spring-damper.

The force is applied through ``xfrc_applied`` of the site's body as the wrench of a force at
the site: force F_h, torque (p_h - xipos_body) x F_h. The grasp also holds the forearm's
orientation (a hand around a forearm transmits torque), a weak rotational spring-damper:

    M_h = clip_norm(K_rot e_h - D_rot w_h, M_max),   e_h = 1/2 sum_i r_i x r*_i

with r_i, r*_i the columns of the forearm's actual and intended rotation matrices and w_h
its angular velocity; without it a single point pull can trap a passive (kinesthetic) arm
on its straight-elbow limit. ``p*_h`` is the hand position of the intended
joint motion by forward kinematics (on a separate MjData), computed once per network step
and interpolated linearly across its physics steps (so v*_h = its slope over the step);
``v_h`` is the site velocity by a backward difference over one physics step.

The intended motion is a plan: one normalised 4-vector (observed joints) per network step,
NaN where the human lets go (see ``torobo_sim.human.plans``).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numba import njit

from torobo_sim import kernel_cache
from torobo_sim.params import HumanParams
from torobo_sim.robot import model as rm

GRASP_STIFFNESS = 80.0     # N*m/rad, orientation spring of the grasp
GRASP_DAMPING = 6.0        # N*m*s/rad
GRASP_MAX_TORQUE = 20.0     # N*m


@njit(cache=True, inline="always")
def _clip_norm3(x0, x1, x2, limit):
    """clip_norm(x, L) = x * min(1, L / ||x||) for a 3-vector; returns (x0, x1, x2, clipped)."""
    n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if n > limit:
        c = limit / n
        return x0 * c, x1 * c, x2 * c, True
    return x0, x1, x2, False


@njit(cache=True)
def _human_kernel(k, substeps, dt, active, site_xpos, xipos, xmat, cvel, site_ids, body_ids,
                  prev_pos, p_from, p_to, r_from, r_to, gains, integral, delay_buf, delay_pos,
                  xfrc, force, force_sum):
    """One physics step of ``guiding_force`` (module docstring) and the grasp torque for both
    hands, written into ``xfrc`` (force and torque about the body COM) and ``force`` (2, 3);
    adds the force to ``force_sum`` (2, 3). ``gains`` = [K, D, F_max, K_I, 1/tau_I, K_rot,
    D_rot, M_max]; ``integral`` (2,) the efforts a_h; ``delay_buf`` (2, n_delay + 1) holds
    the last lags ||e_h||, ring index ``delay_pos[0]``."""
    frac = k / substeps
    stiffness, damping, max_force, k_i, leak = gains[0], gains[1], gains[2], gains[3], gains[4]
    k_rot, d_rot, max_torque = gains[5], gains[6], gains[7]
    n_buf = delay_buf.shape[1]
    slot = delay_pos[0]
    for h in range(2):
        s = site_ids[h]
        b = body_ids[h]
        f0 = f1 = f2 = 0.0
        m0 = m1 = m2 = 0.0
        if active:
            v0 = (site_xpos[s, 0] - prev_pos[h, 0]) / dt
            v1 = (site_xpos[s, 1] - prev_pos[h, 1]) / dt
            v2 = (site_xpos[s, 2] - prev_pos[h, 2]) / dt
            e0 = p_from[h, 0] + frac * (p_to[h, 0] - p_from[h, 0]) - site_xpos[s, 0]
            e1 = p_from[h, 1] + frac * (p_to[h, 1] - p_from[h, 1]) - site_xpos[s, 1]
            e2 = p_from[h, 2] + frac * (p_to[h, 2] - p_from[h, 2]) - site_xpos[s, 2]
            w0 = (p_to[h, 0] - p_from[h, 0]) / (substeps * dt)
            w1 = (p_to[h, 1] - p_from[h, 1]) / (substeps * dt)
            w2 = (p_to[h, 2] - p_from[h, 2]) / (substeps * dt)
            g = stiffness * (1.0 + k_i * integral[h])
            f0, f1, f2, capped = _clip_norm3(g * e0 + damping * (w0 - v0), g * e1 + damping * (w1 - v1),
                                             g * e2 + damping * (w2 - v2), max_force)
            # the lag of tau_r ago leaves the ring as the newest enters it
            old = (slot + 1) % n_buf
            delay_buf[h, slot] = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            if not capped:
                integral[h] += dt * (delay_buf[h, old] - leak * integral[h])
            a0 = a1 = a2 = 0.0
            for i in range(3):  # e = 1/2 sum_i r_i x r*_i (columns of actual / intended)
                c0, c1, c2 = xmat[b, i], xmat[b, 3 + i], xmat[b, 6 + i]
                d0 = r_from[h, i] + frac * (r_to[h, i] - r_from[h, i])
                d1 = r_from[h, 3 + i] + frac * (r_to[h, 3 + i] - r_from[h, 3 + i])
                d2 = r_from[h, 6 + i] + frac * (r_to[h, 6 + i] - r_from[h, 6 + i])
                a0 += 0.5 * (c1 * d2 - c2 * d1)
                a1 += 0.5 * (c2 * d0 - c0 * d2)
                a2 += 0.5 * (c0 * d1 - c1 * d0)
            m0, m1, m2, _ = _clip_norm3(k_rot * a0 - d_rot * cvel[b, 0], k_rot * a1 - d_rot * cvel[b, 1],
                                        k_rot * a2 - d_rot * cvel[b, 2], max_torque)
        r0 = site_xpos[s, 0] - xipos[b, 0]
        r1 = site_xpos[s, 1] - xipos[b, 1]
        r2 = site_xpos[s, 2] - xipos[b, 2]
        xfrc[b, 0] = f0
        xfrc[b, 1] = f1
        xfrc[b, 2] = f2
        xfrc[b, 3] = r1 * f2 - r2 * f1 + m0
        xfrc[b, 4] = r2 * f0 - r0 * f2 + m1
        xfrc[b, 5] = r0 * f1 - r1 * f0 + m2
        force[h, 0] = f0
        force[h, 1] = f1
        force[h, 2] = f2
        force_sum[h, 0] += f0
        force_sum[h, 1] += f1
        force_sum[h, 2] += f2
        prev_pos[h, 0] = site_xpos[s, 0]
        prev_pos[h, 1] = site_xpos[s, 1]
        prev_pos[h, 2] = site_xpos[s, 2]
    if active:
        delay_pos[0] = (slot + 1) % n_buf


class ScriptedHuman:
    """The human acting on one MjData. Per network step call ``set_intention(x)`` (x: the
    intended normalised observed-joint angles at the end of the step, or None to let go);
    per physics step call ``physics_step(k)`` after ``mj_step1``. ``params``: the task's
    ``[human]`` (``torobo_sim.params.HumanParams``; its ``seed`` seeds the schedule, not this)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, params: HumanParams,
                 grasp_stiffness: float = GRASP_STIFFNESS, grasp_damping: float = GRASP_DAMPING,
                 grasp_max_torque: float = GRASP_MAX_TORQUE):
        if not isinstance(params, HumanParams):
            raise TypeError(f"ScriptedHuman: params must be HumanParams, got {type(params).__name__}")
        self.params = params
        p = params.as_dict()
        self.model, self.data = model, data
        self.stiffness, self.damping, self.max_force = p["stiffness"], p["damping"], p["max_force"]
        self.gains = np.array([p["stiffness"], p["damping"], p["max_force"], p["integral_gain"],
                               1.0 / p["integral_time"], grasp_stiffness, grasp_damping, grasp_max_torque])
        n_delay = int(round(p["reaction_delay"] / rm.PHYSICS_DT))
        self.site_ids = np.array([model.site(s).id for s in rm.HAND_SITES])
        self.body_ids = np.array([model.site_bodyid[i] for i in self.site_ids])
        self._fk = mujoco.MjData(model)
        self._fk_q = rm.hold_posture(model)
        self._obs_q = rm.joint_qpos_index(model, rm.OBSERVED_JOINTS)
        self._site_xpos, self._xipos, self._xfrc = data.site_xpos, data.xipos, data.xfrc_applied
        self._xmat, self._cvel = data.xmat, data.cvel
        self.r_from = np.zeros((2, 9))
        self.r_to = np.zeros((2, 9))
        self.prev_pos = np.zeros((2, 3))
        self.p_from = np.zeros((2, 3))
        self.p_to = np.zeros((2, 3))
        self.integral = np.zeros(2)                  # the efforts a_h (m*s)
        self.delay_buf = np.zeros((2, n_delay + 1))  # the last tau_r of lags ||e_h|| (m)
        self.delay_pos = np.zeros(1, dtype=np.int64)
        self.force = np.zeros((2, 3))
        self.force_sum = np.zeros((2, 3))  # summed over physics steps; the caller zeroes it
        self.active = False
        self.intention = None  # the normalised 4-vector set for the current step (None: let go)

    def _release(self) -> None:
        self.active = False
        self.intention = None
        self.integral[:] = 0.0
        self.delay_buf[:] = 0.0
        self.delay_pos[0] = 0

    def reset(self) -> None:
        """Let go; velocities restart from the current (forwarded) site positions."""
        self.prev_pos[:] = self._site_xpos[self.site_ids]
        self.force[:] = 0.0
        self._release()
        self._xfrc[self.body_ids] = 0.0

    def intended_hand_positions(self, x: np.ndarray) -> np.ndarray:
        """(2, 3) world positions of the grasp sites for the intended normalised observed
        angles ``x`` (other joints at the hold posture), by forward kinematics; the grasped
        bodies' rotation matrices are left in ``self._fk.xmat``."""
        from torobo_sim.robot.joints import denormalise

        self._fk.qpos[:] = self._fk_q
        self._fk.qpos[self._obs_q] = denormalise(np.asarray(x, dtype=float))
        mujoco.mj_kinematics(self.model, self._fk)
        return self._fk.site_xpos[self.site_ids].copy()

    def set_intention(self, x: np.ndarray | None) -> None:
        """Intended observed angles (normalised) at the end of the coming network step, or
        None: let go."""
        if x is None or not np.all(np.isfinite(x)):
            self._release()
            return
        p = self.intended_hand_positions(x)
        r = self._fk.xmat[self.body_ids]
        self.p_from[:] = self.p_to if self.active else p
        self.r_from[:] = self.r_to if self.active else r
        self.p_to[:] = p
        self.r_to[:] = r
        self.active = True
        self.intention = np.asarray(x, dtype=float).copy()

    def kernel_args(self) -> tuple:
        """``_human_kernel``'s arguments after k, for this network step (``physics_step``, and
        the compiled physics loop of ``env.sim``, which calls the kernel itself)."""
        return (rm.SUBSTEPS, rm.PHYSICS_DT, self.active, self._site_xpos, self._xipos, self._xmat, self._cvel,
                self.site_ids, self.body_ids, self.prev_pos, self.p_from, self.p_to, self.r_from, self.r_to,
                self.gains, self.integral, self.delay_buf, self.delay_pos, self._xfrc, self.force, self.force_sum)

    def physics_step(self, k: int) -> None:
        _human_kernel(k, *self.kernel_args())

    physics_step.kernel = _human_kernel  # what it runs, for a loop that compiles it in (env.sim)


kernel_cache.guard(globals())  # numba caches on this file alone: recompile when a source it imports changed
