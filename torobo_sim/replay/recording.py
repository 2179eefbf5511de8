"""A rerun recording of one run log: the robot in 3D posed from the logged link transforms,
the human's wrist forces as arrows, the metrics coloured by regime, observed against
predicted joint angles. Reads the MCAP log only."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from torobo_sim.analysis.samples import high_w
from torobo_sim.errors import UserError
from torobo_sim.fileio import atomic_path, check_output_path
from torobo_sim.logs.reader import read_run, read_transforms
from torobo_sim.logs.scene import FORCE_SCALE, REGIME_RGB, WRIST_LABELS
from torobo_sim.replay.geometry import body_archetypes, logged_geoms

APP_ID = "torobo_sim_replay"
HIGH_RGB, LOW_RGB = REGIME_RGB["high"], REGIME_RGB["low"]
SERIES = ("w", "recon_error_avg", "recon_error", "excess_torque", "kl_l1", "kl_l2", "pred_error")
SERIES_PATHS = {"w": "plots/w", "recon_error_avg": "plots/E_r", "recon_error": "plots/recon_error",
                "excess_torque": "plots/excess_torque", "kl_l1": "plots/kl/layer1", "kl_l2": "plots/kl/layer2",
                "pred_error": "plots/pred_error"}
ROBOT = "world/robot"
FORCES = "world/human_force"


def body_entity(body: str, all_bodies) -> str:
    """Entity path of a body: its name's '/' parts as path parts, unless one body's name is
    a prefix of another's (then the name is one escaped part)."""
    nested = not any(b != body and b.startswith(body + "/") for b in all_bodies)
    return f"{ROBOT}/{body}" if nested else f"{ROBOT}/{rr.escape_entity_path_part(body)}"


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(origin="/world", name="robot and human force"),
        rrb.Vertical(rrb.TimeSeriesView(origin="/plots", name="metrics (green: high w, orange: low w)"),
                     rrb.TimeSeriesView(origin="/joints", name="observed vs predicted (normalised)")),
        column_shares=[3, 2]))


def regime_colours(w: np.ndarray, w_high: float, w_low: float | None) -> np.ndarray:
    """(n, 3) uint8: each step's colour by the regime of its w (green high, orange low)."""
    high = high_w(w, w_high, w_low)
    return np.where(high[:, None], np.array(HIGH_RGB, np.uint8), np.array(LOW_RGB, np.uint8)).astype(np.uint8)



def joint_labels(meta: dict, n: int) -> list[str]:
    return list(meta.get("observed_joints") or [f"x{i}" for i in range(n)])


def log_static(rec: rr.RecordingStream, meta: dict, geoms: list[dict], body_names, joints,
               series=SERIES, arrows: bool = True) -> int:
    """The parts that do not change: axes, the run's description, each body's geoms in its
    frame, the styles of the arrows, of the metric lines ``series`` and of the joint lines.
    Returns the number of geom groups logged."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("run", rr.TextDocument("\n".join(f"{k}: {meta.get(k)}" for k in
                                             ("task", "model", "policy", "seed", "regulation", "version"))), static=True)
    n_geoms = 0
    if body_names is not None:
        archetypes = body_archetypes(geoms)
        for body in body_names:
            entity = body_entity(body, body_names)
            for kind, arch in archetypes.get(body, {}).items():
                rec.log(f"{entity}/{kind}", arch, static=True)
                n_geoms += 1
    if arrows:
        rec.log(FORCES, rr.Arrows3D.from_fields(colors=[(200, 30, 200), (30, 160, 200)],
                                                labels=list(WRIST_LABELS)), static=True)
    for name in series:
        rec.log(SERIES_PATHS[name], rr.SeriesLines(names=name), static=True)
    for joint in joints:
        base = f"joints/{rr.escape_entity_path_part(str(joint))}"
        rec.log(f"{base}/observed", rr.SeriesLines(names=f"{joint} observed", colors=[(31, 119, 180)]), static=True)
        rec.log(f"{base}/predicted", rr.SeriesLines(names=f"{joint} predicted", colors=[(214, 39, 40)]), static=True)
    return n_geoms


def log_poses(rec: rr.RecordingStream, body_names, steps, times, pos, quat, drawn: bool = True) -> None:
    """Each body's pose per step (pos (T, n, 3), quat wxyz (T, n, 4)); without ``drawn``
    geoms the link origins as points."""
    step_col = rr.TimeColumn("step", sequence=np.asarray(steps, dtype=np.int64))
    time_col = rr.TimeColumn("sim_time", duration=np.asarray(times, dtype=float))
    for i, body in enumerate(body_names):
        rec.send_columns(body_entity(body, body_names), indexes=[step_col, time_col],
                         columns=rr.Transform3D.columns(translation=pos[:, i], quaternion=quat[:, i][:, [1, 2, 3, 0]]))
    if not drawn:
        rec.send_columns(f"{ROBOT}/link_origins", indexes=[step_col, time_col],
                         columns=rr.Points3D.columns(positions=pos.reshape(-1, 3)).partition([len(body_names)] * len(steps)))


def log_steps(rec: rr.RecordingStream, steps, times, s: dict, colours, joints, x_pred_before=None) -> list[str]:
    """Per-step rows of steps ``steps`` (columns ``s``, one row each): the wrist-force arrows,
    each metric coloured by regime (``colours`` (n, 3)), observed X_t and the prediction made
    for it at t - 1 (``x_pred_before``: the prediction made before the first of these steps,
    if any). Returns the metric entities logged."""
    steps = np.asarray(steps, dtype=np.int64)
    n = len(steps)
    step_col = rr.TimeColumn("step", sequence=steps)
    time_col = rr.TimeColumn("sim_time", duration=np.asarray(times, dtype=float))
    if "hand_pos" in s and "human_force_vec" in s and np.asarray(s["hand_pos"]).shape[-1] == 6:
        origins = np.asarray(s["hand_pos"], float).reshape(n * 2, 3)
        vectors = FORCE_SCALE * np.asarray(s["human_force_vec"], float).reshape(n * 2, 3)
        rec.send_columns(FORCES, indexes=[step_col, time_col],
                         columns=rr.Arrows3D.columns(origins=origins, vectors=vectors).partition([2] * n))
    series = []
    for name in SERIES:
        if name not in s:
            continue
        rec.send_columns(SERIES_PATHS[name], indexes=[step_col, time_col],
                         columns=[*rr.Scalars.columns(scalars=np.asarray(s[name], float)),
                                  *rr.SeriesLines.columns(colors=colours)])
        series.append(SERIES_PATHS[name])
    x_obs, x_pred = np.asarray(s["x_obs"], float), np.asarray(s["x_pred"], float)
    if x_pred_before is None:
        pred_steps, pred_times, pred = steps[1:], np.asarray(times, float)[1:], x_pred[:-1]
    else:
        pred_steps, pred_times = steps, np.asarray(times, float)
        pred = np.vstack([np.asarray(x_pred_before, float)[None], x_pred[:-1]])
    for i, joint in enumerate(joints):
        base = f"joints/{rr.escape_entity_path_part(str(joint))}"
        rec.send_columns(f"{base}/observed", indexes=[step_col, time_col],
                         columns=rr.Scalars.columns(scalars=x_obs[:, i]))
        if len(pred_steps):
            rec.send_columns(f"{base}/predicted", indexes=[rr.TimeColumn("step", sequence=pred_steps),
                                                         rr.TimeColumn("sim_time", duration=pred_times)],
                             columns=rr.Scalars.columns(scalars=pred[:, i]))
    return series


def log_run(rec: rr.RecordingStream, path) -> dict:
    """Send one run's contents to ``rec``; returns counts (steps, bodies, geoms, ...)."""
    log = read_run(path, states=False)
    s = log.steps
    steps = np.asarray(s["step"], dtype=np.int64)
    n = len(steps)
    times = np.asarray(s["time"], dtype=float) if "time" in s else steps / 10.0
    meta = log.run
    reg = meta.get("regulation", {})
    w_high = float(reg.get("w_high", np.max(s["w"])))
    colours = regime_colours(np.asarray(s["w"], float), w_high, reg.get("w_low"))
    info = {"steps": n, "bodies": 0, "geoms": 0, "series": [], "arrows": False}

    try:  # robot: static geoms per body, one pose per step from /tf
        names, tf_times, pos, quat = read_transforms(path)
    except UserError as e:
        if "no link transforms" not in str(e):
            raise
        names = None
    joints = joint_labels(meta, s["x_obs"].shape[1])
    info["arrows"] = "hand_pos" in s and "human_force_vec" in s and s["hand_pos"].shape[-1] == 6
    info["geoms"] = log_static(rec, meta, logged_geoms(log.metadata), names, joints,
                               series=[k for k in SERIES if k in s], arrows=info["arrows"])
    if names is not None:
        idx = np.clip(np.searchsorted(times, tf_times - 1e-9), 0, n - 1)
        log_poses(rec, names, steps[idx], tf_times, pos, quat, drawn=info["geoms"] > 0)
        info["bodies"] = len(names)
    info["series"] = log_steps(rec, steps, times, s, colours, joints)
    return info


def replay(path, out, force: bool = False, connect: str | None = None, spawn: bool = False) -> dict:
    """Write ``out`` (.rrd) from the log at ``path`` (temp file, renamed when complete);
    with ``connect`` (a viewer's gRPC URL) or ``spawn`` also stream to a viewer."""
    path, out = Path(path), check_output_path(out, force)
    if not path.is_file():
        raise UserError(f"{path}: no such log file")
    read_run(path, states=False)  # fail on a bad log before anything is created
    rec = rr.RecordingStream(APP_ID, recording_id=f"{path.stem}")
    with atomic_path(out, suffix=".rrd") as tmp:
        sinks = [rr.FileSink(str(tmp))]
        if spawn:
            rec.spawn(connect=False)
            sinks.append(rr.GrpcSink())
        elif connect:
            sinks.append(rr.GrpcSink(connect))
        rec.set_sinks(*sinks, default_blueprint=blueprint())
        info = log_run(rec, path)
        rec.flush()
        rec.disconnect()
    info["out"] = str(out)
    return info
