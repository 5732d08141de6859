"""`imfo demos pair` (issue 24, point 5): a synthetic pair split into a human-only set and a
robot joint log (CSV, and a ROS 2 bag / bare MCAP with JointState), paired back by time."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from imfo_runtime.cli import main
from imfo_runtime.demos.io import load_demos, save_demos
from imfo_runtime.demos.pairing import human_clock
from imfo_runtime.demos.robot_log import read_robot_log, read_robot_log_csv
from imfo_runtime.demos.schema import Action
from imfo_runtime.demos.synth import generate_demos
from imfo_runtime.errors import InputError
from imfo_runtime.robot.jaco import ARM_JOINT_NAMES, HOME_Q
from imfo_runtime.runtime.messages import JacoState, encode
from imfo_runtime.runtime.ros2_bag import Ros2BagSink

OFFSET = 2.345            # s: robot clock minus human clock of the CSV log
EPOCH = 1_766_600_000.0   # s: the bag's stamps are wall times
RATE = 100.0              # Hz, the log's sample rate
GAP = 1.5                 # s between actions on the human clock
# Linear resampling of a 100 Hz log: |error| <= h^2/8 max|q''|; the splines' q'' stays under
# 0.5 rad/s^2 here, so 1e-5 rad bounds a given offset; an estimated offset adds its error times
# the joint speed (< 1 rad/s); the estimate lands within 2e-4 s (measured: 8.8e-5 s CSV, 1e-6 s bag).
ROW_TOL = 1e-5
OFFSET_TOL = 2e-4


@pytest.fixture(scope="module")
def original():
    """A small synthetic paired set (3 actions, one per speed; ~2 s to generate)."""
    return generate_demos(seed=1, per_speed=1, frames=40)


@pytest.fixture(scope="module")
def starts(original):
    """Each action's start on the human clock: back to back with GAP s between them."""
    out, t = {}, 1.0
    for action in original:
        out[action.action_id] = t
        t += action.duration + GAP
    return out


@pytest.fixture(scope="module")
def human(original, starts):
    """The human side only: robot rows replaced by the home pose, every id 'retargeted', the
    recording clock in meta 'segments' (as ``imfo demos import`` writes it)."""
    stripped = [Action(a.has, np.column_stack([np.tile(HOME_Q, (a.frames, 1)), a.ras[:, 6:]]),
                       a.kind, a.target, a.speed, a.action_id) for a in original]
    return original.replace_actions(
        stripped, segments=[{"index": i, "action_id": k, "start": s, "status": "imported"}
                            for i, (k, s) in enumerate(starts.items())],
        retargeted=list(original.action_ids), source="import")


def _joint_log(actions, starts, *, time_scale=1.0):
    """The robot's joints on a 100 Hz grid of the recording clock: each action's rows (frame t at
    ``start + t / time_scale``) through a cubic spline, minimum-jerk transits between actions,
    holds before and after."""
    spans = [(starts[a.action_id], starts[a.action_id] + a.duration / time_scale, a)
             for a in actions]
    grid = np.arange(0.0, spans[-1][1] + 1.0, 1.0 / RATE)
    joints = np.empty((len(grid), 6))
    splines = [CubicSpline(s + a.times / time_scale, a.joints) for s, _, a in spans]
    for i, t in enumerate(grid):
        for (s, e, _), spline in zip(spans, splines, strict=True):
            if s <= t <= e:
                joints[i] = spline(t)
                break
        else:
            before = [(e, a) for s, e, a in spans if e < t]
            after = [(s, a) for s, e, a in spans if s > t]
            if not before:
                joints[i] = actions[0].joints[0]
            elif not after:
                joints[i] = before[-1][1].joints[-1]
            else:
                (t0, a0), (t1, a1) = before[-1], after[0]
                u = (t - t0) / (t1 - t0)
                phase = 10 * u**3 - 15 * u**4 + 6 * u**5
                joints[i] = a0.joints[-1] + phase * (a1.joints[0] - a0.joints[-1])
    return grid, joints


@pytest.fixture(scope="module")
def robot_motion(original, starts):
    """The synthetic pair's robot side as a 100 Hz joint log on the human clock."""
    return _joint_log(list(original), starts)


def _write_csv(path, times, joints, header=("time", *ARM_JOINT_NAMES, "finger_1")):
    rows = [",".join(header)]
    for t, q in zip(times, joints, strict=True):
        rows.append(",".join(repr(float(v)) for v in (t, *q, 0.15)))
    path.write_text("\n".join(rows) + "\n")
    return path


def _write_bag(path, times, joints):
    """A rosbag2 as ``imfo record --ros2`` writes it; continuous joints wrapped to (-pi, pi] like
    a driver that reports them so."""
    wrapped = joints.copy()
    for j in (0, 3, 4, 5):
        wrapped[:, j] = np.angle(np.exp(1j * joints[:, j]))
    with Ros2BagSink(path) as sink:
        for seq, (t, q) in enumerate(zip(times, wrapped, strict=True)):
            state = JacoState(robot_id="jaco1", node="robot", seq=seq, sim_time=float(t - EPOCH),
                              wall_time=float(t), q=tuple(q.tolist()), qd=(0.0,) * 6,
                              q_target=tuple(q.tolist()), fingers=(0.15,) * 3,
                              grip_pos=(0.0, 0.0, 0.0), tracking=True)
            sink.write("imfo/jaco1/jaco/state", encode(state), seq)
    return path


def _pair(tmp_path, human, log, *extra):
    human_path = save_demos(human, tmp_path / "human.npz")
    out = tmp_path / "paired.npz"
    status = main(["demos", "pair", str(human_path), str(log), "--out", str(out), *extra])
    return status, out


def _check_recovered(paired, original):
    assert paired.action_ids == original.action_ids
    for got, want in zip(paired, original, strict=True):
        assert (got.kind, got.target, got.speed) == (want.kind, want.target, want.speed)
        np.testing.assert_array_equal(got.has, want.has)          # the human side untouched
        np.testing.assert_array_equal(got.ras[:, 6:], want.ras[:, 6:])   # grasp id and time
    return max(float(np.abs(g.ras[:, :6] - w.ras[:, :6]).max())
               for g, w in zip(paired, original, strict=True))


def test_csv_log_pairs_back_with_a_given_offset(tmp_path, human, original, robot_motion, capsys):
    grid, joints = robot_motion
    log = _write_csv(tmp_path / "log.csv", grid + OFFSET, joints)
    status, out = _pair(tmp_path, human, log, "--offset", str(OFFSET))
    assert status == 0, capsys.readouterr().err
    paired = load_demos(out)
    assert _check_recovered(paired, original) < ROW_TOL
    # a human-only start point really was replaced: the home pose is far from the originals
    assert max(float(np.abs(a.joints - HOME_Q).max()) for a in original) > 0.5
    assert paired.meta["paired"] == list(original.action_ids)
    assert paired.meta["retargeted"] == []
    assert paired.meta["robot_log"]["offset_method"] == "given"
    assert paired.meta["robot_log"]["ignored"] == ["finger_1"]
    assert f"clock offset {OFFSET:.6f} s (given" in capsys.readouterr().out


def test_csv_log_offset_is_estimated(tmp_path, human, original, robot_motion, capsys):
    grid, joints = robot_motion
    log = _write_csv(tmp_path / "log.csv", grid + OFFSET, joints)
    status, out = _pair(tmp_path, human, log)          # --offset auto is the default
    assert status == 0, capsys.readouterr().err
    paired = load_demos(out)
    found = paired.meta["robot_log"]
    assert found["offset_method"] == "auto" and abs(found["offset_s"] - OFFSET) < OFFSET_TOL
    assert found["correlation"] > 0.99
    assert _check_recovered(paired, original) < ROW_TOL + OFFSET_TOL * 1.0


def test_bag_and_bare_mcap_pair_back_with_the_offset_estimated(tmp_path, human, original,
                                                               robot_motion, capsys):
    grid, joints = robot_motion
    bag = _write_bag(tmp_path / "run_bag", grid + EPOCH + OFFSET, joints)
    for log in (bag, bag / "run_bag.mcap"):
        status, out = _pair(tmp_path, human, log, "--json")
        assert status == 0, capsys.readouterr().err
        paired = load_demos(out)
        record = paired.meta["robot_log"]
        assert record["topic"] == "/imfo/jaco1/joint_states"
        assert record["columns"] == list(ARM_JOINT_NAMES)
        # the stamps are epoch wall times: float64 keeps them to ~0.24 us
        assert abs(record["offset_s"] - (EPOCH + OFFSET)) < OFFSET_TOL
        # unwrapped back from (-pi, pi] to the model's angles
        assert _check_recovered(paired, original) < ROW_TOL + OFFSET_TOL * 1.0
    capsys.readouterr()


def test_a_log_that_ends_inside_an_action_is_refused_naming_it(tmp_path, human, original,
                                                               robot_motion, capsys):
    grid, joints = robot_motion
    last = original[-1]
    cut = grid < 1.0 + sum(a.duration + GAP for a in original.actions[:-1]) + 0.5 * last.duration
    log = _write_csv(tmp_path / "short.csv", grid[cut] + OFFSET, joints[cut])
    status, out = _pair(tmp_path, human, log, "--offset", str(OFFSET))
    err = capsys.readouterr().err
    assert status == 2 and not out.exists()
    assert err.count("\n") == 1
    stop = grid[cut][-1] + OFFSET
    end = 1.0 + sum(a.duration + GAP for a in original.actions[:-1]) + last.duration + OFFSET
    assert f"action {last.action_id} ({last.kind} {last.target}): robot log" in err
    assert f"does not cover {stop:.3f}..{end:.3f} s" in err
    # --offset auto: no offset fits every action in, said in one line
    status, _ = _pair(tmp_path, human, log)
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "no offset puts them all inside it" in err


def test_a_gap_inside_an_action_is_refused_naming_the_interval(tmp_path, human, original,
                                                               robot_motion, capsys):
    grid, joints = robot_motion
    middle = original[1]
    start = 1.0 + original[0].duration + GAP
    hole = (grid > start + 1.0) & (grid < start + 1.2)    # 0.2 s: 20 periods, over 5
    log = _write_csv(tmp_path / "gap.csv", grid[~hole] + OFFSET, joints[~hole])
    status, _ = _pair(tmp_path, human, log, "--offset", str(OFFSET))
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1
    assert f"action {middle.action_id} ({middle.kind} {middle.target})" in err
    assert "no sample for 0.2" in err
    # 0.04 s (4 periods) is under the 5-period limit: paired
    small = (grid > start + 1.0) & (grid < start + 1.035)
    log = _write_csv(tmp_path / "small.csv", grid[~small] + OFFSET, joints[~small])
    status, _ = _pair(tmp_path, human, log, "--offset", str(OFFSET))
    assert status == 0, capsys.readouterr().err


def test_a_joint_outside_the_limits_is_refused(tmp_path, human, robot_motion, capsys):
    grid, joints = robot_motion
    bent = joints.copy()
    bent[:, 1] = 0.5                                       # joint_2's range starts at 0.8203
    log = _write_csv(tmp_path / "bent.csv", grid + OFFSET, bent)
    status, _ = _pair(tmp_path, human, log, "--offset", str(OFFSET))
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1
    assert "joint_2 value 0.5 rad" in err and "outside the JACO limits [0.820305" in err


def test_a_log_unlike_the_human_motion_is_refused_by_auto(tmp_path, human, robot_motion, capsys):
    grid, joints = robot_motion
    rng = np.random.default_rng(0)
    still = np.tile(HOME_Q, (len(grid), 1)) + 1e-3 * rng.standard_normal((len(grid), 6))
    log = _write_csv(tmp_path / "still.csv", grid, still)
    status, _ = _pair(tmp_path, human, log)
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "correlation" in err and "--offset S" in err


@pytest.mark.parametrize(("header", "message"), [
    (("time", "joint_1", "joint_2", "joint_4", "joint_5", "joint_6", "joint_7"),
     "no column for joint_3"),
    (("time", "joint_1", "j1", "joint_3", "joint_4", "joint_5", "joint_6"),
     "column 'j1' is joint_1 again (already 'joint_1')"),
    (("clock", *ARM_JOINT_NAMES), "0 time columns (none) in header 'clock'"),
    (("time", "t", *ARM_JOINT_NAMES[:5]), "2 time columns ('time', 't')"),
    (("time", "joint_1", "joint_1", *ARM_JOINT_NAMES[2:]), "column 'joint_1' appears twice"),
])
def test_bad_csv_headers_are_one_line_naming_the_column(tmp_path, human, header, message, capsys):
    path = tmp_path / "bad.csv"
    path.write_text(",".join(header) + "\n" + ",".join(["1.0"] * len(header)) + "\n"
                    + ",".join(["2.0"] * len(header)) + "\n")
    status, out = _pair(tmp_path, human, path, "--offset", "0")
    err = capsys.readouterr().err
    assert status == 2 and not out.exists() and err.count("\n") == 1
    assert message in err


def test_csv_values_and_time_are_checked_by_line(tmp_path):
    header = "t," + ",".join(ARM_JOINT_NAMES)
    path = tmp_path / "v.csv"
    path.write_text(f"{header}\n0.0,{','.join(['1.0'] * 6)}\n0.1,1,1,x,1,1,1\n")
    with pytest.raises(InputError, match=r"column 'joint_3' value 'x' at line 3 is not a number"):
        read_robot_log_csv(path)
    path.write_text(f"{header}\n0.5,{','.join(['1.0'] * 6)}\n0.5,{','.join(['1.0'] * 6)}\n")
    with pytest.raises(InputError, match=r"time 0.5 s at line 3 is not after 0.5 s at line 2"):
        read_robot_log_csv(path)


def test_accepted_csv_forms_prefixed_names_nanoseconds_and_rostopic(tmp_path):
    q = np.array([[4.8, 2.9, 1.0, 4.2, 1.4, 1.3], [4.81, 2.91, 1.01, 4.21, 1.41, 1.31]])
    names = [f"j2n6s300_joint_{i}" for i in range(1, 7)]
    path = tmp_path / "kinova.csv"
    path.write_text("time_ns;" + ";".join(names) + "\n"
                    + "\n".join(f"{n};" + ";".join(map(repr, row))
                                for n, row in zip((10**9, 10**9 + 10**7), q.tolist(),
                                                  strict=True)) + "\n")
    log = read_robot_log(path)
    np.testing.assert_allclose(log.times, [1.0, 1.01], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(log.joints, q)
    assert log.columns == tuple(names)
    # rostopic echo -p: names per row, in any order (here reversed), %time in ns
    order = list(range(5, -1, -1))
    head = ["%time", *[f"field.name{k}" for k in range(6)],
            *[f"field.position{k}" for k in range(6)]]
    rows = [",".join(head)]
    for n, row in zip((5 * 10**8, 6 * 10**8), q, strict=True):
        rows.append(",".join([str(n), *[f"jaco_joint_{i + 1}" for i in order],
                              *[repr(float(row[i])) for i in order]]))
    path = tmp_path / "rostopic.csv"
    path.write_text("\n".join(rows) + "\n")
    log = read_robot_log(path)
    np.testing.assert_array_equal(log.joints, q)
    np.testing.assert_allclose(log.times, [0.5, 0.6], rtol=0, atol=1e-12)


def test_continuous_joints_reported_in_0_to_2pi_come_back_in_the_model_convention(tmp_path):
    times = np.linspace(0.0, 1.0, 11)
    q = np.tile(HOME_Q, (11, 1))
    q[:, 0] = HOME_Q[0] + np.linspace(1.0, 2.0, 11)          # 5.8 .. 6.8 rad: crosses 2 pi
    reported = q.copy()
    reported[:, 0] = np.mod(q[:, 0], 2 * math.pi)
    log = read_robot_log(_write_csv(tmp_path / "wrap.csv", times, reported))
    np.testing.assert_allclose(log.joints, q, rtol=0, atol=1e-12)


def test_human_clock_needs_one_recording(human, original):
    clock = human_clock(human)
    assert clock.time_scale == 1.0 and clock.source == "segments"
    assert clock.starts[original[1].action_id] == pytest.approx(1.0 + original[0].duration + GAP)
    two = original.replace_actions(list(original), imports=[
        {"files": ["a.bvh"], "segments": [{"action_id": 0, "start": 0.0}]},
        {"files": ["b.bvh"], "segments": [{"action_id": 1, "start": 0.0},
                                          {"action_id": 2, "start": 9.0}]}])
    with pytest.raises(InputError, match=r"holds actions of 2 recordings \(a.bvh, b.bvh\)"):
        human_clock(two)
    with pytest.raises(InputError, match="field 'segments' is missing"):
        human_clock(original)
    scaled = human.replace_actions(list(human), time_scale=2.0)
    action = scaled[0]
    np.testing.assert_allclose(human_clock(scaled).frame_times(action),
                               1.0 + action.times / 2.0)


def test_offset_and_human_arguments_are_checked(tmp_path, human, robot_motion, capsys):
    grid, joints = robot_motion
    log = _write_csv(tmp_path / "log.csv", grid, joints)
    for value in ("soon", "nan", "inf"):
        status, _ = _pair(tmp_path, human, log, "--offset", value)
        err = capsys.readouterr().err
        assert status == 2 and f"--offset: value '{value}' is not 'auto'" in err
    status = main(["demos", "pair", str(log), str(log), "--out", str(tmp_path / "o.npz")])
    assert status == 2 and "is not a demonstrations file (.npz)" in capsys.readouterr().err
    status, _ = _pair(tmp_path, human, log, "--topic", "/joint_states")
    assert status == 2 and "--topic: a CSV robot log" in capsys.readouterr().err


def test_a_bvh_recording_pairs_on_its_own_clock_and_slow_down(tmp_path, session_bvh_path,
                                                              capsys):
    """HUMAN as a .bvh (imported with the defaults) or as the .npz that import wrote: the same
    pairing, frame t of an action at ``start + t / time_scale`` on the recording clock."""
    from imfo_runtime.demos.bvh import read_bvh
    from imfo_runtime.demos.import_recording import import_recording

    imported = import_recording(read_bvh(session_bvh_path)).demos
    scale = imported.meta["time_scale"]
    assert scale > 1.2                          # the slow-down is really exercised
    starts = {s["action_id"]: s["start"] for s in imported.meta["segments"] if "action_id" in s}
    grid, joints = _joint_log(list(imported), starts, time_scale=scale)
    log = _write_csv(tmp_path / "robot.csv", grid - 0.7, joints)   # robot clock behind
    results = []
    for human in (session_bvh_path, save_demos(imported, tmp_path / "imported.npz")):
        out = tmp_path / f"paired_{human.suffix[1:]}.npz"
        status = main(["demos", "pair", str(human), str(log), "--out", str(out)])
        assert status == 0, capsys.readouterr().err
        results.append(load_demos(out))
    for paired in results:
        assert abs(paired.meta["robot_log"]["offset_s"] + 0.7) < OFFSET_TOL
        assert paired.meta["robot_log"]["time_scale"] == scale
        assert _check_recovered(paired, imported) < ROW_TOL + OFFSET_TOL * 1.0
        assert paired.meta["retargeted"] == []
    capsys.readouterr()


def test_a_one_file_cli_import_keeps_its_clock_under_imports(original, starts):
    meta = {"files": ["take.bvh"], "time_scale": 2.5,
            "segments": [{"action_id": k, "start": v} for k, v in starts.items()]}
    demos = original.replace_actions(list(original), imports=[meta])
    clock = human_clock(demos)
    assert clock.source == "imports" and clock.time_scale == 2.5
    assert dict(clock.starts) == starts


@pytest.mark.slow
def test_paired_demos_train_and_evaluate_by_folds_as_recorded_rows(tmp_path, human, original,
                                                                   robot_motion, capsys):
    """What the pairing is for: `imfo evaluate --demos P --folds K` scores against the recorded
    robot rows (about a minute: three small trainings)."""
    grid, joints = robot_motion
    log = _write_csv(tmp_path / "log.csv", grid + OFFSET, joints)
    status, out = _pair(tmp_path, human, log)
    assert status == 0, capsys.readouterr().err
    capsys.readouterr()
    status = main(["evaluate", "--demos", str(out), "--folds", "3", "--steps", "20",
                   "--methods", "correspond", "--json"])
    assert status == 0, capsys.readouterr().err
    report = json.loads(capsys.readouterr().out)
    assert report["folds"]["demos"] == str(out)
    assert {row.get("truth") for row in report["generalisation"]} == {"recorded"}


def test_offset_correlation_is_one_at_the_true_offset_with_actions_of_any_length():
    from imfo_runtime.demos.pairing import offset_correlation

    log_times = np.arange(0.0, 20.0, 0.01)
    # a grip path whose speed varies: x = t - sin(t) (speed 1 - cos t, from 0 to 2)
    grip = np.column_stack([log_times - np.sin(log_times), np.zeros_like(log_times),
                            np.zeros_like(log_times)])
    frames = [np.linspace(2.0, 5.0, 31), np.linspace(9.0, 11.0, 17)]    # 31 and 17 frames
    true = 1.5
    wrist = [np.column_stack([t + true - np.sin(t + true), np.zeros_like(t), np.zeros_like(t)])
             for t in frames]
    speed = np.concatenate([np.linalg.norm(np.gradient(w, t, axis=0), axis=1)
                            for w, t in zip(wrist, frames, strict=True)])
    scores = offset_correlation(np.array([0.0, 1.0, true, 2.0]), frames, speed, log_times, grip)
    assert scores[2] == pytest.approx(1.0, abs=1e-6)
    assert np.all(scores[[0, 1, 3]] < scores[2] - 1e-3)


def test_unreadable_or_wrong_bags_are_one_line_errors(tmp_path, human, capsys):
    from imfo_runtime.runtime.messages import Decision

    bag = tmp_path / "decisions"
    with Ros2BagSink(bag) as sink:
        sink.write("imfo/jaco1/planner/decision", encode(Decision(
            robot_id="jaco1", node="planner", seq=0, sim_time=0.0, wall_time=1.0,
            request_id="r", task_id=None, action_index=0, kind="reach", target="cup_1",
            deadline=30.0, elapsed=0.0, speed="normal", duration=9.0)), 1)
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file")
    (tmp_path / "folder").mkdir()
    cases = [
        ((bag,), "no sensor_msgs/msg/JointState topic (topics: /imfo/jaco1/planner/decision "
                 "(std_msgs/msg/String))"),
        ((bag, "--topic", "/nope"), "--topic: value '/nope' is not a topic of"),
        ((bag, "--topic", "/imfo/jaco1/planner/decision"),
         "is std_msgs/msg/String, not sensor_msgs/msg/JointState"),
        ((tmp_path / "junk.mcap",), "not a readable ROS bag"),
        ((tmp_path / "folder",), "a folder without metadata.yaml is not a rosbag2 directory"),
        ((tmp_path / "missing.csv",), "does not exist"),
    ]
    for (log, *extra), message in cases:
        status, out = _pair(tmp_path, human, log, *extra)
        err = capsys.readouterr().err
        assert status == 2 and not out.exists() and err.count("\n") == 1, err
        assert message in err
