"""10k valid ``cmd/speed`` in one second leave the control loop on time (issue 26, point 3).

Reported: the flood stalled the robot's control loop up to 464 ms (a loop callback per command,
all applied at the top of one step, the executor publishing a ``speed_changed`` per command).

What is asserted, and why so: the code's own guarantees are counted exactly — every command is
accepted (none refused for room), the robot acts on at most one speed setting per control step
(latest wins: the others were replaced while waiting), the executor publishes far fewer
``speed_changed`` than it received commands, and the last speed sent is the one in force. Step
lateness is measured in-process from the loop's own clock (``RobotNode.max_lateness``: how far
a step starts behind its simulated due time); on a loaded 2-core CI machine the scheduler alone
can delay a step by tens of ms, so the wall-clock bound asserted here is a generous
``MAX_LATENESS_S`` (the old code: 464 ms); ``bench/faults.py`` prints the measured figure against
the issue's 5 ms.
"""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

from _fixtures_runtime import subprocess_env, wait_until

from imfo_runtime.runtime.keys import KeySpace

KEYS = KeySpace()
FLOOD = Path(__file__).with_name("_command_flood.py")
COUNT = 10_000
MAX_LATENESS_S = 0.060


async def test_ten_thousand_speed_commands_in_a_second_leave_the_control_loop_on_time(
        start_runtime, zenoh_peer, runtime_endpoint, collect_messages):
    runtime = await start_runtime(runtime_endpoint)
    robot, executor = runtime.nodes[0], runtime.nodes[-1]
    events = collect_messages(zenoh_peer(runtime_endpoint), KEYS.event)
    await wait_until(lambda: robot.steps > 50, what="the control loop running")
    # before the flood starts: it puts as soon as it has printed "matched"
    accepted, errors = runtime.gate.accepted, runtime.hub.errors
    flood = await asyncio.create_subprocess_exec(
        sys.executable, str(FLOOD), runtime_endpoint, KEYS.command("speed"), str(COUNT), "1.0",
        stdout=asyncio.subprocess.PIPE, env=subprocess_env())
    assert flood.stdout is not None
    assert (await asyncio.wait_for(flood.stdout.readline(), 60)).strip() == b"matched"
    robot.max_lateness = 0.0
    steps, applied = robot.steps, robot.commands_applied
    report = (await asyncio.wait_for(flood.stdout.readline(), 60)).decode()
    await asyncio.wait_for(flood.wait(), 30)
    assert report.startswith(f"sent {COUNT} in"), report
    await wait_until(lambda: runtime.gate.accepted - accepted == COUNT, timeout=20,
                     what=f"{COUNT} commands through the gate")
    await wait_until(lambda: robot.speed_scale == 0.77 and executor.speed_scale == 0.77,
                     what="the last speed in force")
    await asyncio.sleep(0.1)
    lateness = robot.max_lateness
    steps_taken = robot.steps - steps
    speeds_applied = robot.commands_applied - applied
    assert runtime.hub.errors == errors, "commands were refused"
    assert 1 <= speeds_applied <= steps_taken, (speeds_applied, steps_taken)
    assert robot.commands.coalesced >= COUNT - steps_taken
    changed = len(events.events("speed_changed"))
    assert 1 <= changed <= COUNT // 10, f"{changed} speed_changed events for {COUNT} commands"
    assert lateness <= MAX_LATENESS_S, f"a control step started {1000 * lateness:.1f} ms late"
