"""The rosbag2 sink (issue 28, point 3): real encoded runtime messages in, read back with rosbags."""

from __future__ import annotations

import json
import math
from fractions import Fraction

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader
from ruamel.yaml import YAML
from scipy.spatial.transform import Rotation

from imfo_runtime.errors import InputError
from imfo_runtime.robot.jaco import HOME_Q
from imfo_runtime.robot.kinematics import forward_kinematics
from imfo_runtime.runtime.messages import Decision, JacoState, encode
from imfo_runtime.runtime.ros2_bag import ROS2_JOINT_NAMES, Ros2BagSink, ros2_topic

KEY = "imfo/jaco1/jaco/state"
T0 = 1_766_600_000.125  # an epoch wall time (s): the header stamps must keep its nanoseconds


def _states(count: int) -> list[JacoState]:
    states = []
    for i in range(count):
        q = HOME_Q + 0.01 * i * np.arange(1, 7)
        objects = {"cup_1": (0.3, -0.2 + 0.001 * i, 0.05, 1.0, 0.0, 0.0, 0.0),
                   "bowl": (0.1, 0.4, 0.04, math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))}
        states.append(JacoState(
            robot_id="jaco1", node="robot", seq=i, sim_time=0.01 * i,
            wall_time=T0 + 0.01 * i + 1e-7 * i, q=tuple(q.tolist()),
            qd=tuple((0.1 * np.arange(6) + i).tolist()),
            q_target=tuple(q.tolist()), fingers=(0.15 + 0.01 * i,) * 3,
            grip_pos=tuple(forward_kinematics(q)[0].tolist()), tracking=True,
            objects=objects if i % 2 == 0 else None))
    return states


def _ns(seconds: float) -> int:
    return int(round(seconds * 1e9))


def test_joint_states_grip_and_objects_read_back_with_rosbags(tmp_path):
    states = _states(6)
    decision = Decision(robot_id="jaco1", node="planner", seq=0, sim_time=0.02,
                        wall_time=T0 + 0.02, request_id="r1", task_id="t1", action_index=0,
                        kind="reach", target="cup_1", deadline=30.0, elapsed=0.0,
                        speed="normal", duration=9.5)
    bag = tmp_path / "run_bag"
    sink = Ros2BagSink(bag)
    for state in states:
        sink.write(KEY, encode(state), _ns(state.sim_time) + 5)
    sink.write("imfo/jaco1/planner/decision", encode(decision), 42)
    sink.write(KEY, b"not json", 43)              # skipped, not raised
    sink.write(KEY, b'{"type": "nope"}', 44)       # skipped, not raised
    assert not bag.exists()                       # nothing at the target until close
    sink.close()
    assert sink.skipped == 2
    assert [p.name for p in tmp_path.iterdir()] == ["run_bag"]   # the staging folder is gone
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run_bag.mcap"]

    with AnyReader([bag]) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics == {"/imfo/jaco1/joint_states": "sensor_msgs/msg/JointState",
                          "/imfo/jaco1/grip_pose": "geometry_msgs/msg/PoseStamped",
                          "/tf": "tf2_msgs/msg/TFMessage",
                          "/imfo/jaco1/planner/decision": "std_msgs/msg/String"}
        got: dict[str, list] = {t: [] for t in topics}
        for connection, log_time, raw in reader.messages():
            got[connection.topic].append((log_time, reader.deserialize(raw, connection.msgtype)))

    joints = got["/imfo/jaco1/joint_states"]
    assert len(joints) == len(states)
    for (log_time, msg), state in zip(joints, states, strict=True):
        assert log_time == _ns(state.sim_time) + 5
        # the stamp is the wall time to the nanosecond (a float64 epoch time holds ~0.24 us)
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        assert abs(stamp - Fraction(state.wall_time) * 10**9) <= Fraction(1, 2)
        assert 0 <= msg.header.stamp.nanosec < 10**9
        assert list(msg.name) == list(ROS2_JOINT_NAMES)
        assert list(msg.name[:6]) == [f"joint_{i}" for i in range(1, 7)]
        np.testing.assert_array_equal(msg.position, [*state.q, *state.fingers])
        np.testing.assert_array_equal(msg.velocity[:6], state.qd)
        assert np.isnan(msg.velocity[6:]).all() and len(msg.effort) == 0

    poses = got["/imfo/jaco1/grip_pose"]
    assert len(poses) == len(states)
    for (_, msg), state in zip(poses, states, strict=True):
        assert msg.header.frame_id == "jaco1/base"
        p = msg.pose.position
        assert (p.x, p.y, p.z) == state.grip_pos
        o = msg.pose.orientation
        expected = forward_kinematics(np.asarray(state.q))[1]
        np.testing.assert_allclose(Rotation.from_quat([o.x, o.y, o.z, o.w]).as_matrix(),
                                   expected, atol=1e-12)

    tf = got["/tf"]
    assert len(tf) == 3                           # only the states that carry objects
    for (_, msg), state in zip(tf, states[::2], strict=True):
        by_child = {t.child_frame_id: t for t in msg.transforms}
        assert sorted(by_child) == ["jaco1/bowl", "jaco1/cup_1"]
        for name, pose in state.objects.items():
            t = by_child[f"jaco1/{name}"]
            assert t.header.frame_id == "jaco1/base"
            assert (t.transform.translation.x, t.transform.translation.y,
                    t.transform.translation.z) == pose[:3]
            r = t.transform.rotation
            assert (r.w, r.x, r.y, r.z) == pose[3:]

    (log_time, text), = got["/imfo/jaco1/planner/decision"]
    assert log_time == 42 and json.loads(text.data)["duration"] == 9.5


def test_the_bag_is_rosbag2_with_mcap_storage_and_a_bare_reader_sees_the_counts(tmp_path):
    bag = tmp_path / "b"
    with Ros2BagSink(bag) as sink:
        for state in _states(4):
            sink.write(KEY, encode(state), _ns(state.sim_time))
    with Reader(bag) as reader:
        assert reader.message_count == 4 + 4 + 2
        assert reader.duration == _ns(0.03) + 1   # log times 0 .. 30 ms
    meta = YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap" and meta["relative_file_paths"] == ["b.mcap"]
    assert sink.counts == {"/imfo/jaco1/joint_states": 4, "/imfo/jaco1/grip_pose": 4, "/tf": 2}


def test_an_existing_bag_is_replaced_only_when_the_new_one_is_complete(tmp_path):
    bag = tmp_path / "b"
    with Ros2BagSink(bag) as sink:
        sink.write(KEY, encode(_states(1)[0]), 1)
    before = sorted(p.name for p in bag.iterdir())
    with pytest.raises(RuntimeError, match="boom"):
        with Ros2BagSink(bag) as sink:
            for state in _states(3):
                sink.write(KEY, encode(state), 1)
            raise RuntimeError("boom")
    with Reader(bag) as reader:                    # the old bag, untouched
        assert reader.message_count == 3 and sorted(p.name for p in bag.iterdir()) == before
    with Ros2BagSink(bag) as sink:
        for state in _states(3):
            sink.write(KEY, encode(state), 1)
    with Reader(bag) as reader:
        assert reader.message_count == 3 * 2 + 2
    assert [p.name for p in tmp_path.iterdir()] == ["b"]


def test_bad_paths_are_one_line_errors(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(InputError, match=r"^--ros2: path '.*f' is a file"):
        Ros2BagSink(tmp_path / "f")
    with pytest.raises(InputError, match=r"^--ros2: folder '.*missing' of"):
        Ros2BagSink(tmp_path / "missing" / "bag")


def test_topics_are_legal_ros_names():
    assert ros2_topic("imfo/jaco1/jaco/state") == "/imfo/jaco1/jaco/state"
    assert ros2_topic("imfo/robot-2/task/event") == "/imfo/robot_2/task/event"
    assert ros2_topic("imfo/2nd/x.y") == "/imfo/_2nd/x_y"
