"""The episode loop end to end, on real pybullet worlds."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from harness.episode import run_episode
from harness.metrics import deterministic
from harness.registry import make_arbiter, make_user
from harness.results import ResultsWriter, read_results
from harness.scenario import load_scenario, scenario_from_text
from harness.steplog import StepLog
from harness.types import Command

ROOT = Path(__file__).resolve().parents[2]
STARTERS = sorted((ROOT / "scenarios").glob("*.yaml"))

WALL_ROOM = """\
name: wall_ahead
map:
  bounds: [0, 0, 6, 3]
start: [1.0, 1.5, 0.0]
goal: {x: 1.0, y: 2.4, tolerance: 0.3}   # beside the start: the scripted user ignores it
time_limit: 10
termination: {stuck_time: 100}
"""


class StraightUser:
    """Scripted test double: full speed ahead, whatever is in front."""

    def __init__(self, v: float = 0.8) -> None:
        self.v = v

    def reset(self, scenario, rng) -> None:
        pass

    def act(self, obs) -> Command:
        return Command(self.v, 0.0)


class RaisingArbiter:
    def __init__(self, at: int) -> None:
        self.at = at

    def reset(self, scenario) -> None:
        pass

    def __call__(self, obs, user):
        if obs.step == self.at:
            raise RuntimeError("boom")
        return user


class NanArbiter(RaisingArbiter):
    def __call__(self, obs, user):
        return Command(math.nan, 0.0) if obs.step == self.at else user


def run(sc, user=None, arbiter=None, seed=0):
    return run_episode(
        sc,
        user or make_user("planner"),
        arbiter or make_arbiter("passthrough"),
        seed=seed,
        user_name="planner",
        arbiter_name="passthrough",
    )


@pytest.mark.parametrize("path", STARTERS, ids=[p.stem for p in STARTERS])
def test_planner_user_reaches_goal_without_collision(path: Path) -> None:
    sc = load_scenario(path)
    res = run(sc)
    rec = res.record
    assert rec["status"] == "ok", rec["error"]
    m = rec["metrics"]
    assert rec["end_reason"] == "goal", (rec["end_reason"], m["final_goal_distance"])
    assert m["success"] is True
    assert m["collision_count"] == 0 and m["contact_time"] == 0
    assert m["min_clearance"] > 0.0
    assert rec["verdict"] == "pass", [c for c in rec["criteria"] if not c["passed"]]
    # the chair came to rest at the goal
    assert abs(res.log.velocity[-1, 0]) < 0.2


def test_driving_straight_at_a_wall_counts_exactly_one_collision() -> None:
    sc = scenario_from_text(WALL_ROOM, file="wall.yaml", check=False)
    # the user drives along +x into the wall at x = 6 and keeps pushing
    res = run(sc, user=StraightUser())
    m = res.record["metrics"]
    assert res.record["status"] == "ok"
    assert m["collision_count"] == 1, m
    assert m["contact_time"] > 0.5  # it kept pushing against the wall
    assert m["min_clearance"] == pytest.approx(0.0, abs=0.01)
    assert res.record["verdict"] == "fail"


def test_same_seed_same_metrics_in_process() -> None:
    sc = load_scenario(ROOT / "scenarios" / "cluttered_room.yaml")
    a, b = run(sc, seed=7), run(sc, seed=7)
    assert deterministic(a.record["metrics"]) == deterministic(b.record["metrics"])
    assert a.record["metrics"]["path_length"] > 0
    np.testing.assert_array_equal(a.log.pose, b.log.pose)
    c = run(sc, seed=8)
    assert c.record["realized"] != a.record["realized"]


def test_same_seed_same_metrics_across_processes() -> None:
    code = (
        "import json,sys; from harness.episode import run_episode; from harness.registry import make_user, make_arbiter;"
        "from harness.scenario import load_scenario;"
        f"sc=load_scenario({str(ROOT / 'scenarios' / 'doorway.yaml')!r});"
        "r=run_episode(sc, make_user('planner'), make_arbiter('passthrough'), seed=3, user_name='planner', arbiter_name='passthrough');"
        "print(json.dumps(r.record['metrics']))"
    )
    outs = [
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
        for _ in range(2)
    ]
    sc = load_scenario(ROOT / "scenarios" / "doorway.yaml")
    here = run(sc, seed=3).record["metrics"]
    first = deterministic(json.loads(outs[0].strip().splitlines()[-1]))
    assert first == deterministic(json.loads(outs[1].strip().splitlines()[-1]))
    assert first == deterministic(json.loads(json.dumps(here)))


def test_raising_arbiter_is_recorded_not_raised() -> None:
    sc = scenario_from_text(WALL_ROOM, file="wall.yaml", check=False)
    res = run(sc, arbiter=RaisingArbiter(at=5))
    rec = res.record
    assert rec["status"] == "error" and rec["verdict"] == "error"
    assert rec["error"]["step"] == 5 and rec["error"]["phase"] == "arbiter"
    assert "boom" in rec["error"]["message"] and "RuntimeError" in rec["error"]["traceback"]
    assert len(res.log) == 5  # the steps before the failure are kept


def test_config_error_at_reset_is_recorded_unless_asked_to_raise() -> None:
    from harness.errors import ConfigError

    sc = load_scenario(ROOT / "scenarios" / "open_room.yaml")
    bad = {"band": [4.0, 6.0]}  # above the 5 Hz Nyquist frequency of the 10 Hz control rate
    res = run_episode(sc, make_user("synthetic:tremor", bad), make_arbiter("passthrough"))
    assert res.record["status"] == "error" and res.record["error"]["phase"] == "user.reset"
    with pytest.raises(ConfigError, match="Nyquist"):
        run_episode(
            sc, make_user("synthetic:tremor", bad), make_arbiter("passthrough"), raise_config_errors=True
        )


def test_nan_command_is_recorded() -> None:
    sc = scenario_from_text(WALL_ROOM, file="wall.yaml", check=False)
    res = run(sc, arbiter=NanArbiter(at=3))
    rec = res.record
    assert rec["status"] == "error"
    assert "non-finite" in rec["error"]["message"] and rec["error"]["step"] == 3


def test_results_and_steplog_round_trip(tmp_path: Path) -> None:
    sc = load_scenario(ROOT / "scenarios" / "corridor.yaml")
    res = run(sc)
    w = ResultsWriter(tmp_path)
    w.write(res.record, res.log)
    (rec,) = read_results(tmp_path)
    assert rec["schema"] == "sctest.episode/1"
    assert rec["metrics"]["success"] is True
    assert {"sctest", "numpy", "pybullet"} <= set(rec["versions"])
    log = StepLog.load(tmp_path / rec["steplog"])
    np.testing.assert_array_equal(log.pose, res.log.pose)
    assert log.plan.shape == (len(log), 10, 2) and log.end_reason == "goal"


def test_observation_plan_is_ten_waypoints_two_cm_apart() -> None:
    sc = load_scenario(ROOT / "scenarios" / "l_hallway.yaml")
    res = run(sc)
    plan = res.log.plan[5]
    gaps = np.hypot(*np.diff(plan, axis=0).T)
    assert plan.shape == (10, 2)
    assert np.allclose(gaps, 0.02, atol=0.004)


def test_cli_run_prints_table_and_exit_codes(tmp_path: Path) -> None:
    exe = [sys.executable, "-m", "harness.cli"]
    ok = subprocess.run(
        exe + ["run", str(ROOT / "scenarios" / "corridor.yaml"), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert ok.returncode == 0, ok.stderr
    assert "Verdict: PASS" in ok.stdout and "collision_count" in ok.stdout
    assert (tmp_path / "results.jsonl").exists()
    bad = tmp_path / "bad.yaml"
    bad.write_text(WALL_ROOM.replace("time_limit", "time_limt"))
    r = subprocess.run(exe + ["run", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2
    assert "bad.yaml:6" in r.stderr and "time_limt" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run(
        exe + ["run", str(ROOT / "scenarios" / "corridor.yaml"), "--arbiter", "pasthrough"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "did you mean 'passthrough'" in r.stderr


def test_ompl_backend_end_to_end() -> None:
    text = (ROOT / "scenarios" / "cluttered_room.yaml").read_text()
    text += "planner: {backend: ompl, ompl: {planner: rrtstar, curve: dubins, time: 0.5}}\n"
    sc = scenario_from_text(text, file="ompl.yaml")
    a = run(sc, seed=1)
    assert a.record["status"] == "ok", a.record["error"]
    assert a.record["end_reason"] == "goal" and a.record["metrics"]["collision_count"] == 0
    b = run(sc, seed=1)
    np.testing.assert_array_equal(a.log.plan, b.log.plan)  # OMPL is seeded


def test_cli_exit_code_one_when_a_criterion_fails(tmp_path: Path) -> None:
    f = tmp_path / "tight.yaml"
    f.write_text((ROOT / "scenarios" / "open_room.yaml").read_text().replace("time_limit: 40", "time_limit: 3"))
    r = subprocess.run([sys.executable, "-m", "harness.cli", "run", str(f)], capture_output=True, text=True)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "Verdict: FAIL" in r.stdout and "success" in r.stdout


def test_a_realtime_episode_keeps_the_clocks_pace_after_a_wait_before_its_loop() -> None:
    # a user whose reset waits (a person getting ready at a joystick's start button): the loop must not
    # race to catch the wait up, or the person could not steer
    import time

    class SlowStart(StraightUser):
        def reset(self, scenario, rng) -> None:
            time.sleep(0.6)

    sc = scenario_from_text(WALL_ROOM, file="wall.yaml", check=False)
    sc = sc.model_copy(update={"time_limit": 1.0})
    res = run_episode(sc, SlowStart(), make_arbiter("passthrough"), seed=0, user_name="u",
                      arbiter_name="passthrough", realtime=True)
    t = res.record["timings"]
    steps = len(res.log)
    assert steps >= 9 and t["loop_s"] >= 0.9 * (steps - 1) * sc.dt, (steps, t)
