"""Replay viewer: frames drive Meshcat (arm and objects) and the latent plot; playback by the
clock with the real rate shown; labels; live states."""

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


class _Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


@pytest.fixture
def clocked(jaco_scene_model, recording_visualizer):
    clock = _Clock()
    times, joints, hls, rls = _trajectory()
    viewer = ReplayViewer(times=times, joints=joints, hls=hls, rls=rls, model=jaco_scene_model,
                          visualizer=recording_visualizer, clock=clock)
    return viewer, clock


def test_playback_follows_the_clock_and_says_the_real_rate(clocked):
    viewer, clock = clocked
    viewer.speed.value = 2.0
    viewer.start_playing(background=False)
    assert viewer.play_button.value and viewer.play_button.description == "pause"
    frame_s = 8.0 / (T - 1)
    clock.now = 0.6  # 1.2 s of trajectory at 2x
    viewer.player.tick()
    assert viewer.frame.value == int(1.2 / frame_s)
    clock.now = 1.5  # a late tick: the frames in between are dropped, time is kept
    viewer.player.tick()
    assert viewer.frame.value == int(3.0 / frame_s + 1e-9)
    real = float(viewer.rate_label.value.split("asked: ")[1].split("x real")[0])
    assert real == pytest.approx(2.0, rel=0.1)  # frames are 0.2 s apart: 1.5 s shows 2.87 s
    assert f"{viewer.player.stats.dropped} dropped" in viewer.rate_label.value
    assert viewer.player.stats.dropped == int(3.0 / frame_s + 1e-9) - 2
    clock.now = 10.0
    viewer.player.tick()
    assert viewer.frame.value == T - 1 and not viewer.play_button.value
    assert viewer.plotted_frame == T - 1


def test_dragging_the_slider_while_playing_carries_on_from_there(clocked):
    viewer, clock = clocked
    viewer.start_playing(background=False)
    viewer.frame.value = 30  # the user drags (from the kernel's main thread)
    clock.now = 0.45  # two frames (0.205 s each) later at 1x
    viewer.player.tick()
    assert viewer.frame.value == 32


def test_pause_stops_the_player_and_refreshes_the_plot(clocked):
    viewer, clock = clocked
    viewer.start_playing(background=False)
    clock.now = 1.0
    viewer.player.tick()
    viewer.play_button.value = False
    assert not viewer.player.playing and viewer.plotted_frame == viewer.frame.value


def test_the_plot_is_drawn_at_its_own_size_beside_the_view(viewer):
    import io

    from PIL import Image

    assert Image.open(io.BytesIO(viewer.plot.value)).size == (480, 300)
    assert viewer.plot_view.box.layout.height == "300px"
    row = viewer.widget.children[1]
    assert row.layout.align_items == "flex-start"  # the 420 px view does not stretch the plot
    assert viewer.view.layout.height == "420px" and "display:block" in viewer.view.value


def test_recorded_objects_move_with_their_frames_and_carry_labels(jaco_scene_model,
                                                                 recording_visualizer):
    times, joints, _, _ = _trajectory()
    track = np.zeros((T, 7))
    track[:, 0] = np.linspace(0.28, -0.30, T)  # cup 1 carried toward the tray
    track[:, 1] = -0.58
    track[:, 2] = np.linspace(0.0, 0.012, T)
    track[:, 3] = 1.0
    viewer = ReplayViewer(times=times, joints=joints, objects={"cup_1": track},
                          model=jaco_scene_model, visualizer=recording_visualizer)
    labels = [p for p, _ in recording_visualizer.calls("set_object") if p.endswith("/label")]
    assert {p.split("/")[-2] for p in labels} == {"cup_1", "cup_2", "bowl", "tray"}
    recording_visualizer.log.clear()
    viewer.frame.value = 30
    np.testing.assert_allclose(_sent_pose(recording_visualizer, "cup_1")[:3, 3], track[30, :3],
                               atol=1e-9)
    viewer.frame.value = 0
    np.testing.assert_allclose(_sent_pose(recording_visualizer, "cup_1")[:3, 3], track[0, :3],
                               atol=1e-9)


def test_bad_object_tracks_are_refused_with_the_object_named(viewer):
    times = np.arange(5.0)
    with pytest.raises(ValueError, match=r"objects\['cup_1'\]: shape \(4, 7\) is not \(5, 7\)"):
        viewer.load(times=times, joints=np.zeros((5, 6)), objects={"cup_1": np.ones((4, 7))})
    with pytest.raises(ValueError, match="objects: 'mug' is not one of bowl, cup_1, cup_2"):
        viewer.load(times=times, joints=np.zeros((5, 6)), objects={"mug": np.ones((5, 7))})
    with pytest.raises(ValueError, match="a quaternion is zero"):
        viewer.load(times=times, joints=np.zeros((5, 6)), objects={"bowl": np.zeros((5, 7))})


def test_place_objects_moves_an_untracked_object_at_once(viewer, recording_visualizer):
    recording_visualizer.log.clear()
    viewer.place_objects({"bowl": [0.1, -0.5, 0.0, 1.0, 0.0, 0.0, 0.0]})
    np.testing.assert_allclose(_sent_pose(recording_visualizer, "bowl")[:3, 3], [0.1, -0.5, 0.0])


def test_a_moved_object_stays_moved_through_a_new_trajectory(viewer, recording_visualizer):
    moved = [0.1, -0.5, 0.0, 1.0, 0.0, 0.0, 0.0]
    viewer.place_objects({"bowl": moved})
    times, joints, _hls, _rls = _trajectory()
    viewer.load(times=times, joints=joints[::-1].copy())  # no base_objects: kept as shown
    viewer.frame.value = T // 2  # and during the replay
    np.testing.assert_allclose(_sent_pose(recording_visualizer, "bowl")[:3, 3], moved[:3])
    viewer.load(times=times, joints=joints, base_objects={})  # given: the model's poses again
    home = viewer.model.qpos0[viewer.indices.object_qpos["bowl"]:][:3]
    np.testing.assert_allclose(_sent_pose(recording_visualizer, "bowl")[:3, 3], home)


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


def _page_commands(page: str) -> list[dict]:
    """The Meshcat commands a saved page replays (msgpack in base64 data: URIs)."""
    import base64
    import re

    import umsgpack

    return [umsgpack.unpackb(base64.b64decode(data)) for data in re.findall(
        r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', page)]


def test_save_replay_writes_a_self_contained_animation_with_the_objects_where_shown(
        jaco_scene_model, tmp_path):
    from workbench.replay import SAVED_REPLAY_FPS

    times, joints, hls, rls = _trajectory()
    viewer = ReplayViewer(times=times, joints=joints, model=jaco_scene_model, show_plot=False,
                          save_to=tmp_path / "out" / "replay.html")
    try:
        moved = [0.1, -0.5, 0.0, 1.0, 0.0, 0.0, 0.0]
        viewer.place_objects({"bowl": moved})
        assert viewer.save_replay(tmp_path / "replay.txt") is None
        assert "is not an .html file name" in viewer.message.text
        viewer.save_button.click()
        written = tmp_path / "out" / "replay.html"
        assert sorted(p.name for p in written.parent.iterdir()) == ["replay.html"]  # no temp left
        page = written.read_text()
        assert "http://127.0.0.1" not in page.split("<script", 1)[0]  # no server needed
        (animation,) = [c for c in _page_commands(page) if c["type"] == "set_animation"]
        clips = {a["path"].rsplit("/", 1)[-1]: a["clip"] for a in animation["animations"]}
        frames = T  # 5 frames a second: each one, keyed on the 25 fps clock at its own time
        assert all(clip["fps"] == SAVED_REPLAY_FPS for clip in clips.values())
        bowl = clips["bowl"]["tracks"][0]
        assert bowl["name"] == ".position" and len(bowl["keys"]) == frames
        assert bowl["keys"][-1]["time"] == 200  # 8 s at 25 ticks a second
        np.testing.assert_allclose(bowl["keys"][0]["value"], moved[:3])
        assert f"saved {frames} frames (8.0 s)" in viewer.save_note.value
        assert not animation["options"]["play"]  # the live view is not set playing
    finally:
        viewer.close()


def test_a_dense_replay_is_saved_one_frame_a_tick(jaco_scene_model, tmp_path):
    times = np.linspace(0.0, 2.0, 201)  # 100 frames a second
    joints = np.tile(HOME_Q, (201, 1))
    viewer = ReplayViewer(times=times, joints=joints, model=jaco_scene_model, show_plot=False)
    try:
        page = viewer.save_replay(tmp_path / "dense.html").read_text()
        (animation,) = [c for c in _page_commands(page) if c["type"] == "set_animation"]
        keys = animation["animations"][0]["clip"]["tracks"][0]["keys"]
        assert [k["time"] for k in keys] == list(range(51))  # 2 s at 25 ticks a second
    finally:
        viewer.close()
