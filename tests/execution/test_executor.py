"""Time-informed execution: fitting, duration policy, servo equivalence, whole tasks in MuJoCo."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
from _fixtures_execution import reference_sequence
from hypothesis import given, settings
from hypothesis import strategies as st

from imfo_runtime.errors import InputError
from imfo_runtime.execution import (
    ActionDisturbance,
    Deadline,
    ExecutorConfig,
    commanded_duration,
    execute_task,
    matching_speed,
    object_task,
    task_events,
)
from imfo_runtime.execution.retarget import (
    blend_endpoints,
    blend_hand_path,
    dynamic_ratio,
    scale_to_duration,
    wrap_offset,
)
from imfo_runtime.execution.sim import passthrough_commands
from imfo_runtime.formulas import minimum_jerk_phase
from imfo_runtime.timing import Trapezoid, plan_next_action

CONTINUOUS = np.array([True, False, False, True, True, True])


# -- fitting the reproduction to the scene (pure) ------------------------------------------------
def test_blend_endpoints_hits_both_ends_and_keeps_the_middle_shape():
    times = np.linspace(0.0, 10.0, 50)
    q_ref = np.outer(np.sin(np.linspace(0, np.pi, 50)), np.ones(6)) + 3.0
    start, goal = q_ref[0] + 0.1, q_ref[-1] - 0.2
    fitted = blend_endpoints(times, q_ref, q_start=start, q_goal=goal, continuous=CONTINUOUS)
    np.testing.assert_allclose(fitted[0], start, atol=1e-12)
    np.testing.assert_allclose(fitted[-1], goal, atol=1e-12)
    # the offset varies smoothly between +0.1 and -0.2: the learned bump is kept
    offset = fitted - q_ref
    assert np.all(offset <= 0.1 + 1e-12) and np.all(offset >= -0.2 - 1e-12)
    assert np.all(np.diff(offset[:, 0]) <= 1e-12)


def test_blend_takes_the_short_way_round_on_continuous_joints():
    times = np.linspace(0.0, 1.0, 10)
    q_ref = np.zeros((10, 6)) + 1.0
    goal = q_ref[-1].copy()
    goal[0] += 2 * np.pi - 0.1  # the same angle as 1.0 - 0.1 on a continuous joint
    goal[1] += 0.5
    fitted = blend_endpoints(times, q_ref, q_start=q_ref[0], q_goal=goal, continuous=CONTINUOUS)
    assert fitted[-1, 0] == pytest.approx(0.9)
    assert fitted[-1, 1] == pytest.approx(1.5)
    wrapped = wrap_offset(np.full(6, 3 * np.pi - 0.5), continuous=CONTINUOUS)
    assert wrapped[0] == pytest.approx(np.pi - 0.5)
    assert wrapped[1] == pytest.approx(3 * np.pi - 0.5)  # limited joint: untouched


def test_blend_rejects_mismatched_shapes():
    with pytest.raises(InputError, match=r"q_ref shape \(5, 6\) does not match times \(4,\)"):
        blend_endpoints(np.arange(4.0), np.zeros((5, 6)), q_start=np.zeros(6), q_goal=None,
                        continuous=CONTINUOUS)


def test_blend_hand_path_ends_on_start_and_goal_poses():
    from scipy.spatial.transform import Rotation

    times = np.linspace(0, 5, 40)
    pos = np.column_stack([np.linspace(0, 0.3, 40), np.zeros(40), 0.2 + 0.1 * np.sin(np.linspace(0, np.pi, 40))])
    rot = np.broadcast_to(np.eye(3), (40, 3, 3))
    start_rot = Rotation.from_euler("z", 0.3).as_matrix()
    goal_rot = Rotation.from_euler("x", -0.4).as_matrix()
    out_pos, out_rot = blend_hand_path(times, pos, rot, start=(np.array([0.0, 0.05, 0.25]), start_rot),
                                       goal=(np.array([0.32, -0.02, 0.18]), goal_rot))
    np.testing.assert_allclose(out_pos[0], [0.0, 0.05, 0.25], atol=1e-12)
    np.testing.assert_allclose(out_pos[-1], [0.32, -0.02, 0.18], atol=1e-12)
    np.testing.assert_allclose(out_rot[0], start_rot, atol=1e-9)
    np.testing.assert_allclose(out_rot[-1], goal_rot, atol=1e-9)
    # the learned arc (10 cm up in the middle) survives the offsets
    assert out_pos[20, 2] > max(out_pos[0, 2], out_pos[-1, 2]) + 0.05


@settings(max_examples=30, deadline=None)
@given(st.floats(1.2, 5.0))
def test_dynamic_ratio_falls_with_slower_timing(factor):
    times = np.linspace(0.0, 2.0, 60)
    q = np.outer(minimum_jerk_phase(times / 2.0), np.full(6, 1.2))
    limits = dict(speed_limit=np.full(6, 0.6), accel_limit=np.full(6, 2.0))
    fast = dynamic_ratio(times, q, **limits)
    slow = dynamic_ratio(times * factor, q, **limits)
    # speeds scale with 1/k, accelerations with 1/k^2 -> the ratio by at least 1/k
    assert slow == pytest.approx(fast / factor, rel=1e-9)


def test_scale_to_duration_keeps_relative_timing():
    times = np.array([2.0, 2.5, 4.0, 6.0])
    np.testing.assert_allclose(scale_to_duration(times, 8.0), [0.0, 1.0, 4.0, 8.0])
    with pytest.raises(InputError, match="duration -1.0 s is not > 0"):
        scale_to_duration(times, -1.0)


# -- from decision to duration --------------------------------------------------------------------
REACH = {"low": Trapezoid(14, 15, 17, 18), "normal": Trapezoid(8, 9, 11, 12),
         "high": Trapezoid(4, 4.5, 5.5, 6)}


def test_fill_policy_gives_the_last_action_exactly_the_time_left():
    decision = plan_next_action(remaining=[REACH], deadline=40.0, elapsed=30.0)
    assert commanded_duration(decision, REACH, policy="fill") == pytest.approx(10.0)
    # the planner's own rule lands on a typical duration of the class instead
    assert commanded_duration(decision, REACH, policy="planner") == pytest.approx(decision.duration)


def test_fill_policy_stretches_with_slack_and_squeezes_when_late():
    remaining = [REACH] * 3
    slack = plan_next_action(remaining=remaining, deadline=40.0, elapsed=0.0)
    late = plan_next_action(remaining=remaining, deadline=20.0, elapsed=0.0)
    # 40 s for three actions: the normal plan (~30 s) is scaled up to meet the deadline
    assert commanded_duration(slack, REACH) > slack.duration
    assert commanded_duration(slack, REACH) == pytest.approx(40.0 / 3.0, rel=0.02)
    # 20 s: the fastest class (~15 s) is not scaled below the learned range, but above it
    assert 4.0 <= commanded_duration(late, REACH) <= 18.0


def test_infeasible_decision_keeps_the_fastest_duration():
    decision = plan_next_action(remaining=[REACH] * 3, deadline=5.0, elapsed=0.0)
    assert decision.feasible is False
    assert commanded_duration(decision, REACH) == pytest.approx(decision.duration)
    assert commanded_duration(decision, REACH) == pytest.approx(4.0)


def test_unknown_policy_is_refused():
    decision = plan_next_action(remaining=[REACH], deadline=40.0, elapsed=30.0)
    with pytest.raises(InputError, match="duration policy 'fastest' is not one of fill, planner"):
        commanded_duration(decision, REACH, policy="fastest")


def test_matching_speed_by_membership_then_gmir():
    assert matching_speed(10.0, REACH) == "normal"
    assert matching_speed(7.0, REACH) == "high"  # between classes: nearest GMIR (5 vs 10)
    assert matching_speed(16.5, REACH) == "low"


def test_deadline_handle_moves_and_refuses_bad_values():
    deadline = Deadline(120.0)
    deadline.set(100.0)
    assert deadline.value == 100.0
    with pytest.raises(InputError, match=r"deadline -3 s is not a finite positive number"):
        deadline.set(-3)
    with pytest.raises(InputError, match=r"deadline nan s"):
        Deadline(float("nan"))


# -- the servo, in bulk ---------------------------------------------------------------------------
def test_passthrough_commands_give_the_servos_actuator_inputs(tray_sim):
    """Bulk commands must drive MuJoCo exactly as the robot area's per-step servo does."""
    from imfo_runtime.robot import JacoServo

    dt = tray_sim.dt
    q_ref = reference_sequence(300, dt=dt)
    q_ref[200:, 2] += 0.02  # a jump: the servo takes over from here on
    qd = np.gradient(q_ref, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    start = tray_sim.data.qpos.copy()

    # per-step servo
    tray_sim.data.qpos[:] = start
    mujoco.mj_forward(tray_sim.model, tray_sim.data)
    servo = JacoServo(tray_sim.model, tray_sim.data)
    ctrl_servo = []
    for k in range(len(q_ref)):
        servo.apply(q_ref[k], qd[k], qdd[k], fingers=0.5)
        ctrl_servo.append(tray_sim.data.ctrl.copy())
        mujoco.mj_step(tray_sim.model, tray_sim.data)
    end_servo = tray_sim.data.qpos.copy()

    # bulk commands (same start)
    mujoco.mj_resetData(tray_sim.model, tray_sim.data)
    tray_sim.data.qpos[:] = start
    mujoco.mj_forward(tray_sim.model, tray_sim.data)
    tray_sim.servo = JacoServo(tray_sim.model, tray_sim.data)
    planned = tray_sim.plan_steps(q_ref, qd, qdd)
    assert planned.count == 200
    ctrl_bulk = []
    for k in range(len(q_ref)):
        if k < planned.count:
            tray_sim.step_planned(planned, k, fingers=0.5)
            ctrl_bulk.append(tray_sim.data.ctrl.copy())
        else:
            # the first step that breaks a limit goes to the servo itself
            tray_sim.servo.apply(q_ref[k], qd[k], qdd[k], fingers=0.5)
            ctrl_bulk.append(tray_sim.data.ctrl.copy())
            mujoco.mj_step(tray_sim.model, tray_sim.data)
    # equal up to float rounding (the servo adds v * dt back onto the previous command)
    np.testing.assert_allclose(np.array(ctrl_bulk), np.array(ctrl_servo), rtol=0, atol=1e-9)
    arm = tray_sim.indices.arm_qpos
    np.testing.assert_allclose(tray_sim.data.qpos[arm], end_servo[arm], rtol=0, atol=1e-7)


def test_passthrough_stops_at_the_first_step_over_a_limit():
    from imfo_runtime.robot import ARM_SPEED_LIMIT

    dt = 0.002
    velocity = 0.5 * ARM_SPEED_LIMIT
    q_ref = 3.0 + np.arange(1, 50)[:, None] * dt * velocity[None, :]
    q_ref[29:, 0] += 0.05  # a jump: far over the speed limit
    zeros = np.zeros((49, 6))
    planned = passthrough_commands(np.full(6, 3.0), velocity, q_ref, zeros, zeros, dt=dt)
    assert planned.count == 29
    np.testing.assert_allclose(planned.step_velocity, np.broadcast_to(velocity, (29, 6)))
    # from rest, the same ramp breaks the acceleration limit at once
    assert passthrough_commands(np.full(6, 3.0), np.zeros(6), q_ref, zeros, zeros, dt=dt).count == 0


# -- whole tasks on the simulated JACO --------------------------------------------------------------
def _run(task, sim, reproducer, table, deadline, **kwargs):
    events = []
    result = execute_task(task, reproducer=reproducer, durations=table, sim=sim,
                          deadline=deadline, emit=events.append, **kwargs)
    return result, events


def test_object_task_meets_its_deadline_and_places_the_cup(tray_sim, scaled_reproducer,
                                                           duration_table):
    result, events = _run(object_task("cup_1"), tray_sim, scaled_reproducer, duration_table, 27.0)
    assert result.success, result.failure
    assert result.actual_time == pytest.approx(27.0, rel=0.01)
    assert result.placement_errors["cup_1"] < 0.02
    kinds = [e.kind for e in events if e.kind != "jaco_state"]
    assert kinds[:4] == ["decision", "latent", "action_start", "action_end"]
    assert kinds[-1] == "task_done" and "grasp" in kinds
    grasp = next(e for e in events if e.kind == "grasp")
    assert grasp.success and grasp.fingers_in_contact >= 2 and grasp.lifted_by >= 0.02
    states = [e for e in events if e.kind == "jaco_state"]
    assert len(states) >= 0.9 * 27.0 / ExecutorConfig().state_period
    # every event is plain data
    json.dumps([e.to_dict() for e in events])
    # the last action was asked for exactly the time left
    last = [e for e in events if e.kind == "decision"][-1]
    assert last.decision["commanded_duration"] == pytest.approx(27.0 - last.elapsed)


def test_delay_is_compensated_by_faster_later_actions(generated_demos, duration_table):
    from _fixtures_execution import ScaledDemoReproducer

    from imfo_runtime.execution import TraySim

    task = object_task("cup_2")
    plain, _ = _run(task, TraySim(), ScaledDemoReproducer(generated_demos), duration_table, 40.0)
    late = ActionDisturbance(delay_before=6.0)  # the cup is handed late, before the grasp
    delayed, events = _run(task, TraySim(), ScaledDemoReproducer(generated_demos), duration_table,
                           40.0, disturbances=(ActionDisturbance(), late))
    assert plain.success and delayed.success
    assert any(e.kind == "disturbance" and e.disturbance == "object_handed_late" for e in events)
    # the grasp and the place were asked faster after the delay ...
    for index in (1, 2):
        assert delayed.actions[index].requested_duration < plain.actions[index].requested_duration - 2.0
    # ... so the task still ends on time
    assert delayed.actual_time == pytest.approx(40.0, rel=0.02)
    assert delayed.actions[1].delay_before == 6.0


def test_impossible_deadline_is_flagged_not_raised(tray_sim, scaled_reproducer, duration_table):
    result, events = _run(object_task("cup_1"), tray_sim, scaled_reproducer, duration_table, 6.0)
    decisions = [e.decision for e in events if e.kind == "decision"]
    assert decisions and not any(d["feasible"] for d in decisions)
    assert result.feasible is False
    assert result.lateness > 5.0
    done = events[-1]
    assert done.kind == "task_done" and done.feasible is False


def test_deadline_moved_before_an_action_retimes_it_and_the_next_decision_uses_it(
        tray_sim, scaled_reproducer, duration_table):
    deadline = Deadline(40.0)
    seen = []
    for event in task_events(object_task("cup_1"), reproducer=scaled_reproducer,
                             durations=duration_table, sim=tray_sim, deadline=deadline):
        if event.kind == "decision":
            seen.append((event.step, event.deadline, bool(event.decision.get("replan"))))
            if event.step == 1 and not event.decision.get("replan"):
                deadline.set(30.0)  # the grasp is planned, not yet moving
    # the grasp's decision is re-made at once (not only the place's) ...
    assert seen == [(0, 40.0, False), (1, 40.0, False), (1, 30.0, True), (2, 30.0, False)]


def test_with_retiming_off_a_moved_deadline_waits_for_the_next_action(tray_sim,
                                                                      scaled_reproducer,
                                                                      duration_table):
    deadline = Deadline(40.0)
    seen = []
    for event in task_events(object_task("cup_1"), reproducer=scaled_reproducer,
                             durations=duration_table, sim=tray_sim, deadline=deadline,
                             config=ExecutorConfig(retime="off")):
        assert event.kind != "retimed"
        if event.kind == "decision":
            seen.append(event.deadline)
            if event.step == 1:
                deadline.set(30.0)
    assert seen == [40.0, 40.0, 30.0]


class _CountingSim:
    """A TraySim that logs when the servo had to rate-limit a command (the reference broke a
    speed or acceleration limit)."""

    def __new__(cls):
        from imfo_runtime.execution import TraySim

        class Counting(TraySim):
            def step(self, *args, **kwargs):
                command = super().step(*args, **kwargs)
                if np.any(command.rate_limited):
                    self.limited_at.append(self.time)
                return command

        Counting.limited_at = []
        return Counting()


def _moved_at(deadline, events, *, after: float, to, speed=None, force=None):
    """A pacer moving the deadline (and/or forcing a speed) ``after`` s into the first action."""
    def pacer(now):
        started = [e for e in events if e.kind == "action_start"]
        if started and now - started[0].t >= after and not pacer.done:
            pacer.done = True
            if to is not None:
                deadline.set(to(now))
            if force is not None:
                speed.set(force)
    pacer.done = False
    return pacer


@pytest.mark.parametrize("mode", ["latent", "stretch"])
def test_deadline_moved_mid_action_changes_that_actions_real_duration(scaled_reproducer,
                                                                      duration_table, mode):
    from imfo_runtime.execution import TraySim

    task = object_task("cup_1")
    plain = execute_task(task, reproducer=scaled_reproducer, durations=duration_table,
                         sim=TraySim(), deadline=27.0)
    sim, deadline, events = _CountingSim(), Deadline(27.0), []
    start = sim.time
    result = execute_task(task, reproducer=scaled_reproducer, durations=duration_table, sim=sim,
                          deadline=deadline, emit=events.append,
                          config=ExecutorConfig(retime=mode),
                          pacer=_moved_at(deadline, events, after=3.0, to=lambda _now: 22.0))
    assert result.success, result.failure
    retimed = [e for e in events if e.kind == "retimed"]
    assert len(retimed) == 1
    event = retimed[0]
    assert event.step == 0 and event.feasible and event.fastest_feasible_s is None
    assert event.shape == mode and event.reason == "deadline"
    assert (event.previous_deadline, event.deadline) == (27.0, 22.0)
    reach = result.actions[0]
    # THAT action (the reach under way) ends sooner, on the re-made decision's finish ...
    assert reach.actual_duration < plain.actions[0].actual_duration - 1.0
    assert reach.retimed == 1 and plain.actions[0].retimed == 0
    action_start = next(e for e in events if e.kind == "action_start").t - start
    assert action_start + reach.actual_duration == pytest.approx(event.requested_finish, rel=0.02)
    assert reach.requested_duration == pytest.approx(event.requested_finish - action_start)
    # ... the decision was re-made for it, the junction was smooth, the limits kept ...
    assert event.report["velocity_jump"] < 0.01 * 0.628 and event.report["position_jump"] < 1e-9
    assert max(event.report["peak_speed_ratio"], event.report["peak_accel_ratio"]) <= 0.95
    reach_end = next(e for e in events if e.kind == "action_end").t
    assert not [t for t in type(sim).limited_at if event.t <= t <= reach_end]
    replans = [e for e in events if e.kind == "decision" and e.decision.get("replan")]
    assert len(replans) == 1 and replans[0].deadline == 22.0 and replans[0].step == 0
    # ... and the task meets the new deadline
    assert result.actual_time == pytest.approx(22.0, rel=0.02)


def test_two_moves_in_one_action_retime_it_twice_from_where_it_got_to(tray_sim,
                                                                      scaled_reproducer,
                                                                      duration_table):
    deadline, events = Deadline(27.0), []
    start = tray_sim.time

    def pacer(now):
        began = [e for e in events if e.kind == "action_start"]
        if began and len(began) == 1:
            into = now - began[0].t
            if into >= 2.0 and deadline.value == 27.0:
                deadline.set(21.0)
            elif into >= 4.0 and deadline.value == 21.0:
                deadline.set(25.0)

    result = execute_task(object_task("cup_1"), reproducer=scaled_reproducer,
                          durations=duration_table, sim=tray_sim, deadline=deadline,
                          emit=events.append, pacer=pacer)
    first, second = [e for e in events if e.kind == "retimed"]
    assert (first.step, second.step) == (0, 0) and first.feasible and second.feasible
    assert first.new_finish < first.old_finish and second.new_finish > first.new_finish
    assert second.old_finish == pytest.approx(first.new_finish, abs=0.01)
    assert second.report["progress"] > first.report["progress"]
    action_start = next(e for e in events if e.kind == "action_start").t - start
    reach = result.actions[0]
    assert reach.retimed == 2
    assert action_start + reach.actual_duration == pytest.approx(second.requested_finish, rel=0.02)
    assert result.success and result.actual_time == pytest.approx(25.0, rel=0.02)


def test_deadline_cut_below_the_limits_mid_action_gets_the_fastest_finish_flagged(
        tray_sim, scaled_reproducer, duration_table):
    deadline, events = Deadline(27.0), []
    start = tray_sim.time
    result = execute_task(object_task("cup_1"), reproducer=scaled_reproducer,
                          durations=duration_table, sim=tray_sim, deadline=deadline,
                          emit=events.append,
                          pacer=_moved_at(deadline, events, after=3.0, to=lambda now: now - start + 0.5))
    event = next(e for e in events if e.kind == "retimed")
    assert event.feasible is False
    assert event.fastest_feasible_s == pytest.approx(event.new_finish)
    assert event.new_finish > event.requested_finish + 1.0
    assert event.report["fastest_feasible_remaining"] == pytest.approx(event.report["remaining"])
    assert max(event.report["peak_speed_ratio"], event.report["peak_accel_ratio"]) <= 0.95
    reach = result.actions[0]
    action_start = next(e for e in events if e.kind == "action_start").t - start
    assert action_start + reach.actual_duration == pytest.approx(event.new_finish, abs=0.05)
    assert reach.feasible is False and result.feasible is False
    assert result.success


def test_speed_forced_mid_action_retimes_it(tray_sim, scaled_reproducer, duration_table):
    from imfo_runtime.execution import SpeedOverride, TraySim

    task = object_task("cup_1")
    plain = execute_task(task, reproducer=scaled_reproducer, durations=duration_table,
                         sim=TraySim(), deadline=40.0)
    deadline, speed, events = Deadline(40.0), SpeedOverride(), []
    result = execute_task(task, reproducer=scaled_reproducer, durations=duration_table,
                          sim=tray_sim, deadline=deadline, emit=events.append, speed=speed,
                          pacer=_moved_at(deadline, events, after=2.0, to=None, speed=speed,
                                          force="high"))
    event = next(e for e in events if e.kind == "retimed")
    assert event.reason == "speed" and event.speed == "high" and event.step == 0
    assert event.new_finish < event.old_finish - 1.0
    assert result.actions[0].actual_duration < plain.actions[0].actual_duration - 1.0
    # the class holds for the later actions too
    later = [e.decision for e in events if e.kind == "decision" and e.step > 0]
    assert later and all(d["forced_speed"] == "high" for d in later)
    assert all(a.speed == "high" for a in result.actions)


@pytest.mark.parametrize("step, after", [(1, 1.0), (2, 2.0)])
def test_a_grasp_or_a_place_retimed_mid_motion_still_holds_and_sets_down_the_cup(
        tray_sim, scaled_reproducer, duration_table, step, after):
    deadline, events = Deadline(30.0), []
    start = tray_sim.time

    def pacer(now):
        began = [e for e in events if e.kind == "action_start" and e.step == step]
        if began and now - began[0].t >= after and deadline.value == 30.0:
            deadline.set(now - start + 0.8 * (30.0 - (now - start)))

    result = execute_task(object_task("cup_1"), reproducer=scaled_reproducer,
                          durations=duration_table, sim=tray_sim, deadline=deadline,
                          emit=events.append, pacer=pacer)
    retimed = [e for e in events if e.kind == "retimed"]
    assert [e.step for e in retimed] == [step]
    assert result.success, result.failure
    assert result.placement_errors["cup_1"] < 0.02
    assert result.actual_time == pytest.approx(deadline.value, rel=0.03)


def test_a_grasp_cut_too_late_waits_to_close_its_fingers_round_the_handle_and_holds(
        tray_sim, scaled_reproducer, duration_table):
    # Half-way through the grasp the deadline drops so far that the rest would have to last
    # less than the fingers take to close: they must not close before the hand is there.
    deadline, events = Deadline(30.0), []
    start = tray_sim.time

    def pacer(now):
        began = [e for e in events if e.kind == "action_start" and e.step == 1]
        if began and now - began[0].t >= 0.5 * began[0].commanded_duration \
                and deadline.value == 30.0:
            deadline.set(now - start + 0.4)

    result = execute_task(object_task("cup_1"), reproducer=scaled_reproducer,
                          durations=duration_table, sim=tray_sim, deadline=deadline,
                          emit=events.append, pacer=pacer)
    event = next(e for e in events if e.kind == "retimed")
    assert event.step == 1 and event.feasible is False
    assert event.fastest_feasible_s == pytest.approx(event.new_finish)
    # faster than the old plan, slower than asked
    assert event.requested_finish + 0.5 < event.new_finish < event.old_finish - 0.5
    grasp = result.actions[1]
    began = next(e for e in events if e.kind == "action_start" and e.step == 1).t - start
    assert began + grasp.actual_duration == pytest.approx(event.new_finish, abs=0.05)
    assert grasp.feasible is False
    assert result.success, result.failure
    assert result.placement_errors["cup_1"] < 0.02


def test_same_seed_same_retimed_task(scaled_reproducer, duration_table):
    from imfo_runtime.execution import TraySim

    def run():
        deadline, events = Deadline(27.0), []
        execute_task(object_task("cup_1"), reproducer=scaled_reproducer,
                     durations=duration_table, sim=TraySim(), deadline=deadline,
                     emit=events.append,
                     pacer=_moved_at(deadline, events, after=3.0, to=lambda _now: 23.0))
        return [e.to_dict() for e in events]

    assert run() == run()


def test_retime_settings_and_speed_override_refuse_bad_values():
    from imfo_runtime.execution import SpeedOverride

    with pytest.raises(InputError, match="retime 'smooth' is not one of latent, stretch, off"):
        ExecutorConfig(retime="smooth")
    with pytest.raises(InputError, match=r"retime_check_period 0.0 s is not > 0"):
        ExecutorConfig(retime_check_period=0.0)
    with pytest.raises(InputError, match="speed 'fast' is not one of low, normal, high or None"):
        SpeedOverride("fast")
    override = SpeedOverride()
    with pytest.raises(InputError, match=r"speed_scale 1.5 is not in \(0, 1\]"):
        override.set("high", speed_scale=1.5)
    override.set("low", speed_scale=0.5)
    assert (override.speed, override.speed_scale) == ("low", 0.5)


def test_grasp_of_a_bumped_object_fails_and_ends_the_task(tray_sim, scaled_reproducer,
                                                          duration_table):
    bump = ActionDisturbance(bump=(0.0, -0.09, 0.0))  # knocked away as the hand closes
    result, events = _run(object_task("cup_1"), tray_sim, scaled_reproducer, duration_table, 27.0,
                          disturbances=(ActionDisturbance(), bump))
    assert not result.success
    assert "grasp of cup_1 failed" in result.failure
    assert [a.kind for a in result.actions] == ["reach", "grasp"]
    grasp = [e for e in events if e.kind == "grasp"]
    assert len(grasp) == 1 and not grasp[0].success
    assert events[-1].kind == "task_done" and events[-1].success is False


def test_realtime_pacer_keeps_simulated_time_behind_the_wall_clock():
    import time

    from imfo_runtime.execution import RealtimePacer

    pacer = RealtimePacer(speed=20.0)
    start = time.monotonic()
    for k in range(6):
        pacer(10.0 + 0.2 * k)  # one simulated second in all
    assert time.monotonic() - start >= 1.0 / 20.0 - 1e-3


# -- shaping, smoothing, physical floors (pure) -------------------------------------------------
def test_lift_off_starts_a_carry_straight_up_and_keeps_the_end():
    from imfo_runtime.execution.retarget import lift_off

    times = np.linspace(0.0, 10.0, 101)
    t = (times / 10.0)[:, None]
    # a bad reproduction: drags sideways and dips 3 cm at the start of the place
    dragging = np.hstack([0.3 * t, 0.1 * t, 0.1 - 0.03 * np.sin(np.pi * t)])
    shaped = lift_off(times, dragging, height=0.05)
    early = times <= 1.5
    np.testing.assert_allclose(shaped[early, :2], np.broadcast_to(dragging[0, :2], (early.sum(), 2)),
                               atol=1e-12)  # straight up
    assert shaped[early, 2][-1] == pytest.approx(0.15)
    assert np.all(np.diff(shaped[early, 2]) >= 0)
    assert np.all(shaped[:, 2] >= 0.1 - 1e-12)  # never into the table
    np.testing.assert_allclose(shaped[[0, -1]], dragging[[0, -1]], atol=1e-12)
    assert np.abs(np.diff(shaped, axis=0)).max() < 0.02  # no jump anywhere


def test_smooth_joints_removes_noise_and_keeps_the_ends():
    from imfo_runtime.execution.retarget import smooth_joints

    rng = np.random.default_rng(0)
    clean = np.outer(minimum_jerk_phase(np.linspace(0, 1, 100)), np.linspace(0.5, 1.0, 6)) + 2.0
    noisy = clean + 0.01 * rng.standard_normal(clean.shape)
    noisy[0], noisy[-1] = clean[0], clean[-1]
    smooth = smooth_joints(noisy, sigma=2.0)
    np.testing.assert_allclose(smooth[[0, -1]], clean[[0, -1]], atol=1e-12)
    assert np.abs(smooth - clean).max() < 0.5 * np.abs(noisy - clean).max()
    times = np.linspace(0, 5, 100)
    limits = dict(speed_limit=np.full(6, 0.6), accel_limit=np.full(6, 2.0))
    assert dynamic_ratio(times, smooth, **limits) < 0.5 * dynamic_ratio(times, noisy, **limits)


def test_motion_floor_matches_the_minimum_jerk_bounds():
    from imfo_runtime.execution.feasibility import motion_floor, raise_to_floor

    limits = dict(speed_limit=np.full(6, 0.5), accel_limit=np.full(6, 2.0), continuous=CONTINUOUS,
                  margin=1.0)
    q0 = np.zeros(6)
    far = q0.copy()
    far[1] = 2.0  # limited joint: 1.875 * 2 / 0.5 = 7.5 s (speed) > sqrt(5.77 * 2 / 2) = 2.4 s
    assert motion_floor(q0, far, **limits) == pytest.approx(7.5)
    turn = q0.copy()
    turn[0] = 2 * np.pi - 0.2  # continuous joint: the short way is 0.2 rad
    assert motion_floor(q0, turn, **limits) == pytest.approx(max(0.75, np.sqrt(5.7735 * 0.1)))
    raised = raise_to_floor(REACH, 10.0)
    assert raised["low"] is REACH["low"]
    assert raised["high"].as_tuple() == (10.0, 10.0, 10.0, 10.0)
    assert raised["normal"].as_tuple() == (10.0, 10.0, 11.0, 12.0)


def test_duration_floors_see_a_branch_changing_reach(tray_sim, scaled_reproducer):
    from imfo_runtime.execution import duration_floors, tray_task

    floors = duration_floors(scaled_reproducer, tray_task().steps, tray_sim)
    # home -> bowl changes IK branch (joint_3 turns ~4 rad): far above the demonstrated ~5 s
    assert floors[0] > 10.0
    # grasps and places stay on their object's branch: the demonstrations' own motions
    assert all(f < 8.0 for f in floors[1:3])


def test_blend_end_stays_in_range_by_turning_the_other_way():
    times = np.linspace(0.0, 1.0, 10)
    q_ref = np.full((10, 6), 2.0)
    start = q_ref[0].copy()
    start[3] = 9.0  # a continuous joint far round from its demonstrated angle
    goal = q_ref[-1].copy()  # 2.0: the short way from 9.0 is up to 2.0 + 2 pi = 8.28 ...
    lower, upper = np.full(6, -1.0), np.full(6, 8.0)  # ... which lies outside this range
    fitted = blend_endpoints(times, q_ref, q_start=start, q_goal=goal, continuous=CONTINUOUS,
                             lower=lower, upper=upper)
    assert fitted[-1, 3] == pytest.approx(2.0)  # same pose, a full turn back, inside the range
    unbounded = blend_endpoints(times, q_ref, q_start=start, q_goal=goal, continuous=CONTINUOUS)
    assert unbounded[-1, 3] == pytest.approx(2.0 + 2 * np.pi)
