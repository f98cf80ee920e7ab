"""The ``sctest run`` command line: parameters, bad input, exit codes, output directory."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from harness.cli import EXIT_USAGE, _parse_params, main
from harness.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
DOORWAY = str(ROOT / "scenarios" / "doorway.yaml")


def test_params_are_yaml_and_dotted_keys_nest_and_merge() -> None:
    items = ["alpha=0.5", "robot.cruise=0.5", "robot={k_turn: 2.0}", "robot.lookahead=0.6", "mode=fixed"]
    assert _parse_params(items, "--arbiter-param") == {
        "alpha": 0.5,
        "robot": {"cruise": 0.5, "k_turn": 2.0, "lookahead": 0.6},
        "mode": "fixed",
    }
    assert _parse_params(["tremor.band=[4.0, 4.4]"], "--user-param") == {"tremor": {"band": [4.0, 4.4]}}
    with pytest.raises(ConfigError, match="robot is already set to 1, not a mapping"):
        _parse_params(["robot=1", "robot.cruise=0.5"], "--arbiter-param")
    with pytest.raises(ConfigError, match="is not KEY=VALUE"):
        _parse_params(["robot..cruise=0.5"], "--arbiter-param")


def test_dotted_arbiter_param_sets_the_nested_parameter(capsys) -> None:
    from harness.registry import make_arbiter

    params = _parse_params(["robot.cruise=0.5"], "--arbiter-param")
    assert make_arbiter("blend", params).config.robot.cruise == 0.5
    assert main(["run", DOORWAY, "--arbiter", "blend", "--arbiter-param", "robot.cruis=0.5"]) == EXIT_USAGE
    assert "did you mean 'cruise'?" in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--user-param", "--arbiter-param"])
def test_malformed_yaml_value_names_the_flag_and_the_value(flag: str, capsys) -> None:
    assert main(["run", DOORWAY, flag, "tremor={band: [4.0"]) == EXIT_USAGE
    err = capsys.readouterr().err
    head = f"sctest: error: {flag}: 'tremor={{band: [4.0': the value '{{band: [4.0' is not valid YAML"
    assert err.startswith(head), err
    assert "Traceback" not in err and "expected a YAML value" in err


def test_user_unfit_for_the_scenario_is_bad_input_before_the_episode(tmp_path: Path, capsys) -> None:
    """A tremor band above the 5 Hz Nyquist frequency of a 10 Hz scenario: exit 2, no verdict, no record."""
    argv = ["run", DOORWAY, "--user", "synthetic:tremor", "--user-param", "band=[4.0, 6.0]"]
    assert main(argv + ["--out", str(tmp_path)]) == EXIT_USAGE
    out, err = capsys.readouterr()
    assert "Verdict" not in out and "Criterion" not in out
    assert "tremor.band" in err and "Nyquist frequency 5 Hz" in err and "Traceback" not in err
    assert not (tmp_path / "results.jsonl").exists()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the X display check is Linux's")
def test_gui_without_a_display_is_bad_input_with_a_way_out(monkeypatch, capsys) -> None:
    from harness.errors import HarnessError
    from harness.scenario import load_scenario
    from harness.world import World

    monkeypatch.setenv("DISPLAY", "")
    assert main(["run", DOORWAY, "--gui"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "--gui: no display" in err and "DISPLAY is not set" in err and "run without --gui" in err
    with pytest.raises(HarnessError, match="no display"):  # not pybullet ending the process
        World(load_scenario(DOORWAY), rng=np.random.default_rng(0), gui=True)
    # a local display that no X server serves is caught too; a remote one is left to pybullet
    from harness.world import gui_unavailable

    monkeypatch.setenv("DISPLAY", ":4711")
    assert "DISPLAY is ':4711' but no X server listens there" in gui_unavailable()
    assert main(["run", DOORWAY, "--gui"]) == EXIT_USAGE and "no X server" in capsys.readouterr().err
    monkeypatch.setenv("DISPLAY", "otherhost:0")
    assert gui_unavailable() is None


class Boom:
    """Test double: an arbiter that raises at step 3."""

    def reset(self, scenario) -> None:
        pass

    def __call__(self, obs, user):
        if obs.step == 3:
            raise RuntimeError("boom")
        return user


def test_errored_episode_prints_verdict_error_and_exits_3(capsys) -> None:
    assert main(["run", DOORWAY, "--arbiter", f"{__name__}:Boom"]) == 3
    out, err = capsys.readouterr()
    assert "Verdict: ERROR" in out and "Verdict: FAIL" not in out
    assert "RuntimeError" in err and "boom" in err


def test_run_help_shows_the_defaults(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: passthrough)" in text and "(default: planner)" in text


def test_running_again_into_the_same_out_keeps_the_first_runs_step_log(tmp_path: Path, capsys) -> None:
    from harness.results import read_results
    from harness.stats import cells_from_records

    argv = ["run", DOORWAY, "--arbiter", "blend", "--arbiter-param", "mode=fixed", "--out", str(tmp_path)]
    assert main(argv + ["--arbiter-param", "alpha=0.0"]) == 0
    first = read_results(tmp_path)[0]
    first_log = (tmp_path / first["steplog"]).read_bytes()
    (tmp_path / first["steplog"]).touch()  # the second run must not write over it
    assert main(argv + ["--arbiter-param", "alpha=0.0"]) == 0
    assert "already held" in capsys.readouterr().out
    a, b = read_results(tmp_path)
    assert a == first and b["episode_id"] == first["episode_id"] + "-2"
    assert (tmp_path / a["steplog"]).read_bytes() == first_log and a["steplog"] != b["steplog"]
    # other parameters: another episode, named as a suite names it, so that a report keeps them apart
    assert main(argv + ["--arbiter-param", "alpha=1.0"]) in (0, 1)
    c = read_results(tmp_path)[2]
    assert c["episode_id"] != first["episode_id"] and "already held" not in capsys.readouterr().out
    labels = ['blend(alpha=0.0,mode="fixed")', 'blend(alpha=1.0,mode="fixed")']
    assert [r["arbiter"] for r in (a, c)] == labels
    assert a["user"] == "planner" and len(cells_from_records([a, b, c])) == 2


def test_a_run_is_the_episode_a_batch_runs_for_that_label_and_seed(tmp_path) -> None:
    from harness.batch import run_suite
    from harness.results import read_results
    from harness.stats import TIMING_METRICS

    argv = ["run", DOORWAY, "--user", "synthetic:tremor", "--user-param", "band=[3.0, 3.5]", "--arbiter",
            "blend", "--arbiter-param", "alpha=0.3", "--seed", "2", "--out", str(tmp_path / "run")]
    assert main(argv) in (0, 1)
    suite = tmp_path / "s.yaml"
    suite.write_text(f"name: s\nscenarios: [{DOORWAY}]\n"
                     "users: [{name: synthetic:tremor, params: {band: [3.0, 3.5]}}]\n"
                     "arbiters: [{name: blend, params: {alpha: 0.3}}]\nseeds: [2]\n")
    run_suite(suite, tmp_path / "batch", executor="serial", progress=False)
    (r,), (b,) = read_results(tmp_path / "run"), read_results(tmp_path / "batch")
    assert (r["user"], r["arbiter"]) == (b["user"], b["arbiter"]) == ("synthetic:tremor(band=[3.0, 3.5])",
                                                                    "blend(alpha=0.3)")
    same = {k: v for k, v in r["metrics"].items() if k not in TIMING_METRICS}
    assert same == {k: v for k, v in b["metrics"].items() if k not in TIMING_METRICS}


def test_json_output_is_strict_json_like_results_jsonl(monkeypatch, capsys) -> None:
    import json
    import math

    import harness.metrics

    real = harness.metrics.compute_metrics

    def with_inf(*a, **kw):  # as for a step log whose clearance entries are all inf
        return {**real(*a, **kw), "min_clearance": math.inf, "mean_clearance": math.inf}

    monkeypatch.setattr(harness.metrics, "compute_metrics", with_inf)
    main(["run", DOORWAY, "--json"])

    def refuse(name: str):
        raise AssertionError(f"non-strict JSON constant {name}")

    rec = json.loads(capsys.readouterr().out, parse_constant=refuse)
    assert rec["metrics"]["min_clearance"] is None and rec["metrics"]["mean_clearance"] is None


def test_validate_lists_every_schema_error_of_a_file_each_with_its_line(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: bad\nmap:\n  bounds: [0, 0, 8, 5]\n  cylinders:\n"
        "    - {center: [3, 3], radious: 0.3, height: 1}\n"
        "start: [1.2, 3.5, -0.4]\ngoal: {x: 6.8, y: 2.0, tolerance: 0.3}\ntime_limt: 30\n"
    )
    assert main(["validate", str(bad)]) == EXIT_USAGE
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"FAIL  {bad}:5 map.cylinders[0].radious: unknown key 'radious'")
    assert out[0].endswith("(and 2 more error(s))") and len(out) == 3
    typo = f"{bad}:8 time_limt: unknown key 'time_limt'; did you mean 'time_limit'?"
    assert any(typo in x for x in out[1:])
    assert any(f"{bad}:5 map.cylinders[0].radius: required field is missing" in x for x in out[1:])
