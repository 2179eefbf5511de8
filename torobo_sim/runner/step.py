"""One network step of the network side of a loop, as small pieces a loop composes
(``runner.interact`` uses them; ``runner.closed_loop`` does the same inline):

1. ``infer``: one ER step on X_t under the meta-prior w_t active now, E_r(t) into the
   regulator (which samples w_{t+1}), and the prior's one-step prediction as the next target;
2. ``step_record``: the StepRecord fields of step t (``pred_error`` is added when X_{t+1}
   arrives: ``closed_loop.prospective_prediction_error``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torobo_sim.robot.joints import denormalise


@dataclass(frozen=True)
class Inference:
    w: float          # meta-prior active at step t
    regime: str       # its regime ('high'/'low') as the regulator labels it
    res: object       # the ERResult
    x_pred: np.ndarray  # prediction of X_{t+1} (4, normalised)
    q_target: np.ndarray  # the next motor target (4, rad)
    switched: bool    # the regulator changed regime for step t + 1


def infer(er, regulator, x_t) -> Inference:
    """ER on X_t with w_t, regulator update from E_r(t), prediction as the next target."""
    w_t, regime_t = regulator.w, regulator.regime
    res = er.step(x_t, w_t)
    regulator.update(res.recon_error_avg)  # the w of step t + 1
    x_pred = np.asarray(res.prediction[0], dtype=float)
    return Inference(w=w_t, regime=regime_t, res=res, x_pred=x_pred, q_target=denormalise(x_pred),
                     switched=regulator.regime != regime_t)


def step_record(t: int, obs, phase: str, primitive: str, q_seen, x_t, inf: Inference, er_iterations: int,
                human_force_vec=None, hand_pos=None) -> dict:
    """The StepRecord fields of step t (``torobo_sim.logs.schema.STEP_FIELDS``) but
    ``pred_error``; ``human_force_vec`` and ``hand_pos`` default to the observation's."""
    res = inf.res
    force = np.asarray(obs.human_force_vec if human_force_vec is None else human_force_vec, dtype=float)
    return {
        "step": t, "time": obs.time, "phase": phase, "primitive": primitive, "w": inf.w,
        "q_obs": q_seen, "q_true": obs.q, "q_target": inf.q_target, "x_obs": x_t, "x_pred": inf.x_pred,
        "x_recon": res.recon_window[-1], "recon_error": res.recon_error,
        "recon_error_avg": res.recon_error_avg, "kl_l1": res.kl[0], "kl_l2": res.kl[1],
        "excess_torque": obs.excess_torque,
        "human_force": float(np.sum(np.linalg.norm(force.reshape(2, 3), axis=1))),
        "human_force_vec": force, "hand_pos": obs.hand_pos if hand_pos is None else hand_pos,
        "free_energy": res.free_energy_after, "er_iterations": er_iterations,
    }
