"""The scripted human: holds both forearms and pulls each toward where its own intended
motion puts that hand.

Per physics step, for each hand h (grasp site p_h, velocity v_h):

    F_h = clip_norm(K (p*_h - p_h) + D (v*_h - v_h), F_max)          spring-damper, capped

applied through ``xfrc_applied`` of the site's body as the wrench of a force at the site:
force F_h, torque (p_h - xipos_body) x F_h. The grasp also holds the forearm's orientation
(a hand around a forearm transmits torque), a weak rotational spring-damper:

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

import mujoco
import numpy as np
from numba import njit

from torobo_sim.robot import model as rm

DEFAULT_STIFFNESS = 400.0  # N/m
DEFAULT_DAMPING = 40.0     # N*s/m
DEFAULT_MAX_FORCE = 60.0   # N
GRASP_STIFFNESS = 80.0     # N*m/rad, orientation spring of the grasp
GRASP_DAMPING = 6.0        # N*m*s/rad
GRASP_MAX_TORQUE = 20.0     # N*m


@njit(cache=True)
def _human_kernel(k, substeps, dt, active, site_xpos, xipos, xmat, cvel, site_ids, body_ids,
                  prev_pos, p_from, p_to, r_from, r_to, stiffness, damping, max_force,
                  k_rot, d_rot, max_torque, xfrc, force, force_sum):
    """One physics step of F = clip_norm(K (p* - p) + D (v* - v), F_max) for both hands, written
    into ``xfrc`` (force and torque about the body COM) and ``force`` (2, 3); adds the force
    to ``force_sum`` (2, 3)."""
    frac = k / substeps
    for h in range(2):
        s = site_ids[h]
        b = body_ids[h]
        f0 = 0.0
        f1 = 0.0
        f2 = 0.0
        if active:
            v0 = (site_xpos[s, 0] - prev_pos[h, 0]) / dt
            v1 = (site_xpos[s, 1] - prev_pos[h, 1]) / dt
            v2 = (site_xpos[s, 2] - prev_pos[h, 2]) / dt
            t0 = p_from[h, 0] + frac * (p_to[h, 0] - p_from[h, 0])
            t1 = p_from[h, 1] + frac * (p_to[h, 1] - p_from[h, 1])
            t2 = p_from[h, 2] + frac * (p_to[h, 2] - p_from[h, 2])
            w0 = (p_to[h, 0] - p_from[h, 0]) / (substeps * dt)
            w1 = (p_to[h, 1] - p_from[h, 1]) / (substeps * dt)
            w2 = (p_to[h, 2] - p_from[h, 2]) / (substeps * dt)
            f0 = stiffness * (t0 - site_xpos[s, 0]) + damping * (w0 - v0)
            f1 = stiffness * (t1 - site_xpos[s, 1]) + damping * (w1 - v1)
            f2 = stiffness * (t2 - site_xpos[s, 2]) + damping * (w2 - v2)
            n = np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
            if n > max_force:
                c = max_force / n
                f0 *= c
                f1 *= c
                f2 *= c
        m0 = 0.0
        m1 = 0.0
        m2 = 0.0
        if active:
            e0 = 0.0
            e1 = 0.0
            e2 = 0.0
            for i in range(3):  # e = 1/2 sum_i r_i x r*_i (columns of actual / intended)
                a0, a1, a2 = xmat[b, i], xmat[b, 3 + i], xmat[b, 6 + i]
                c0 = r_from[h, i] + frac * (r_to[h, i] - r_from[h, i])
                c1 = r_from[h, 3 + i] + frac * (r_to[h, 3 + i] - r_from[h, 3 + i])
                c2 = r_from[h, 6 + i] + frac * (r_to[h, 6 + i] - r_from[h, 6 + i])
                e0 += 0.5 * (a1 * c2 - a2 * c1)
                e1 += 0.5 * (a2 * c0 - a0 * c2)
                e2 += 0.5 * (a0 * c1 - a1 * c0)
            m0 = k_rot * e0 - d_rot * cvel[b, 0]
            m1 = k_rot * e1 - d_rot * cvel[b, 1]
            m2 = k_rot * e2 - d_rot * cvel[b, 2]
            n = np.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
            if n > max_torque:
                c = max_torque / n
                m0 *= c
                m1 *= c
                m2 *= c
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


class ScriptedHuman:
    """The human acting on one MjData. Per network step call ``set_intention(x)`` (x: the
    intended normalised observed-joint angles at the end of the step, or None to let go);
    per physics step call ``physics_step(k)`` after ``mj_step1``."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData,
                 stiffness: float = DEFAULT_STIFFNESS, damping: float = DEFAULT_DAMPING,
                 max_force: float = DEFAULT_MAX_FORCE, grasp_stiffness: float = GRASP_STIFFNESS,
                 grasp_damping: float = GRASP_DAMPING, grasp_max_torque: float = GRASP_MAX_TORQUE):
        for name, v in (("stiffness", stiffness), ("damping", damping), ("max_force", max_force)):
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"human {name} {v}: must be a non-negative number")
        self.model, self.data = model, data
        self.stiffness, self.damping, self.max_force = float(stiffness), float(damping), float(max_force)
        self.k_rot, self.d_rot, self.max_torque = float(grasp_stiffness), float(grasp_damping), float(grasp_max_torque)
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
        self.force = np.zeros((2, 3))
        self.force_sum = np.zeros((2, 3))  # summed over physics steps; the caller zeroes it
        self.active = False

    def reset(self) -> None:
        """Let go; velocities restart from the current (forwarded) site positions."""
        self.prev_pos[:] = self._site_xpos[self.site_ids]
        self.force[:] = 0.0
        self.active = False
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
            self.active = False
            return
        p = self.intended_hand_positions(x)
        r = self._fk.xmat[self.body_ids]
        self.p_from[:] = self.p_to if self.active else p
        self.r_from[:] = self.r_to if self.active else r
        self.p_to[:] = p
        self.r_to[:] = r
        self.active = True

    def physics_step(self, k: int) -> None:
        _human_kernel(k, rm.SUBSTEPS, rm.PHYSICS_DT, self.active, self._site_xpos, self._xipos,
                      self._xmat, self._cvel, self.site_ids, self.body_ids, self.prev_pos,
                      self.p_from, self.p_to, self.r_from, self.r_to, self.stiffness,
                      self.damping, self.max_force, self.k_rot, self.d_rot, self.max_torque,
                      self._xfrc, self.force, self.force_sum)
