"""What recording a JACO state costs: ``McapSink.write`` per state, with and without the Foxglove views.

The recorder must keep up with the 100 Hz state stream (10 ms a state) on one writer thread. Each
state here carries three objects, like the execution runner's; the joint angles change every
state (the forward kinematics does not see the same input twice). Times with
``time.perf_counter`` over ``--states`` writes, including the final ``close`` (summary, index,
rename).

    .venv/bin/python bench/recording.py              # 2000 states
    .venv/bin/python bench/recording.py --states 500

Prints one JSON object and a short table.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from imfo_runtime.robot.jaco import HOME_Q  # noqa: E402
from imfo_runtime.runtime.keys import KeySpace  # noqa: E402
from imfo_runtime.runtime.message_schemas import message_stamp_ns  # noqa: E402
from imfo_runtime.runtime.recording import McapSink  # noqa: E402

_OBJECTS = {"cup_1": [0.28, -0.58, 0.0, 1.0, 0.0, 0.0, 0.0],
            "cup_2": [0.06, -0.60, 0.0, 1.0, 0.0, 0.0, 0.0],
            "bowl": [-0.14, -0.60, 0.0, 1.0, 0.0, 0.0, 0.0]}


def state_payload(seq: int) -> bytes:
    """A JACO state as the robot node publishes it, its angles moved by 1 mrad per ``seq``."""
    home = [float(value) for value in HOME_Q]
    return json.dumps({"type": "jaco_state", "schema_version": 1, "robot_id": "jaco1",
                       "node": "robot", "seq": seq, "sim_time": seq / 100,
                       "wall_time": 1.8e9 + seq / 100, "q": [h + 1e-3 * seq for h in home],
                       "qd": [0.0] * 6, "q_target": home, "fingers": [0.2] * 3,
                       "grip_pos": [0.2, -0.25, 0.5], "tracking": False,
                       "objects": _OBJECTS}).encode()


def measure(*, states: int, foxglove: bool) -> dict[str, Any]:
    """Write ``states`` states to a fresh MCAP file; the cost per state and the file size."""
    key = KeySpace().state
    payloads = [state_payload(seq) for seq in range(states)]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.mcap"
        started = time.perf_counter()
        sink = McapSink(path, foxglove=foxglove)
        for payload in payloads:
            stamp = message_stamp_ns(payload)
            assert stamp is not None
            sink.write(key, payload, stamp)
        sink.close()
        seconds = time.perf_counter() - started
        size = path.stat().st_size
    return {"foxglove": foxglove, "states": states, "us_per_state": seconds / states * 1e6,
            "share_of_100hz_budget": seconds / states / 0.01, "bytes_per_state": size / states}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=2000)
    args = parser.parse_args()
    if args.states < 1:
        parser.error(f"--states {args.states}: must be >= 1")
    cases = [measure(states=args.states, foxglove=fox) for fox in (True, False)]
    print(json.dumps({"bench": "recording", "cases": cases}))
    for case in cases:
        print(f"foxglove={str(case['foxglove']).lower():5}  {case['us_per_state']:7.0f} us/state  "
              f"{100 * case['share_of_100hz_budget']:5.1f} % of 10 ms  "
              f"{case['bytes_per_state']:6.0f} B/state", file=sys.stderr)


if __name__ == "__main__":
    main()
