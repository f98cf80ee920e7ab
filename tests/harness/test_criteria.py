"""Pass/fail criteria on metric dicts, and their table."""

from __future__ import annotations

import json

import pytest

from harness.criteria import CriterionResult, evaluate, format_table, format_value, to_dict
from harness.metrics import METRIC_NAMES
from harness.scenario import Criterion


def metrics(**kw):
    base = {k: 0.0 for k in METRIC_NAMES}
    base.update(success=True, collision_count=0, stuck=False, timed_out=False, intent_reversals=0)
    base.update(kw)
    return base


def test_all_pass():
    crit = [
        Criterion(metric="success", equals=True),
        Criterion(metric="collision_count", max=0),
        Criterion(metric="min_clearance", min=0.05),
    ]
    verdict, results = evaluate(crit, metrics(min_clearance=0.12))
    assert verdict is True
    assert [r.passed for r in results] == [True, True, True]
    assert [r.expected for r in results] == ["== True", "<= 0", ">= 0.05"]
    assert all(r.reason == "" for r in results)


def test_fail_with_reason():
    crit = [Criterion(metric="collision_count", max=0), Criterion(metric="success", equals=True)]
    verdict, results = evaluate(crit, metrics(collision_count=2))
    assert verdict is False
    r = results[0]
    assert isinstance(r, CriterionResult)
    assert not r.passed and r.actual == 2
    assert r.reason == "collision_count = 2, expected <= 0"
    assert results[1].passed


def test_min_bound_reason_has_units():
    _, [r] = evaluate([Criterion(metric="min_clearance", min=0.1)], metrics(min_clearance=0.0432))
    assert not r.passed
    assert r.reason == "min_clearance = 0.0432 m, expected >= 0.1 m"


def test_none_metric_fails_with_reason():
    crit = [Criterion(metric="time_to_goal", max=30)]
    verdict, [r] = evaluate(crit, metrics(time_to_goal=None, duration=60.0))
    assert verdict is False
    assert r.actual is None and not r.passed
    assert r.reason.startswith("time_to_goal undefined: the goal was not reached")


def test_missing_metric_fails():
    class Fake:
        metric = "not_there"
        equals = None
        max = 1.0
        min = None

    verdict, [r] = evaluate([Fake()], metrics())
    assert not verdict and "not computed" in r.reason


def test_equals_float_and_bool():
    _, [a, b, c] = evaluate(
        [
            Criterion(metric="spl", equals=0.5),
            Criterion(metric="stuck", equals=False),
            Criterion(metric="timed_out", equals=False),
        ],
        metrics(spl=0.5 + 1e-12, stuck=False, timed_out=True),
    )
    assert a.passed and b.passed and not c.passed
    assert c.reason == "timed_out = True, expected == False"


def test_no_criteria_passes():
    assert evaluate([], metrics()) == (True, [])


def test_table_lists_every_criterion_and_verdict():
    crit = [
        Criterion(metric="success", equals=True),
        Criterion(metric="collision_count", max=0),
        Criterion(metric="time_to_goal", max=30),
        Criterion(metric="jerk_rms", max=2.5),
    ]
    verdict, results = evaluate(
        crit, metrics(success=False, collision_count=3, time_to_goal=None, jerk_rms=1.23456)
    )
    text = format_table(results, verdict)
    lines = text.splitlines()
    assert lines[0].split() == ["Criterion", "Expected", "Actual", "Result"]
    for c in crit:
        assert any(line.startswith(c.metric) for line in lines)
    assert "Verdict: FAIL" in text
    for r in results:
        if not r.passed:
            assert r.reason in text
    assert "1.23 m/s^3" in text and "<= 2.5 m/s^3" in text
    # Aligned: every table row's "Result" cell starts in the same column.
    col = lines[0].index("Result")
    for line in lines[2:6]:
        assert line[col : col + 4] in ("PASS", "FAIL")
    ok_text = format_table(*reversed(evaluate(crit[:2], metrics())))
    assert "Verdict: PASS" in ok_text and "  - " not in ok_text
    assert "Verdict: ERROR" in format_table(results, "error")


def test_to_dict_is_json():
    verdict, results = evaluate(
        [Criterion(metric="collision_count", max=0)], metrics(collision_count=1)
    )
    d = to_dict(verdict, results)
    assert d["verdict"] is False
    assert d["criteria"][0]["metric"] == "collision_count"
    json.dumps(d)


@pytest.mark.parametrize(
    "x, s",
    [
        (None, "undefined"),
        (True, "True"),
        (3, "3"),
        (0.0, "0"),
        (12.345, "12.3"),
        (0.05, "0.0500"),
        (1234.5, "1234"),
        (1.5e-5, "1.5e-05"),
        (float("inf"), "inf"),
    ],
)
def test_format_value(x, s):
    assert format_value(x) == s
