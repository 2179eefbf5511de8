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
from torobo_sim.replay.geometry import body_archetypes, logged_geoms

APP_ID = "torobo_sim_replay"
HIGH_RGB, LOW_RGB = (44, 160, 44), (255, 127, 14)  # high-w green, low-w orange
FORCE_SCALE = 0.01  # m of arrow per N of force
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


def _regime_colours(w: np.ndarray, w_high: float, w_low: float | None) -> np.ndarray:
    high = high_w(w, w_high, w_low)
    return np.where(high[:, None], np.array(HIGH_RGB, np.uint8), np.array(LOW_RGB, np.uint8)).astype(np.uint8)


def log_run(rec: rr.RecordingStream, path) -> dict:
    """Send one run's contents to ``rec``; returns counts (steps, bodies, geoms, ...)."""
    log = read_run(path, states=False)
    s = log.steps
    steps = np.asarray(s["step"], dtype=np.int64)
    n = len(steps)
    times = np.asarray(s["time"], dtype=float) if "time" in s else steps / 10.0
    step_col = rr.TimeColumn("step", sequence=steps)
    time_col = rr.TimeColumn("sim_time", duration=times)
    meta = log.run
    reg = meta.get("regulation", {})
    w_high = float(reg.get("w_high", np.max(s["w"])))
    colours = _regime_colours(np.asarray(s["w"], float), w_high, reg.get("w_low"))
    info = {"steps": n, "bodies": 0, "geoms": 0, "series": [], "arrows": False}

    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("run", rr.TextDocument("\n".join(f"{k}: {meta.get(k)}" for k in
                                             ("task", "model", "policy", "seed", "regulation", "version"))), static=True)

    # robot: static geoms per body, one pose per step from /tf
    try:
        names, tf_times, pos, quat = read_transforms(path)
    except UserError as e:
        if "no link transforms" not in str(e):
            raise
        names = None
    if names is not None:
        idx = np.clip(np.searchsorted(times, tf_times - 1e-9), 0, n - 1)
        tf_steps = rr.TimeColumn("step", sequence=steps[idx])
        tf_time = rr.TimeColumn("sim_time", duration=tf_times)
        geoms = body_archetypes(logged_geoms(log.metadata))
        for i, body in enumerate(names):
            entity = body_entity(body, names)
            rec.send_columns(entity, indexes=[tf_steps, tf_time],
                             columns=rr.Transform3D.columns(translation=pos[:, i], quaternion=quat[:, i][:, [1, 2, 3, 0]]))
            for kind, arch in geoms.get(body, {}).items():
                rec.log(f"{entity}/{kind}", arch, static=True)
                info["geoms"] += 1
        if not geoms:  # no geometry logged: the link origins as points
            rec.send_columns(f"{ROBOT}/link_origins", indexes=[tf_steps, tf_time],
                             columns=rr.Points3D.columns(positions=pos.reshape(-1, 3)).partition([len(names)] * len(tf_times)))
        info["bodies"] = len(names)

    # the human's force at both wrists (left, right), as arrows from the wrist sites
    if "hand_pos" in s and "human_force_vec" in s and s["hand_pos"].shape[-1] == 6:
        origins = s["hand_pos"].reshape(n * 2, 3)
        vectors = FORCE_SCALE * s["human_force_vec"].reshape(n * 2, 3)
        rec.log(FORCES, rr.Arrows3D.from_fields(colors=[(200, 30, 200), (30, 160, 200)],
                                                labels=["left wrist", "right wrist"]), static=True)
        rec.send_columns(FORCES, indexes=[step_col, time_col],
                         columns=rr.Arrows3D.columns(origins=origins, vectors=vectors).partition([2] * n))
        info["arrows"] = True

    # metrics, one line per field, each point coloured by the regime active at that step
    for name in SERIES:
        if name not in s:
            continue
        entity = SERIES_PATHS[name]
        rec.log(entity, rr.SeriesLines(names=name), static=True)
        rec.send_columns(entity, indexes=[step_col, time_col],
                         columns=[*rr.Scalars.columns(scalars=np.asarray(s[name], float)),
                                  *rr.SeriesLines.columns(colors=colours)])
        info["series"].append(entity)

    # observed X_t against the prediction made for it at t - 1 (x_pred[t-1])
    joints = meta.get("observed_joints") or [f"x{i}" for i in range(s["x_obs"].shape[1])]
    for i, joint in enumerate(joints):
        base = f"joints/{rr.escape_entity_path_part(str(joint))}"
        rec.log(f"{base}/observed", rr.SeriesLines(names=f"{joint} observed", colors=[(31, 119, 180)]), static=True)
        rec.log(f"{base}/predicted", rr.SeriesLines(names=f"{joint} predicted", colors=[(214, 39, 40)]), static=True)
        rec.send_columns(f"{base}/observed", indexes=[step_col, time_col],
                         columns=rr.Scalars.columns(scalars=s["x_obs"][:, i]))
        if n > 1:
            rec.send_columns(f"{base}/predicted", indexes=[rr.TimeColumn("step", sequence=steps[1:]),
                                                         rr.TimeColumn("sim_time", duration=times[1:])],
                             columns=rr.Scalars.columns(scalars=s["x_pred"][:-1, i]))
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
