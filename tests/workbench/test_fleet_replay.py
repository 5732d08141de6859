"""Notebook 07 after a live run (issue 29): the frames the live view sent are kept and replayed
in the same Meshcat scene with a scrub slider and play; the timeline figure downloads."""

from __future__ import annotations

import re
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from workbench.fleet import FleetLiveView
from workbench.fleet_replay import FleetReplay


def _cell(model):
    return SimpleNamespace(model=model, data=mujoco.MjData(model), time=0.0, watchers=[])


def _cup_adr(model):
    from imfo_runtime.robot import jaco_indices

    return jaco_indices(model).object_qpos["cup_1"]


def _run(view, cell, *, seconds=1.0, dt=0.02):
    """Step a stand-in run: cup_1 slides +x by 0.1 m per simulated second."""
    adr = _cup_adr(cell.model)
    start = cell.data.qpos[adr]
    for step in range(int(round(seconds / dt)) + 1):
        cell.time = step * dt
        cell.data.qpos[adr] = start + 0.1 * cell.time
        view(cell)


def test_the_live_frames_are_kept_and_the_slider_shows_each_again(jaco_scene_model,
                                                                  recording_visualizer):
    cell = _cell(jaco_scene_model)
    view = FleetLiveView(cell, visualizer=recording_visualizer, every=0.1)
    assert view.replay() is None  # nothing recorded yet: no replay
    _run(view, cell)
    times = [t for t, _s in view.recorded]
    assert len(times) == view.frames == 11 and times[0] == 0.0
    assert np.allclose(np.diff(times), 0.1, atol=0.021)  # one frame a 0.1 s, as sent live
    replay = view.replay(title="the run again")
    assert replay.frame.max == 10 and replay.shown == 0
    adr = _cup_adr(jaco_scene_model)
    path = f"/imfo_fleet/{view.scene.body_path('cup_1')}"
    for index in (7, 0, 10):  # scrub to any frame, back and forth
        replay.frame.value = index
        assert replay.shown == index
        np.testing.assert_allclose(view.scene.data.qpos, view.recorded[index][1])
        sent = [m for p, m in recording_visualizer.calls("set_transform") if p == path][-1]
        assert sent[0, 3] == pytest.approx(view.recorded[index][1][adr])  # the cup as recorded
    assert replay.time_label.value == f"t = {times[-1]:.1f} s of {times[-1]:.1f} s"
    assert "imfo-meshcat" in replay.view.value and "the run again" in replay.header.value
    view.restart()  # a second run drops the first one's frames
    assert view.recorded == [] and view.replay() is None


def test_the_replay_ends_at_the_time_given_with_its_end_on_screen(jaco_scene_model,
                                                                  recording_visualizer):
    """After the tray is full the cell keeps stepping (the arms park): `until` cuts the replay
    there, keeping the first frame after it so that the moment itself is shown."""
    cell = _cell(jaco_scene_model)
    view = FleetLiveView(cell, visualizer=recording_visualizer, every=0.1)
    _run(view, cell, seconds=3.0)
    assert len(view.recorded) == 31
    replay = view.replay(until=1.25)
    np.testing.assert_allclose(replay.times, np.arange(14) * 0.1, atol=0.021)  # 0 .. 1.3 s
    assert replay.frame.max == 13 and replay.time_label.value.endswith("of 1.3 s")
    exact = view.replay(until=float(view.recorded[12][0]))  # a frame at the time itself
    assert len(exact.times) == 14  # it and the one after
    assert len(view.replay(until=10.0).times) == 31  # past the end: every frame
    assert view.replay(until=-1.0) is None  # only the first frame after: nothing to replay


def test_play_keeps_time_and_stops_at_the_end(jaco_scene_model, recording_visualizer):
    now = [0.0]
    cell = _cell(jaco_scene_model)
    view = FleetLiveView(cell, visualizer=recording_visualizer, every=0.1)
    _run(view, cell, seconds=2.0)
    times = np.array([t for t, _s in view.recorded])
    replay = FleetReplay(view.scene, times, [s for _t, s in view.recorded],
                         clock=lambda: now[0])
    replay.speed.value = 2.0
    replay.player.start(frame=0, speed=2.0, background=False)
    now[0] = 0.5  # half a wall second at 2x: the frame of t = 1.0 s
    replay.player.tick()
    assert replay.frame.value == replay.shown == int(np.searchsorted(times, 1.0 + 1e-9)) - 1
    now[0] = 5.0
    assert replay.player.tick() is False and replay.frame.value == len(times) - 1


def test_a_replay_needs_two_increasing_states(jaco_scene_model, recording_visualizer):
    scene = FleetLiveView(_cell(jaco_scene_model), visualizer=recording_visualizer).scene
    nq = jaco_scene_model.nq
    with pytest.raises(ValueError, match=r"^times: 1 states recorded; a replay needs >= 2$"):
        FleetReplay(scene, [0.0], np.zeros((1, nq)))
    with pytest.raises(ValueError, match=r"^states: shape \(3, \d+\) is not \(2, nq\)$"):
        FleetReplay(scene, [0.0, 0.1], np.zeros((3, nq)))
    with pytest.raises(ValueError, match="^times: not strictly increasing$"):
        FleetReplay(scene, [0.0, 0.0], np.zeros((2, nq)))


def test_the_timeline_downloads_as_png_and_svg():
    from workbench.fleet import timeline_figure, timeline_view

    step = SimpleNamespace(kind="reach", start=0.0, end=2.0)
    plan = SimpleNamespace(assignment={"r0": ["cup_1"], "r1": []}, steps={"r0": [step]},
                           reservations=[], deadline=5.0)
    box = timeline_view(timeline_figure(plan))
    image, links = box.children
    assert bytes(image.value)[:4] == b"\x89PNG"
    names = re.findall(r"download='([^']+)'", links.value)
    assert names == ["fleet_timeline.png", "fleet_timeline.svg"]


def test_save_replay_writes_the_run_as_a_self_contained_animation(jaco_scene_model, tmp_path):
    """07's "save replay" (issue 29): every arm and object keyed as recorded, one state a tick of
    the 25 fps clock, the run's last state kept; a file name that is not .html is refused."""
    import base64

    import umsgpack

    from workbench.meshcat_scene import new_visualizer, stop_visualizer
    from workbench.replay import SAVED_REPLAY_FPS

    visualizer = new_visualizer()
    try:
        cell = _cell(jaco_scene_model)
        view = FleetLiveView(cell, visualizer=visualizer, every=0.02)
        _run(view, cell, seconds=1.0, dt=0.01)  # a frame every 0.02 s: two a tick of 0.04 s
        replay = view.replay(save_to=tmp_path / "out" / "fleet.html")
        assert replay.save_replay(tmp_path / "fleet.txt") is None
        assert "replay file: " in replay.message.text and "is not an .html file name" in \
            replay.message.text
        replay.save_button.click()
        written = tmp_path / "out" / "fleet.html"
        assert sorted(p.name for p in written.parent.iterdir()) == ["fleet.html"]  # no temp left
        page = written.read_text()
        commands = [umsgpack.unpackb(base64.b64decode(data)) for data in re.findall(
            r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', page)]
        (animation,) = [c for c in commands if c["type"] == "set_animation"]
        clips = {a["path"].rsplit("/", 1)[-1]: a["clip"] for a in animation["animations"]}
        cup = clips["cup_1"]["tracks"][0]
        assert clips["cup_1"]["fps"] == SAVED_REPLAY_FPS and cup["name"] == ".position"
        assert [k["time"] for k in cup["keys"]] == list(range(26))  # 1 s at 25 ticks a second
        adr = _cup_adr(jaco_scene_model)
        start = view.recorded[0][1][adr]
        assert cup["keys"][-1]["value"][0] == pytest.approx(start + 0.1, abs=1e-6)  # the end kept
        # tick 10 (0.4 s) keys the last state rounded onto it: t = 0.40 or 0.42 s
        assert cup["keys"][10]["value"][0] == pytest.approx(start + 0.041, abs=0.0011)
        assert "saved 26 frames (1.0 s)" in replay.save_note.value
        assert not animation["options"]["play"]
    finally:
        stop_visualizer(visualizer)
