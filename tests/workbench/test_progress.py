"""Staged progress: the pure core (stages, counts, shares of the bar) and its widget shell."""

from __future__ import annotations

import pytest

from workbench.progress import (
    BAR_UNITS,
    ProgressPanel,
    Stage,
    advance,
    bar_fraction,
    describe,
    end_stage,
    init_progress,
    start_stage,
)

STAGES = (Stage("fit", "joint GPLVM fit", total=150), Stage("inverse", "INV_Tr and G_T"),
          Stage("evaluation", "Table I (M = 2)"))


def test_each_stage_holds_an_equal_share_filled_by_its_own_count():
    progress = init_progress(STAGES)
    assert bar_fraction(progress) == 0.0
    progress = advance(start_stage(progress, "fit", now=0.0), "fit", 75, now=1.0)
    assert bar_fraction(progress) == pytest.approx(0.5 / 3)
    progress = start_stage(end_stage(progress, "fit", now=2.0), "inverse", now=2.0)
    # a stage without a count holds its share until it ends: no bar sitting full meanwhile
    assert bar_fraction(progress) == pytest.approx(1 / 3)
    progress = end_stage(progress, "inverse", now=5.0)
    assert bar_fraction(progress) == pytest.approx(2 / 3)
    progress = end_stage(start_stage(progress, "evaluation", now=5.0), "evaluation", now=9.0)
    assert bar_fraction(progress) == 1.0


def test_counts_are_clipped_to_the_total_and_starting_skips_pending_stages():
    progress = advance(init_progress(STAGES), "fit", 999, now=0.0)
    assert progress.states[0].done == 150 and progress.states[0].status == "running"
    progress = start_stage(progress, "evaluation", now=1.0)
    assert [s.status for s in progress.states] == ["running", "skipped", "running"]


def test_describe_names_every_stage_with_its_count_or_its_running_time():
    progress = advance(start_stage(init_progress(STAGES), "fit", now=0.0), "fit", 25, now=4.0,
                       note="loss 12.5")
    progress = start_stage(end_stage(progress, "fit", now=6.0), "inverse", now=6.0)
    lines = describe(progress, now=9.5)
    assert lines[0] == "done|1. joint GPLVM fit · 25/150 steps · 6.0 s · loss 12.5"
    assert lines[1] == "running|2. INV_Tr and G_T · running 3.5 s"
    assert lines[2] == "pending|3. Table I (M = 2)"
    stopped = end_stage(progress, "inverse", "stopped", now=10.0)
    assert describe(stopped, now=11.0)[1] == "stopped|2. INV_Tr and G_T · 4.0 s · stopped"


def test_bad_plans_and_statuses_are_refused():
    with pytest.raises(ValueError, match="stages: empty"):
        init_progress([])
    with pytest.raises(ValueError, match=r"keys \['a', 'a'\] repeat"):
        init_progress([Stage("a", "A"), Stage("a", "B")])
    with pytest.raises(ValueError, match="total 0 is not >= 1"):
        init_progress([Stage("a", "A", total=0)])
    with pytest.raises(ValueError, match="'nope' is not one of"):
        advance(init_progress(STAGES), "nope", 1, now=0.0)
    with pytest.raises(ValueError, match="status: 'running' is not one of"):
        end_stage(init_progress(STAGES), "fit", "running", now=0.0)


def test_the_panel_shows_the_whole_job_from_the_start_and_ticks_time():
    now = [100.0]
    panel = ProgressPanel(clock=lambda: now[0], tick=False)
    panel.begin(STAGES)
    assert panel.bar.max == 3 * BAR_UNITS and panel.bar.value == 0
    assert panel.lines.value.count("imfo-stage-pending") == 3
    panel.start("fit")
    panel.advance("fit", 30)
    assert panel.bar.value == round(BAR_UNITS * 30 / 150)
    panel.end("fit")
    panel.start("inverse")
    now[0] = 102.5
    panel.render()
    assert "running 2.5 s" in panel.lines.value
    panel.finish(bar_style="warning")
    assert panel.status_of("inverse").status == "stopped"
    assert panel.status_of("evaluation").status == "skipped"
    assert panel.bar.bar_style == "warning" and not panel.running()


def test_the_ticker_refreshes_a_running_stage_by_itself():
    import time

    panel = ProgressPanel()
    panel.begin([Stage("inverse", "INV_Tr")])
    panel.start("inverse")
    first = panel.lines.value
    time.sleep(1.2)
    assert panel.lines.value != first and "running 1." in panel.lines.value
    panel.end("inverse")


def test_a_counted_stage_says_how_long_it_has_left_from_its_rate_after_the_first_report():
    from workbench.progress import remaining_seconds

    fit = Stage("fit", "joint GPLVM fit", total=3000)
    progress = start_stage(init_progress([fit, Stage("inverse", "INV_Tr")]), "fit", now=0.0)
    progress = advance(progress, "fit", 50, now=10.0)  # the first chunk: compiling included
    assert remaining_seconds(fit, progress.states[0], now=10.0) is None
    assert "left" not in describe(progress, now=10.0)[0]
    progress = advance(progress, "fit", 150, now=20.0)  # 100 steps in 10 s: 10 a second
    assert remaining_seconds(fit, progress.states[0], now=20.0) == pytest.approx(285.0)
    assert "150/3000 steps · 20.0 s · about 5 min left" in describe(progress, now=20.0)[0]
    progress = advance(progress, "fit", 2995, now=304.5)
    assert "about 1 s left" in describe(progress, now=304.5)[0]
    progress = end_stage(progress, "fit", now=305.0)
    assert remaining_seconds(fit, progress.states[0], now=305.0) is None  # ended: no estimate
    assert remaining_seconds(Stage("inverse", "INV_Tr"), progress.states[1], now=305.0) is None
