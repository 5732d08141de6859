"""Replay viewer: frames drive Meshcat and the latent plot; play/scrub/speed; live states."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from imfo_runtime.robot import HOME_Q, jaco_indices
from workbench.replay import ReplayViewer

T = 40


def _trajectory():
    times = np.linspace(0.0, 8.0, T)
    s = np.linspace(0.0, 1.0, T)[:, None]
    joints = HOME_Q[None, :] + 0.3 * np.sin(np.pi * s) * np.array([1, -0.5, 0.4, 0.2, 0.3, 0.1])
    hls = np.column_stack([np.cos(3 * s[:, 0]), np.sin(3 * s[:, 0])])
    rls = 2.0 * hls[:, ::-1]
    return times, joints, hls, rls


@pytest.fixture
def viewer(jaco_scene_model, recording_visualizer):
    times, joints, hls, rls = _trajectory()
    return ReplayViewer(times=times, joints=joints, hls=hls, rls=rls, model=jaco_scene_model,
                        visualizer=recording_visualizer, title="test")


def _sent_pose(visualizer, body):
    poses = [p for path, p in visualizer.calls("set_transform") if path.endswith(f"/{body}")]
    return poses[-1]


def test_scrubbing_moves_the_arm_to_that_frames_joints(viewer, recording_visualizer,
                                                       jaco_scene_model):
    recording_visualizer.log.clear()
    viewer.frame.value = 25
    data = mujoco.MjData(jaco_scene_model)
    data.qpos[:] = jaco_scene_model.qpos0
    data.qpos[jaco_indices(jaco_scene_model).arm_qpos] = viewer.joints[25]
    mujoco.mj_kinematics(jaco_scene_model, data)
    hand = jaco_scene_model.body("hand/hand").id
    np.testing.assert_allclose(_sent_pose(recording_visualizer, "hand.hand")[:3, 3],
                               data.xpos[hand], atol=1e-9)
    assert "t = 5.13 s / 8.00 s" in viewer.time_label.value
    assert viewer.plotted_frame == 25


def test_play_value_is_linked_to_the_frame_slider_and_plot_marker(viewer):
    before = viewer.plot.value
    viewer.play.value = 10
    assert viewer.frame.value == 10
    assert viewer.plot.value != before and viewer.plotted_frame == 10
    viewer.frame.value = 12
    assert viewer.play.value == 12
    latent_marker = viewer._markers[0][1]
    np.testing.assert_allclose(latent_marker.get_xydata()[0], viewer.hls[12])


def test_while_playing_the_plot_is_throttled_then_refreshed_on_pause(viewer):
    viewer.play.playing = True
    renders = viewer.plot_renders
    for index in range(1, 20):
        viewer.play.value = index
    assert viewer.plot_renders - renders <= 2  # 19 frames in far less than the plot period
    assert viewer.frame.value == 19
    viewer.play.playing = False
    assert viewer.plotted_frame == 19


def test_playback_speed_sets_play_interval_and_frame_skip(viewer):
    frame_ms = 1000.0 * 8.0 / (T - 1)  # 205 ms of trajectory per frame
    assert viewer.play.step == 1 and viewer.play.interval == round(frame_ms)
    viewer.speed.value = 4.0
    assert viewer.play.step == 1 and viewer.play.interval == round(frame_ms / 4)
    viewer.load(times=np.linspace(0, 1, 101), joints=np.tile(HOME_Q, (101, 1)))
    viewer.speed.value = 2.0  # 5 ms a frame: skip frames to stay above 40 ms
    assert viewer.play.step == 8 and viewer.play.interval == 40
    assert viewer.frame.max == viewer.play.max == 100


def test_without_latents_the_joint_angles_are_plotted_with_a_time_cursor(jaco_scene_model,
                                                                         recording_visualizer):
    times, joints, _, _ = _trajectory()
    viewer = ReplayViewer(times=times, joints=joints, model=jaco_scene_model,
                          visualizer=recording_visualizer)
    viewer.frame.value = 39
    kind, cursor, _ = viewer._markers[0]
    assert kind == "time" and cursor.get_xdata()[0] == pytest.approx(8.0)


def test_bad_trajectories_are_refused_with_the_field_named(viewer):
    with pytest.raises(ValueError, match=r"joints: shape \(5, 5\) is not \(5, 6\)"):
        viewer.load(times=np.arange(5.0), joints=np.zeros((5, 5)))
    with pytest.raises(ValueError, match="times: not strictly increasing"):
        viewer.load(times=np.array([0.0, 1.0, 1.0]), joints=np.zeros((3, 6)))
    with pytest.raises(ValueError, match=r"hls: shape \(3, 3\) is not \(5, 2\)"):
        viewer.load(times=np.arange(5.0), joints=np.zeros((5, 6)), hls=np.zeros((3, 3)))


class _FakeState:
    def __init__(self, q, sim_time):
        self.q = tuple(q)
        self.fingers = (0.5, 0.5, 0.5)
        self.sim_time = sim_time


class _FakeStream:
    def __init__(self):
        self.callback = None
        self.closed = False

    def subscribe(self, callback):
        self.callback = callback
        return self

    def close(self):
        self.closed = True


def test_live_mode_draws_incoming_states_and_stops_on_replay(viewer, recording_visualizer,
                                                             jaco_scene_model, monkeypatch):
    stream = _FakeStream()
    viewer.follow(stream.subscribe)
    assert viewer.mode.value == "live"
    q = HOME_Q + 0.2
    monkeypatch.setattr("workbench.replay._LIVE_PERIOD_S", 0.0)
    recording_visualizer.log.clear()
    stream.callback(_FakeState(q, 1.25))
    data = mujoco.MjData(jaco_scene_model)
    data.qpos[:] = jaco_scene_model.qpos0
    data.qpos[jaco_indices(jaco_scene_model).arm_qpos] = q
    data.qpos[jaco_indices(jaco_scene_model).finger_qpos] = 0.5
    mujoco.mj_kinematics(jaco_scene_model, data)
    tip = jaco_scene_model.body("hand/b_finger_tip_1").id
    np.testing.assert_allclose(_sent_pose(recording_visualizer, "hand.b_finger_tip_1")[:3, 3],
                               data.xpos[tip], atol=1e-9)
    assert "sim t = 1.25 s" in viewer.time_label.value
    # In live mode scrubbing does not fight the stream.
    recording_visualizer.log.clear()
    viewer.frame.value = 5
    assert recording_visualizer.calls("set_transform") == []
    viewer.mode.value = "replay"
    assert stream.closed and viewer.plotted_frame == 5


def test_a_malformed_live_state_is_a_message_not_a_traceback(viewer):
    viewer.show_state(np.zeros(4))
    assert viewer.message.level == "warning" and "not 6 finite angles" in viewer.message.text


def test_live_mode_without_a_stream_explains_itself(viewer):
    viewer.mode.value = "live"
    assert "no state stream" in viewer.message.text


def test_a_viewer_owns_its_meshcat_server_and_close_stops_it(jaco_scene_model):
    times, joints, _, _ = _trajectory()
    viewer = ReplayViewer(times=times, joints=joints, model=jaco_scene_model)
    server = viewer.scene.visualizer.window.server_proc
    try:
        assert server.poll() is None
        assert 'src="http://127.0.0.1:' in viewer.view.value
    finally:
        viewer.close()
    assert server.poll() is not None


async def test_live_mode_follows_a_running_runtimes_jaco_state(runtime_at, jaco_scene_model,
                                                               recording_visualizer, monkeypatch):
    import asyncio

    monkeypatch.setattr("workbench.replay._LIVE_PERIOD_S", 0.0)
    endpoint = await runtime_at(nodes=("robot",))
    times, joints, _, _ = _trajectory()
    viewer = ReplayViewer(times=times, joints=joints, model=jaco_scene_model,
                          visualizer=recording_visualizer)
    await asyncio.to_thread(viewer.follow_runtime, connect=endpoint)
    try:
        for _ in range(100):
            if viewer.live_states >= 5:
                break
            await asyncio.sleep(0.05)
        assert viewer.live_states >= 5, viewer.message.text
        assert viewer.mode.value == "live" and "states" in viewer.time_label.value
        # The runtime holds the arm at home: the drawn hand is where HOME_Q puts it.
        data = mujoco.MjData(jaco_scene_model)
        data.qpos[:] = jaco_scene_model.qpos0
        data.qpos[jaco_indices(jaco_scene_model).arm_qpos] = HOME_Q
        mujoco.mj_kinematics(jaco_scene_model, data)
        hand = jaco_scene_model.body("hand/hand").id
        np.testing.assert_allclose(_sent_pose(recording_visualizer, "hand.hand")[:3, 3],
                                   data.xpos[hand], atol=0.02)
    finally:
        viewer.mode.value = "replay"  # closes the subscription
    assert viewer._live is None
