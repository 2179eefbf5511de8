"""torobo-sim export: a LeRobot dataset (LeRobot's v2.1 layout: a Parquet file per episode
with its documented columns, an MP4 per episode from the video renderer, meta/info.json and
the jsonl files) checked with pyarrow, and ROS 2 bags whose every message mcap_ros2's
decoder reads back; the folder is written whole, never over an existing one without force."""

import json

import av
import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from torobo_sim import paths
from torobo_sim.cli import main
from torobo_sim.errors import UserError
from torobo_sim.export import export_runs
from torobo_sim.logs.reader import read_joint_states, read_run, read_transforms

STEPS = (14, 9)
# LeRobot's default columns (lerobot.common.datasets.utils.DEFAULT_FEATURES) and the ones its
# loader and policies expect of a dataset with a state, an action and a reward.
LEROBOT_COLUMNS = {"observation.state", "action", "next.reward", "next.done", "timestamp", "frame_index",
                   "episode_index", "index", "task_index"}


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    from torobo_sim.runner.closed_loop import run_episode

    folder = tmp_path_factory.mktemp("export") / "logs"
    folder.mkdir()
    run_episode("task3", paths.MODELS_DIR / "task3_seed0.pt", steps=STEPS[0], out_path=folder / "a.mcap")
    run_episode("task1", paths.MODELS_DIR / "pfsm_seed0.pt", steps=STEPS[1], seed=1, out_path=folder / "b.mcap")
    return folder


def test_lerobot_dataset_has_lerobots_layout(logs, tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["export", str(logs), "--format", "lerobot", "--out", str(out), "--width", "160",
                 "--height", "120"]) == 0
    assert "2 run(s) as lerobot" in capsys.readouterr().out
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v2.1" and info["fps"] == 10
    assert info["total_episodes"] == 2 and info["total_frames"] == sum(STEPS) and info["total_videos"] == 2
    assert info["splits"] == {"train": "0:2"} and info["chunks_size"] == 1000
    feats = info["features"]
    assert LEROBOT_COLUMNS | {"observation.images.arms"} <= set(feats)
    assert feats["observation.images.arms"]["dtype"] == "video"
    assert feats["observation.images.arms"]["shape"] == [120, 160, 3]
    episodes = [json.loads(line) for line in (out / "meta" / "episodes.jsonl").read_text().splitlines()]
    tasks = [json.loads(line) for line in (out / "meta" / "tasks.jsonl").read_text().splitlines()]
    stats = [json.loads(line) for line in (out / "meta" / "episodes_stats.jsonl").read_text().splitlines()]
    assert [e["length"] for e in episodes] == list(STEPS)
    assert [t["task_index"] for t in tasks] == [0, 1] and tasks[0]["task"].startswith("task3")
    index = 0
    for ep, (log_name, n) in enumerate(zip(("a", "b"), STEPS)):
        data = out / info["data_path"].format(episode_chunk=0, episode_index=ep)
        video = out / info["video_path"].format(episode_chunk=0, video_key="observation.images.arms", episode_index=ep)
        table = pq.read_table(data)
        columns = set(table.column_names)
        assert columns == {k for k, f in feats.items() if f["dtype"] != "video"}
        for name in columns:  # each column's type is the one info.json declares
            f, t = feats[name], table.schema.field(name).type
            if f["shape"] == [1] and name != "observation.meta_prior":
                assert str(t) == {"float32": "float", "int64": "int64", "bool": "bool"}[f["dtype"]], name
            else:
                assert t.list_size == f["shape"][0] and str(t.value_type) == "float", name
        s = read_run(logs / f"{log_name}.mcap").steps
        assert table.num_rows == n
        assert np.allclose(np.array(table["observation.state"].to_pylist()), s["q_obs"], atol=1e-6)
        assert np.allclose(np.array(table["action"].to_pylist()), s["q_target"], atol=1e-6)
        assert np.allclose(table["next.reward"].to_numpy(), -s["excess_torque"], rtol=1e-6)
        assert table["next.done"].to_pylist() == [False] * (n - 1) + [True]
        assert table["frame_index"].to_pylist() == list(range(n))
        assert table["index"].to_pylist() == list(range(index, index + n))
        assert set(table["episode_index"].to_pylist()) == {ep} and set(table["task_index"].to_pylist()) == {ep}
        assert np.allclose(table["timestamp"].to_numpy(), np.arange(n) / 10, atol=1e-6)
        index += n
        with av.open(str(video)) as c:  # one frame per row
            assert sum(1 for _ in c.decode(video=0)) == n
        assert stats[ep]["episode_index"] == ep and stats[ep]["stats"]["action"]["count"] == [n]
        assert np.array(stats[ep]["stats"]["observation.images.arms"]["mean"]).shape == (3, 1, 1)


def test_ros2_bags_decode_with_mcap_ros2(logs, tmp_path):
    out = tmp_path / "bags"
    info = export_runs([logs / "a.mcap", logs / "b.mcap"], "ros2", out)
    assert info["bags"] == 2
    for log_name, n in zip(("a", "b"), STEPS):
        path = logs / f"{log_name}.mcap"
        s = read_run(path).steps
        names, _, angles = read_joint_states(path)
        link_names, _, pos, quat = read_transforms(path)
        seen = {}
        with open(out / f"{log_name}.mcap", "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            assert reader.get_header().profile == "ros2"
            summary = reader.get_summary()
            assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
            assert {sc.encoding for sc in summary.schemas.values()} == {"ros2msg"}
            for schema, channel, message, decoded in reader.iter_decoded_messages():
                k = seen.get(channel.topic, 0)
                seen[channel.topic] = k + 1
                t = s["time"][k]
                if channel.topic == "/joint_states":
                    assert schema.name == "sensor_msgs/msg/JointState"
                    assert list(decoded.name) == names and np.allclose(decoded.position, angles[k])
                    stamp = decoded.header.stamp
                elif channel.topic.startswith("/human/wrench/"):
                    assert schema.name == "geometry_msgs/msg/WrenchStamped"
                    side = 0 if channel.topic.endswith("left") else 1
                    force = s["human_force_vec"][k].reshape(2, 3)[side]
                    assert np.allclose([decoded.wrench.force.x, decoded.wrench.force.y, decoded.wrench.force.z], force)
                    stamp = decoded.header.stamp
                else:
                    assert channel.topic == "/tf" and schema.name == "tf2_msgs/msg/TFMessage"
                    assert [tr.child_frame_id for tr in decoded.transforms] == link_names
                    tr = decoded.transforms[0]
                    assert np.allclose([tr.transform.translation.x, tr.transform.translation.y,
                                        tr.transform.translation.z], pos[k, 0])
                    assert np.allclose([tr.transform.rotation.w, tr.transform.rotation.x], quat[k, 0, :2])
                    stamp = tr.header.stamp
                assert stamp.sec + 1e-9 * stamp.nanosec == pytest.approx(t, abs=1e-9)
                assert message.log_time == stamp.sec * 10**9 + stamp.nanosec
        assert seen == {"/joint_states": n, "/human/wrench/left": n, "/human/wrench/right": n, "/tf": n}


def test_export_never_writes_over_a_folder_without_force(logs, tmp_path, capsys):
    out = tmp_path / "bags"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    assert main(["export", str(logs / "a.mcap"), "--format", "ros2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "output folder exists" in err and "--force" in err and len(err.splitlines()) == 1
    assert [p.name for p in out.iterdir()] == ["mine.txt"]
    assert main(["export", str(logs / "a.mcap"), "--format", "ros2", "--out", str(out), "--force"]) == 0
    assert [p.name for p in out.iterdir()] == ["a.mcap"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp folder left
    with pytest.raises(UserError, match=r"holds\) an input"):
        export_runs([logs / "a.mcap"], "ros2", logs, force=True)
    with pytest.raises(UserError, match="no such log"):
        export_runs([tmp_path / "none.mcap"], "ros2", tmp_path / "x")
    with pytest.raises(UserError, match="format 'csv'"):
        export_runs([logs / "a.mcap"], "csv", tmp_path / "x")
    assert (logs / "a.mcap").is_file()


def test_a_failed_export_leaves_nothing(logs, tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap")
    with pytest.raises(UserError, match="bad.mcap"):
        export_runs([logs / "a.mcap", bad], "ros2", tmp_path / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.mcap"]
