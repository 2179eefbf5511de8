"""Run logs as ROS 2 bags: one MCAP per run (``<log name>.mcap``), profile "ros2", messages
CDR-encoded with their ROS 2 message definitions (``mcap-ros2-support``'s writer; its decoder,
``mcap_ros2.decoder.DecoderFactory``, reads them back, as do ``ros2 bag`` and Foxglove):

- ``/joint_states`` (sensor_msgs/msg/JointState): every joint's angle per step (the log's
  ``/torobo/joints``; a log without them: the observed joints' ``q_obs``), frame "world";
- ``/human/wrench/left``, ``/human/wrench/right`` (geometry_msgs/msg/WrenchStamped): the
  human's force at each wrist (N, world frame; torque zero), frame "world";
- ``/tf`` (tf2_msgs/msg/TFMessage): each link's pose in "world" (the log's ``/tf``; absent
  where the run did not log link poses).

Stamps and log times are the simulated time of each step (the log's ``time``). The run
record is the bag's ``run`` metadata.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from torobo_sim.errors import UserError

SEP = "=" * 80 + "\n"
TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
VECTOR3 = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
QUATERNION = "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"


def _msgdef(main: str, *deps: str) -> str:
    return main + "".join(SEP + d for d in deps)


MSGDEFS = {
    "sensor_msgs/msg/JointState": _msgdef(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        HEADER, TIME),
    "geometry_msgs/msg/WrenchStamped": _msgdef(
        "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n", HEADER, TIME,
        "MSG: geometry_msgs/Wrench\ngeometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n", VECTOR3),
    "tf2_msgs/msg/TFMessage": _msgdef(
        "geometry_msgs/TransformStamped[] transforms\n",
        "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/Transform transform\n", HEADER, TIME,
        "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
        VECTOR3, QUATERNION),
}
JOINTS_TOPIC, TF_TOPIC = "/joint_states", "/tf"
WRENCH_TOPICS = ("/human/wrench/left", "/human/wrench/right")
WORLD = "world"


def stamp(time_s: float) -> dict:
    """builtin_interfaces/Time of a simulated time (s), to the nanosecond."""
    sec, nanosec = divmod(int(round(float(time_s) * 1e9)), 1_000_000_000)
    return {"sec": int(sec), "nanosec": int(nanosec)}


def _vec(v) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def write_bag(path: Path, out: Path) -> dict:
    """The ROS 2 MCAP of the run log ``path``, written to ``out``; returns {topic: messages}."""
    from mcap_ros2.writer import Writer

    from torobo_sim.logs.reader import read_joint_states, read_run, read_transforms

    log = read_run(path, states=False)
    s, n = log.steps, len(log)
    times = np.asarray(s["time"], float)
    try:
        joint_names, _t, angles = read_joint_states(path)
    except UserError as e:
        if "no joint states" not in str(e):
            raise
        joint_names, angles = list(log.run.get("observed_joints") or []), np.asarray(s["q_obs"], float)
    links = None
    try:
        links = read_transforms(path)
    except UserError as e:
        if "no link transforms" not in str(e):
            raise
    for what, arr in (("joint angles", angles), ("link poses", links and links[2])):
        if arr is not None and len(arr) != n:
            raise UserError(f"{path}: {len(arr)} {what} for {n} steps")
    forces = np.asarray(s.get("human_force_vec", np.zeros((n, 6))), float).reshape(n, 2, 3)
    counts = {}
    with open(out, "wb") as f, Writer(f) as writer:
        schemas = {name: writer.register_msgdef(name, text) for name, text in MSGDEFS.items()}
        writer.add_metadata("run", {k: str(v) for k, v in log.metadata.get("run", {}).items()})

        def write(topic, datatype, message, k):
            t_ns = stamp(times[k])["sec"] * 1_000_000_000 + stamp(times[k])["nanosec"]
            writer.write_message(topic, schemas[datatype], message, log_time=t_ns, publish_time=t_ns, sequence=k)
            counts[topic] = counts.get(topic, 0) + 1

        for k in range(n):
            header = {"stamp": stamp(times[k]), "frame_id": WORLD}
            write(JOINTS_TOPIC, "sensor_msgs/msg/JointState",
                  {"header": header, "name": list(joint_names), "position": [float(a) for a in angles[k]],
                   "velocity": [], "effort": []}, k)
            for topic, force in zip(WRENCH_TOPICS, forces[k]):
                write(topic, "geometry_msgs/msg/WrenchStamped",
                      {"header": header, "wrench": {"force": _vec(force), "torque": _vec((0, 0, 0))}}, k)
            if links is not None:
                names, _lt, pos, quat = links
                write(TF_TOPIC, "tf2_msgs/msg/TFMessage", {"transforms": [
                    {"header": header, "child_frame_id": name,
                     "transform": {"translation": _vec(p),
                                   "rotation": {"x": float(q[1]), "y": float(q[2]), "z": float(q[3]), "w": float(q[0])}}}
                    for name, p, q in zip(names, pos[k], quat[k])]}, k)
    return counts


def write_bags(files: list[Path], root: Path, progress=None) -> dict:
    """One ROS 2 MCAP per log of ``files`` in the (new, empty) folder ``root``, named as the log."""
    stems = [f.stem for f in files]
    dup = sorted({x for x in stems if stems.count(x) > 1})
    if dup:
        raise UserError(f"two logs are named {dup[0]}.mcap: the bags are named after the logs, give distinct names")
    messages = 0
    for i, path in enumerate(files):
        counts = write_bag(path, root / f"{path.stem}.mcap")
        messages += sum(counts.values())
        if progress:
            progress(i + 1, len(files))
    return {"bags": len(files), "messages": messages}
