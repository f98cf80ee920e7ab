"""Pass/fail criteria: evaluate a scenario's criteria on an episode's metrics.

A criterion (:class:`harness.scenario.Criterion`) bounds one metric:
``{metric: collision_count, max: 0}`` passes when the metric is ``<= 0``,
``min`` when it is ``>=``, ``equals`` when it is equal (floats within 1e-9).
A metric that is undefined (``None``, e.g. ``time_to_goal`` when the goal
was not reached) fails every criterion on it, with the reason.

:func:`format_table` renders the results as a plain-text table in the style
of CARLA ScenarioRunner's criteria summary::

    Criterion        Expected   Actual   Result
    ---------------  ---------  -------  ------
    success          == True    True     PASS
    collision_count  <= 0       2        FAIL

    Verdict: FAIL
      - collision_count = 2, expected <= 0
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from harness.metrics import METRIC_UNITS, UNDEFINED_REASONS

#: Absolute and relative tolerance of a float ``equals`` criterion.
EQUALS_TOL = 1e-9

_UNITLESS = {"1", "bool", "count", ""}


@dataclass
class CriterionResult:
    """The outcome of one criterion.

    Attributes:
        name: display name (the metric name unless the criterion has a ``name``).
        metric: the metric it bounds.
        expected: the bound as text: ``"<= 0"``, ``">= 0.05"``, ``"== True"``.
        actual: the metric's value (``None`` when undefined or not computed).
        passed: whether the bound holds.
        reason: empty on pass, else one sentence saying why it failed.
    """

    name: str
    metric: str
    expected: str
    actual: float | bool | None
    passed: bool
    reason: str

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of the fields."""
        return asdict(self)


def format_value(x: Any) -> str:
    """A metric value for display: bools and ints as they are, floats to 3 significant digits.

    Floats between 1e-3 and 1e6 in magnitude are written without an exponent
    (never dropping integer digits: 1234.5 -> ``1234``); ``None`` is ``undefined``.
    """
    if x is None:
        return "undefined"
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, int):
        return str(x)
    try:
        f = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(f):
        return str(f)
    if f == 0:
        return "0"
    a = abs(f)
    if 1e-3 <= a < 1e6:
        decimals = max(0, 2 - math.floor(math.log10(a)))
        return f"{f:.{decimals}f}"
    return f"{f:.3g}"


def _fmt_bound(x: Any) -> str:
    if isinstance(x, bool):
        return str(x)
    f = float(x)
    if f.is_integer() and abs(f) < 1e15:
        return str(int(f))
    return f"{f:g}"


def _unit(metric: str) -> str:
    u = METRIC_UNITS.get(metric, "")
    return "" if u in _UNITLESS else u


def _with_unit(text: str, metric: str, value: Any = 0.0) -> str:
    u = _unit(metric)
    if not u or value is None or isinstance(value, bool):
        return text
    return f"{text} {u}"


def _bound(criterion: Any) -> tuple[str, Any]:
    """``(operator, bound)`` of a criterion."""
    if getattr(criterion, "equals", None) is not None:
        return "==", criterion.equals
    if getattr(criterion, "max", None) is not None:
        return "<=", criterion.max
    if getattr(criterion, "min", None) is not None:
        return ">=", criterion.min
    raise ValueError(f"criterion on {criterion.metric!r} has no bound")


def _check(op: str, actual: Any, bound: Any) -> bool:
    if op == "==":
        if isinstance(bound, bool) or isinstance(actual, bool):
            return bool(actual == bound)
        return math.isclose(float(actual), float(bound), rel_tol=EQUALS_TOL, abs_tol=EQUALS_TOL)
    a = float(actual)
    if math.isnan(a):
        return False
    return a <= float(bound) if op == "<=" else a >= float(bound)


def evaluate_one(criterion: Any, metrics: Mapping[str, Any]) -> CriterionResult:
    """Evaluate one criterion on a metrics dict."""
    metric = criterion.metric
    name = getattr(criterion, "name", None) or metric
    op, bound = _bound(criterion)
    expected = f"{op} {_fmt_bound(bound)}"
    expected_u = _with_unit(expected, metric, bound)
    if metric not in metrics:
        return CriterionResult(
            name,
            metric,
            expected,
            None,
            False,
            f"{metric} was not computed for this episode (expected {expected_u})",
        )
    actual = metrics[metric]
    if actual is None or (isinstance(actual, float) and math.isnan(actual)):
        why = UNDEFINED_REASONS.get(metric, "it could not be computed for this episode")
        if metrics.get("duration") == 0:
            why = "the episode recorded no steps"
        return CriterionResult(
            name,
            metric,
            expected,
            None,
            False,
            f"{metric} undefined: {why} (expected {expected_u})",
        )
    passed = _check(op, actual, bound)
    reason = ""
    if not passed:
        reason = f"{metric} = {_with_unit(format_value(actual), metric, actual)}, expected {expected_u}"
    return CriterionResult(name, metric, expected, actual, passed, reason)


def evaluate(criteria: Iterable[Any], metrics: Mapping[str, Any]) -> tuple[bool, list[CriterionResult]]:
    """Evaluate every criterion; the verdict passes when all do (and when there are none).

    Args:
        criteria: :class:`harness.scenario.Criterion` objects (anything with
            ``metric`` and one of ``equals``/``max``/``min``).
        metrics: the episode's metrics, as from :func:`harness.metrics.compute_metrics`.

    Returns:
        ``(verdict, results)``, one result per criterion, in order.
    """
    results = [evaluate_one(c, metrics) for c in criteria]
    return all(r.passed for r in results), results


def format_table(results: Sequence[CriterionResult], verdict: bool | str) -> str:
    """A plain-text criteria table, the verdict and the reason for every failure.

    ``verdict`` is a bool (passed) or a record's verdict, ``"pass"``,
    ``"fail"`` or ``"error"`` (an episode that errored: ``Verdict: ERROR``).
    """
    if isinstance(verdict, bool):
        verdict = "pass" if verdict else "fail"
    header = ("Criterion", "Expected", "Actual", "Result")
    rows = [
        (
            r.name,
            _with_unit(r.expected, r.metric),
            _with_unit(format_value(r.actual), r.metric, r.actual),
            "PASS" if r.passed else "FAIL",
        )
        for r in results
    ]
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(4)]

    def line(cells: Sequence[str]) -> str:
        return "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()

    out = [line(header), line(["-" * w for w in widths])]
    out += [line(row) for row in rows]
    out.append("")
    out.append(f"Verdict: {verdict.upper()}")
    out += [f"  - {r.reason}" for r in results if not r.passed]
    return "\n".join(out)


def to_dict(verdict: bool, results: Sequence[CriterionResult]) -> dict[str, Any]:
    """JSON-ready form: ``{"verdict": bool, "criteria": [result dicts]}``."""
    return {"verdict": bool(verdict), "criteria": [r.to_dict() for r in results]}


__all__ = [
    "CriterionResult",
    "evaluate",
    "evaluate_one",
    "format_table",
    "format_value",
    "to_dict",
]
