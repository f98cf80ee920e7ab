"""Test doubles for the batch runner: a fast, deterministic stand-in for run_episode.

``fake_episode`` has run_episode's signature. It draws a straight-ish
trajectory from the scenario's start to its goal from the episode's own
random streams (so results depend only on the seed and the names, whatever
the executor), and computes the real metrics and criteria from it. What it
does is chosen by the arbiter's and the user's *labels*:

- ``raise``: raises ``RuntimeError``;
- ``hang``: sleeps for ten minutes (the per-episode timeout must end it);
- ``die``: kills its own process with SIGKILL (a crashing worker);
- ``risky``: collides in about half of the episodes; ``safe``: never;
- ``fails``: never reaches the goal;
- ``slow``: sleeps 0.25 s first (so a batch can be killed half way).

With ``SCTEST_TEST_MARKS`` set to a directory, every episode touches a file
there named by its episode id as it starts.
"""

from __future__ import annotations

import math
import os
import signal
import time
from types import SimpleNamespace
from typing import Any

import numpy as np

from harness.criteria import evaluate
from harness.metrics import compute_metrics
from harness.seeding import episode_rngs
from harness.steplog import StepRecorder

SCHEMA = "sctest.episode/1"


def fake_episode(
    scenario: Any,
    user: Any,
    arbiter: Any,
    *,
    seed: int = 0,
    repetition: int = 0,
    user_name: str = "user",
    arbiter_name: str = "arbiter",
    user_params: dict | None = None,
    arbiter_params: dict | None = None,
    episode_id: str | None = None,
    **_: Any,
) -> SimpleNamespace:
    labels = f"{user_name} {arbiter_name}"
    marks = os.environ.get("SCTEST_TEST_MARKS")
    if marks:  # a test watches which episodes have started
        with open(os.path.join(marks, f"{episode_id}".replace("/", "_")), "w"):
            pass
    if "slow" in labels:
        time.sleep(0.25)
    if "raise" in labels:
        raise RuntimeError("the arbiter blew up on purpose")
    if "hang" in labels:
        time.sleep(600)
    if "die" in labels:
        os.kill(os.getpid(), signal.SIGKILL)
    rngs = episode_rngs(seed, scenario.name, user_name, arbiter_name, repetition)
    rng = rngs["user"]
    sc = scenario.realize(rngs["scenario"])
    start, goal = sc.start.as_array(), sc.goal.as_array()
    n = 40
    reach = "fails" not in labels
    frac = np.linspace(0.0, 1.0 if reach else 0.6, n)
    xy = start[:2] + frac[:, None] * (goal[:2] - start[:2])
    xy = xy + rng.normal(0.0, 0.02, size=xy.shape)
    heading = math.atan2(goal[1] - start[1], goal[0] - start[0])
    collide = ("risky" in labels and rng.random() < 0.5) and "safe" not in labels
    contact_step = int(rng.integers(5, n - 5))
    dt = sc.dt
    rec = StepRecorder()
    for i in range(n):
        u = (0.6 + 0.1 * math.sin(i / 3), 0.2 * math.sin(i / 5))
        c = (u[0] * 0.9, u[1] * 0.5) if "safe" in labels else u
        clear = 0.4 + 0.2 * math.cos(i / 7) - (0.39 if collide and i == contact_step else 0.0)
        rec.add(
            t=i * dt,
            pose=(xy[i, 0], xy[i, 1], heading),
            velocity=c,
            user_cmd=u,
            cmd=c,
            clearance=clear,
            contact=bool(collide and i == contact_step),
            free_ahead=2.0,
            goal_distance=float(np.hypot(*(goal[:2] - xy[i]))),
            path_remaining=float(np.hypot(*(goal[:2] - xy[i]))),
            authority=0.3 if "safe" in labels else 0.0,
            solver_ok=True,
            solve_time=1e-4,
            plan=np.tile(xy[i], (10, 1)),
        )
    end = "goal" if reach else "time_limit"
    final = np.array([xy[-1, 0], xy[-1, 1], heading]) if not reach else goal.copy()
    log = rec.finish(dt=dt, goal_tolerance=sc.goal.tolerance, final_pose=final, end_reason=end)
    metrics = compute_metrics(log, optimal_length=float(np.hypot(*(goal[:2] - start[:2]))), profile=sc.chair)
    passed, results = evaluate(sc.criteria, metrics)
    record = {
        "schema": SCHEMA,
        "episode_id": episode_id,
        "scenario": scenario.name,
        "scenario_file": scenario.source,
        "user": user_name,
        "user_params": user_params or {},
        "arbiter": arbiter_name,
        "arbiter_params": arbiter_params or {},
        "seed": int(seed),
        "repetition": int(repetition),
        "status": "ok",
        "error": None,
        "end_reason": end,
        "verdict": "pass" if passed else "fail",
        "criteria": [r.to_dict() for r in results],
        "metrics": metrics,
        "timings": {"wall_s": 0.001, "steps": n, "sim_s": n * dt, "realtime_factor": None},
        "realized": {"start": start.tolist(), "goal": goal.tolist()},
    }
    return SimpleNamespace(record=record, log=log)


TINY_SCENARIO = """\
name: {name}
tags: [{tags}]
map:
  bounds: [0, 0, 5, 2]
  cylinders:
    - {{center: [2.0, 1.6], radius: 0.15}}
start: [0.6, 1.0, 0.0]
goal: {{x: 3.6, y: 1.0, tolerance: 0.3}}
time_limit: 10
randomize:
  start: {{xy: 0.05}}
  obstacles: {{xy: 0.05}}
"""


def write_suite(
    root: Any,
    *,
    arbiters: list[str] = ("safe", "risky"),
    users: list[str] = ("planner",),
    seeds: list[int] = (0, 1),
    repetitions: int = 2,
    scenarios: list[str] = ("room_a", "room_b"),
    extra: str = "",
) -> Any:
    """Write tiny scenarios and a suite file under ``root``; arbiters/users are labels.

    Every arbiter is the real ``passthrough`` and every user the real
    ``planner`` under a label that tells :func:`fake_episode` what to do.
    """
    from pathlib import Path

    root = Path(root)
    (root / "sc").mkdir(parents=True, exist_ok=True)
    for i, name in enumerate(scenarios):
        (root / "sc" / f"{name}.yaml").write_text(
            TINY_SCENARIO.format(name=name, tags="tiny" if i else "tiny, first")
        )
    lines = [
        "name: tiny",
        "scenarios: [" + ", ".join(f"sc/{n}.yaml" for n in scenarios) + "]",
        "users:",
        *[f"  - {{name: planner, label: {u}}}" for u in users],
        "arbiters:",
        *[f"  - {{name: passthrough, label: {a}}}" for a in arbiters],
        f"seeds: [{', '.join(str(s) for s in seeds)}]",
        f"repetitions: {repetitions}",
    ]
    path = root / "suite.yaml"
    path.write_text("\n".join(lines) + "\n" + extra)
    return path
