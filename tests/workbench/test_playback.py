"""Playback that keeps time: the frame due now is drawn, late frames are dropped, the rate told."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.playback import (
    Player,
    describe_rate,
    frame_at,
    init_stats,
    start_playback,
    update_stats,
)

TIMES = np.linspace(0.0, 10.0, 101)  # 0.1 s a frame


def test_the_frame_shown_is_the_one_due_by_the_clock():
    playback = start_playback(TIMES, frame=10, speed=2.0, now=50.0)
    assert frame_at(playback, TIMES, 50.0) == 10
    assert frame_at(playback, TIMES, 50.5) == 20  # 1 s of trajectory in 0.5 s at 2x
    assert frame_at(playback, TIMES, 50.549) == 20
    assert frame_at(playback, TIMES, 99.0) == 100  # past the end: the last frame


def test_stats_count_dropped_frames_and_measure_the_real_rate():
    stats = init_stats(TIMES, frame=0, now=0.0)
    stats = update_stats(stats, TIMES, previous=0, drawn=1, now=0.05)
    stats = update_stats(stats, TIMES, previous=1, drawn=9, now=0.4)  # a slow draw: 7 dropped
    stats = update_stats(stats, TIMES, previous=9, drawn=20, now=1.0)
    assert (stats.drawn, stats.dropped) == (3, 17)
    assert describe_rate(stats, speed=2.0) == ("2x asked: 2.00x real time, 3 frames/s drawn, "
                                               "17 dropped")
    assert describe_rate(init_stats(TIMES, frame=0, now=0.0), speed=2.0) == "2x asked"


def test_bad_speed_or_frame_is_refused():
    with pytest.raises(ValueError, match="speed: value 0.0 is not a positive number"):
        start_playback(TIMES, frame=0, speed=0.0, now=0.0)
    with pytest.raises(ValueError, match=r"frame: 101 is not in \[0, 100\]"):
        start_playback(TIMES, frame=101, speed=1.0, now=0.0)


def test_a_player_skips_what_it_could_not_draw_in_time_and_ends_on_the_last_frame():
    now = [0.0]
    shown, ended = [], []
    player = Player(TIMES, show=shown.append, on_end=lambda: ended.append(True),
                    clock=lambda: now[0])
    player.start(frame=0, speed=4.0, background=False)
    for wall in (0.1, 0.2, 0.9, 2.0, 2.6):  # the third tick came late
        now[0] = wall
        player.tick()
    assert shown == [4, 8, 36, 80, 100]
    assert ended == [True] and not player.playing
    assert player.stats.dropped == sum(b - a - 1 for a, b in zip([0, *shown], shown, strict=False))


def test_seek_and_speed_change_carry_on_from_the_frame_shown():
    now = [0.0]
    shown = []
    player = Player(TIMES, show=shown.append, clock=lambda: now[0])
    player.start(frame=0, speed=1.0, background=False)
    now[0] = 1.0
    player.tick()
    player.seek(70)
    now[0] = 1.5
    player.tick()
    player.set_speed(0.5)
    now[0] = 2.5
    player.tick()
    assert shown == [10, 75, 80]
    player.stop()
    assert not player.tick()


def test_a_background_player_keeps_real_time():
    import time

    shown = []
    player = Player(np.linspace(0.0, 0.6, 61), show=shown.append)
    started = time.monotonic()
    player.start(frame=0, speed=2.0)
    for _ in range(200):
        if not player.playing:
            break
        time.sleep(0.01)
    elapsed = time.monotonic() - started
    assert shown[-1] == 60 and 0.25 <= elapsed < 1.5
    # at most one draw per 40 ms: 0.3 s of playing draws about 8 frames, not 60
    assert len(shown) <= 12
