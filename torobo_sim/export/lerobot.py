"""Run logs as a LeRobot dataset, the v2.1 layout LeRobot's ``LeRobotDataset`` loads (one
Parquet file and one MP4 per episode; one episode per run log):

    meta/info.json                 codebase_version "v2.1", fps, totals, paths, features
    meta/episodes.jsonl            {"episode_index", "tasks", "length"} per episode
    meta/tasks.jsonl               {"task_index", "task"} per task
    meta/episodes_stats.jsonl      {"episode_index", "stats": {feature: min/max/mean/std/count}}
    data/chunk-000/episode_000000.parquet
    videos/chunk-000/observation.images.arms/episode_000000.mp4

Columns of each Parquet file, one row per network step (``fps`` 10):

- ``observation.state`` (4, float32): the observed joints' angles as the network read them
  (``q_obs``, rad; names: the run's ``observed_joints``);
- ``action`` (4, float32): the target angles sent after the step (``q_target``, rad);
- ``observation.human_force`` (6, float32): the human's force at the left and right wrist
  (N, world), ``observation.meta_prior`` (1, float32): w;
- ``next.reward`` (float32): -excess torque (N*m) of the env step the action ran (the
  robot-level Gymnasium reward); ``next.done`` (bool): True on the episode's last row;
- ``timestamp`` (float32, s: frame_index / fps, the simulated time since the episode began),
  ``frame_index``, ``episode_index``, ``index`` (global), ``task_index`` (int64).

The MP4 (``observation.images.arms``) is the video renderer's (``video.episode``), one frame
per step, H.264 yuv420p, so frame k is row k.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np

from torobo_sim.errors import UserError

CODEBASE_VERSION = "v2.1"
CHUNKS_SIZE = 1000
DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
VIDEO_KEY = "observation.images.arms"
ROBOT_TYPE = "torobo"
WRIST_AXES = [f"{side}.{axis}" for side in ("left", "right") for axis in "xyz"]
IMAGE_STATS_FRAMES = 60  # frames of each video sampled for its image statistics


def _scalar(dtype):
    return {"dtype": dtype, "shape": [1], "names": None}


def features(joints: list[str], width: int, height: int, fps: float) -> dict:
    """info.json's ``features``: LeRobot's default columns and this dataset's."""
    return {
        "observation.state": {"dtype": "float32", "shape": [len(joints)], "names": list(joints)},
        "action": {"dtype": "float32", "shape": [len(joints)], "names": list(joints)},
        "observation.human_force": {"dtype": "float32", "shape": [6], "names": WRIST_AXES},
        "observation.meta_prior": {"dtype": "float32", "shape": [1], "names": ["w"]},
        VIDEO_KEY: {"dtype": "video", "shape": [height, width, 3], "names": ["height", "width", "channels"],
                    "info": {"video.height": height, "video.width": width, "video.codec": "h264",
                             "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": float(fps),
                             "video.channels": 3, "has_audio": False}},
        "next.reward": _scalar("float32"),
        "next.done": _scalar("bool"),
        "timestamp": _scalar("float32"),
        "frame_index": _scalar("int64"),
        "episode_index": _scalar("int64"),
        "index": _scalar("int64"),
        "task_index": _scalar("int64"),
    }


def task_text(run: dict) -> str:
    """The episode's task: its task file's ``[task] description``, else the task's name."""
    try:
        described = tomllib.loads(run.get("task_file") or "").get("task", {}).get("description")
    except tomllib.TOMLDecodeError:
        described = None
    name = str(run.get("task", "task"))
    return f"{name}: {described}" if described else name


def episode_table(steps: dict, episode_index: int, first_index: int, task_index: int, fps: float):
    """One episode's rows as a pyarrow Table with the columns of ``features``."""
    import pyarrow as pa

    n = len(steps["step"])

    def vectors(values, width):
        flat = pa.array(np.asarray(values, dtype=np.float32).reshape(n, width).ravel(), type=pa.float32())
        return pa.FixedSizeListArray.from_arrays(flat, width)

    frame = np.arange(n, dtype=np.int64)
    done = np.zeros(n, dtype=bool)
    done[-1] = True
    return pa.table({
        "observation.state": vectors(steps["q_obs"], np.asarray(steps["q_obs"]).shape[1]),
        "action": vectors(steps["q_target"], np.asarray(steps["q_target"]).shape[1]),
        "observation.human_force": vectors(steps.get("human_force_vec", np.zeros((n, 6))), 6),
        "observation.meta_prior": vectors(steps["w"], 1),
        "next.reward": pa.array(-np.asarray(steps["excess_torque"], dtype=np.float32), type=pa.float32()),
        "next.done": pa.array(done, type=pa.bool_()),
        "timestamp": pa.array((frame / fps).astype(np.float32), type=pa.float32()),
        "frame_index": pa.array(frame, type=pa.int64()),
        "episode_index": pa.array(np.full(n, episode_index, dtype=np.int64), type=pa.int64()),
        "index": pa.array(first_index + frame, type=pa.int64()),
        "task_index": pa.array(np.full(n, task_index, dtype=np.int64), type=pa.int64()),
    })


def _stats(values: np.ndarray) -> dict:
    """min/max/mean/std per dimension and the count, as LeRobot's episodes_stats.jsonl holds them."""
    v = np.asarray(values, dtype=np.float64)
    v = v.reshape(len(v), -1)
    return {"min": v.min(0).tolist(), "max": v.max(0).tolist(), "mean": v.mean(0).tolist(),
            "std": v.std(0).tolist(), "count": [int(len(v))]}


def episode_stats(table, video: Path) -> dict:
    """The episode's statistics: each numeric column's, and the video's per channel (values
    in [0, 1], shape (3, 1, 1) as LeRobot stores image statistics) from sampled frames."""
    import av

    out = {}
    for name in table.column_names:
        out[name] = _stats(np.array(table.column(name).to_pylist(), dtype=np.float64))
    with av.open(str(video)) as c:
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    pick = np.linspace(0, len(frames) - 1, min(IMAGE_STATS_FRAMES, len(frames))).round().astype(int)
    px = np.stack([frames[k] for k in pick]).reshape(-1, 3).astype(np.float64) / 255.0
    out[VIDEO_KEY] = {k: [[[x]] for x in v] for k, v in
                      (("min", px.min(0)), ("max", px.max(0)), ("mean", px.mean(0)), ("std", px.std(0)))}
    out[VIDEO_KEY]["count"] = [int(len(pick))]
    return out


def _write_jsonl(path: Path, records) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in records))


def write_dataset(files: list[Path], root: Path, progress=None, width: int = 480, height: int = 360,
                  quality: str = "fast") -> dict:
    """Write the LeRobot dataset of the logs ``files`` into the (new, empty) folder ``root``."""
    import pyarrow.parquet as pq

    from torobo_sim.logs.reader import read_run
    from torobo_sim.video.episode import check_video_args, render_video

    check_video_args(root / "check.mp4", 10, width, height, False)  # the size, before any work
    tasks, episodes, stats, joints, fps = {}, [], [], None, None
    total = 0
    for i, path in enumerate(files):
        log = read_run(path, states=False)
        run = log.run
        hz = float(run.get("network_hz", 10.0))
        hz = int(hz) if hz.is_integer() else hz  # LeRobot's fps: an integer where it is one
        names = list(run.get("observed_joints") or [f"joint{k}" for k in range(np.asarray(log.steps["q_obs"]).shape[1])])
        if fps is None:
            fps, joints = hz, names
        elif hz != fps or names != joints:
            raise UserError(f"{path}: network rate {hz} Hz / joints {names} differ from the first log's "
                            f"({fps} Hz, {joints}); one dataset has one rate and one state layout")
        task = task_text(run)
        task_index = tasks.setdefault(task, len(tasks))
        chunk = i // CHUNKS_SIZE
        table = episode_table(log.steps, i, total, task_index, fps)
        data = root / DATA_PATH.format(episode_chunk=chunk, episode_index=i)
        data.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, data)
        video = root / VIDEO_PATH.format(episode_chunk=chunk, video_key=VIDEO_KEY, episode_index=i)
        video.parent.mkdir(parents=True, exist_ok=True)
        render_video(path, video, fps=fps, width=width, height=height, quality=quality)
        episodes.append({"episode_index": i, "tasks": [task], "length": len(log)})
        stats.append({"episode_index": i, "stats": episode_stats(table, video)})
        total += len(log)
        if progress:
            progress(i + 1, len(files))
    meta = root / "meta"
    meta.mkdir()
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": ROBOT_TYPE, "total_episodes": len(files),
            "total_frames": total, "total_tasks": len(tasks), "total_videos": len(files),
            "total_chunks": (len(files) - 1) // CHUNKS_SIZE + 1, "chunks_size": CHUNKS_SIZE, "fps": fps,
            "splits": {"train": f"0:{len(files)}"}, "data_path": DATA_PATH, "video_path": VIDEO_PATH,
            "features": features(joints, width, height, fps)}
    (meta / "info.json").write_text(json.dumps(info, indent=4) + "\n")
    _write_jsonl(meta / "episodes.jsonl", episodes)
    _write_jsonl(meta / "tasks.jsonl", [{"task_index": k, "task": t} for t, k in tasks.items()])
    _write_jsonl(meta / "episodes_stats.jsonl", stats)
    return {"episodes": len(files), "frames": total, "tasks": len(tasks)}
