"""``check_arbiter``: verify a shared-control arbiter the way Gymnasium's checker verifies an env.

    from harness.checks import check_arbiter
    report = check_arbiter("my_lab.arbiters:VfhArbiter", "scenarios/doorway.yaml")

or ``sctest check-arbiter my_lab.arbiters:VfhArbiter --scenario scenarios/doorway.yaml``.

What it does:

1. **Closed loop.** One short episode (``steps`` control steps) of the
   scenario with a plan-following user, through the real episode loop. Every
   call is recorded; the arbiter receives *writable copies* of the
   observation's arrays, so that a mutation is caught by comparison (and
   named) instead of surfacing as a "read-only" error.
2. **Per step:** the result is a :class:`~harness.types.Command`; ``v`` and
   ``omega`` are finite and within the chair's speed limits; ``info`` is a
   mapping whose ``authority`` lies in [0, 1], ``solver_ok`` is a bool and
   ``solve_time_s`` is a finite non-negative number; neither the observation
   nor the user's command was modified; exceptions are reported with the
   step that raised them.
3. **Determinism.** A fresh instance (when the arbiter is given by name or
   class), reset and fed the recorded observations and user commands, must
   return the same commands, bit for bit (``atol`` to relax).
4. **Reset.** The used instance, reset twice, must replay the same commands
   again: ``reset`` clears every trace of the last episode and calling it
   twice is the same as once.
5. **Probe.** Recorded observations paired with extreme but valid user
   commands (full speed, full reverse, full turn) must still give finite,
   in-limit commands without exceptions.

A problem carries the check's name, the step and a message that says what
to fix. :func:`check_arbiter` raises :class:`ArbiterCheckError` listing them
all (or returns the report with ``raise_on_error=False``).
"""

from __future__ import annotations

import dataclasses
import math
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness.errors import HarnessError
from harness.scenario import Scenario
from harness.types import Command, Observation, Obstacles

#: The scenario used when none is given: a room with a box, a pillar, a
#: narrow gap and a pedestrian, so that every kind of obstacle appears.
CHECK_SCENARIO: dict[str, Any] = {
    "name": "arbiter_check",
    "description": "built-in scenario of harness.checks",
    "map": {
        "bounds": [0, 0, 7, 4],
        "boxes": [{"center": [3.5, 0.9], "size": [0.8, 1.8]}],
        "cylinders": [{"center": [2.2, 2.9], "radius": 0.3}],
        "moving": [{"path": [[5.5, 0.6], [5.5, 3.4]], "speed": 0.5, "radius": 0.25, "mode": "pingpong"}],
    },
    "start": [0.9, 1.0, 0.4],
    "goal": {"x": 6.2, "y": 2.2, "tolerance": 0.3},
    "time_limit": 30,
}

_PROBE_FRACTIONS = (0.0, 0.5, 1.0)


class ArbiterCheckError(HarnessError):
    """The arbiter failed one or more checks; ``report`` holds them all."""

    def __init__(self, report: CheckReport) -> None:
        self.report = report
        super().__init__(str(report))


@dataclass(frozen=True)
class Problem:
    """One failed check.

    Attributes:
        check: ``api``, ``type``, ``finite``, ``limits``, ``info``, ``exception``,
            ``mutation``, ``determinism``, ``reset``, ``probe`` or ``episode``.
        message: what went wrong and what would be right.
        step: the control step that showed it (``None`` when not tied to one).
    """

    check: str
    message: str
    step: int | None = None

    def __str__(self) -> str:
        where = f" (step {self.step})" if self.step is not None else ""
        return f"[{self.check}]{where} {self.message}"


@dataclass
class CheckReport:
    """The outcome of :func:`check_arbiter`."""

    arbiter: str
    scenario: str
    steps: int = 0
    problems: list[Problem] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    repeats: dict[str, int] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when no check failed (warnings allowed)."""
        return not self.problems

    def add(self, check: str, message: str, step: int | None = None) -> None:
        """Record a problem; the same check failing again is counted in ``repeats``, not repeated."""
        if any(p.check == check for p in self.problems):
            self.repeats[check] = self.repeats.get(check, 0) + 1
            return
        self.problems.append(Problem(check, message, step))

    def __str__(self) -> str:
        head = f"arbiter {self.arbiter} on {self.scenario}, {self.steps} steps: "
        if self.ok:
            lines = [head + "all checks passed"]
        else:
            lines = [head + f"{len(self.problems)} problem(s)"]
            for p in self.problems:
                more = self.repeats.get(p.check, 0)
                lines.append(f"  {p}" + (f" (and {more} more like it)" if more else ""))
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


# ---------------------------------------------------------------------------
# copies and comparisons


_OBS_ARRAYS = ("pose", "velocity", "plan", "preview", "goal", "scan", "scan_angles", "scan_origin")


def _writable_copy(obs: Observation) -> Observation:
    """The observation with every array replaced by a writable copy (other fields shared)."""
    ob = Obstacles(
        circles=np.array(obs.obstacles.circles, copy=True), boxes=np.array(obs.obstacles.boxes, copy=True)
    )
    for a in (ob.circles, ob.boxes):
        a.setflags(write=True)  # we own these copies: let a mutation happen, then catch it
    arrays = {name: np.array(getattr(obs, name), copy=True) for name in _OBS_ARRAYS}
    return dataclasses.replace(obs, obstacles=ob, **arrays)


def _frozen_copy(obs: Observation) -> Observation:
    """A private read-only copy to keep (and to replay later)."""
    out = _writable_copy(obs)
    for name in _OBS_ARRAYS:
        getattr(out, name).setflags(write=False)
    for a in (out.obstacles.circles, out.obstacles.boxes):
        a.setflags(write=False)
    return out


def _mutations(before: Observation, after: Observation) -> list[str]:
    out = []
    for name in _OBS_ARRAYS:
        a, b = getattr(before, name), getattr(after, name)
        if a.shape != b.shape or not np.array_equal(a, b, equal_nan=True):
            out.append(f"obs.{name}")
    for name in ("circles", "boxes"):
        a, b = getattr(before.obstacles, name), getattr(after.obstacles, name)
        if a.shape != b.shape or not np.array_equal(a, b, equal_nan=True):
            out.append(f"obs.obstacles.{name}")
    return out


def _user_copy(cmd: Command) -> Command:
    return Command(cmd.v, cmd.omega, dict(cmd.info) if cmd.info else {})


@dataclass
class _Call:
    step: int
    obs: Observation
    user: Command
    cmd: Command | None


class _Recorder:
    """Wraps the arbiter under test inside the episode loop and checks every call."""

    def __init__(self, arbiter: Any, report: CheckReport) -> None:
        self.arbiter = arbiter
        self.report = report
        self.calls: list[_Call] = []
        self.raised = False

    def reset(self, scenario: Scenario) -> None:
        try:
            self.arbiter.reset(scenario)
        except Exception as e:
            self.raised = True
            self.report.add("exception", f"reset() raised {type(e).__name__}: {e}{_where(e)}")
            raise

    def __call__(self, obs: Observation, user: Command) -> Command:
        keep = _frozen_copy(obs)
        given = _writable_copy(obs)
        ucopy = _user_copy(user)
        step = obs.step
        try:
            cmd = self.arbiter(given, ucopy)
        except Exception as e:
            self.raised = True
            self.calls.append(_Call(step, keep, _user_copy(user), None))
            self.report.add("exception", f"__call__ raised {type(e).__name__}: {e}{_where(e)}", step)
            raise
        changed = _mutations(keep, given)
        if changed:
            self.report.add(
                "mutation",
                f"the arbiter modified its input: {', '.join(changed)}; copy an array before changing it",
                step,
            )
        if (ucopy.v, ucopy.omega) != (user.v, user.omega) or dict(ucopy.info) != dict(user.info or {}):
            self.report.add("mutation", "the arbiter modified the user's command (its info dict)", step)
        self.calls.append(_Call(step, keep, _user_copy(user), cmd if isinstance(cmd, Command) else None))
        _check_output(cmd, obs, self.report, step, "")
        return cmd


def _where(e: BaseException) -> str:
    tb = traceback.extract_tb(e.__traceback__)
    if not tb:
        return ""
    last = tb[-1]
    return f" (at {Path(last.filename).name}:{last.lineno} in {last.name})"


def _check_output(cmd: Any, obs: Observation, report: CheckReport, step: int, tag: str) -> bool:
    """Check one returned command; returns False when it is unusable."""
    check = "probe" if tag else None
    if not isinstance(cmd, Command):
        report.add(
            check or "type", f"{tag}returned {type(cmd).__name__}, expected harness.types.Command", step
        )
        return False
    prof = obs.profile
    if not (math.isfinite(cmd.v) and math.isfinite(cmd.omega)):
        report.add(
            check or "finite", f"{tag}returned a non-finite command: v={cmd.v}, omega={cmd.omega}", step
        )
        return False
    eps = 1e-9
    if not (prof.v_min - eps <= cmd.v <= prof.v_max + eps):
        report.add(
            check or "limits",
            f"{tag}v={cmd.v:.6g} m/s is outside the chair's limits [{prof.v_min}, {prof.v_max}]",
            step,
        )
    if abs(cmd.omega) > prof.omega_max + eps:
        report.add(
            check or "limits",
            f"{tag}omega={cmd.omega:.6g} rad/s is outside the chair's limits "
            f"[-{prof.omega_max}, {prof.omega_max}]",
            step,
        )
    info = cmd.info
    if info is None or not isinstance(info, Mapping):
        report.add(check or "info", f"{tag}info is {type(info).__name__}, expected a mapping", step)
        return True
    if "authority" in info:
        a = info["authority"]
        try:
            af = float(a)
        except (TypeError, ValueError):
            af = math.nan
        if not (0.0 <= af <= 1.0):
            report.add(check or "info", f"{tag}info['authority']={a!r} is not a number in [0, 1]", step)
    if "solver_ok" in info and not isinstance(info["solver_ok"], bool | np.bool_):
        report.add(check or "info", f"{tag}info['solver_ok']={info['solver_ok']!r} is not a bool", step)
    if "solve_time_s" in info:
        s = info["solve_time_s"]
        try:
            sf = float(s)
        except (TypeError, ValueError):
            sf = math.nan
        if not (math.isfinite(sf) and sf >= 0):
            report.add(
                check or "info", f"{tag}info['solve_time_s']={s!r} is not a finite number >= 0 [s]", step
            )
    return True


def _same(a: Command | None, b: Any, atol: float) -> bool:
    if a is None or not isinstance(b, Command):
        return a is None and not isinstance(b, Command)
    x = np.array([a.v, a.omega], dtype=float)
    y = np.array([b.v, b.omega], dtype=float)
    if atol == 0.0:
        return bool(np.array_equal(x, y, equal_nan=True))
    return bool(np.allclose(x, y, rtol=0.0, atol=atol, equal_nan=True))


def _replay(arbiter: Any, calls: list[_Call], atol: float) -> tuple[int | None, str]:
    """Feed the recorded calls; the first step whose command differs, and how."""
    for c in calls:
        if c.cmd is None:
            break
        try:
            out = arbiter(_writable_copy(c.obs), _user_copy(c.user))
        except Exception as e:
            return c.step, f"raised {type(e).__name__}: {e}"
        if not _same(c.cmd, out, atol):
            got = f"({out.v!r}, {out.omega!r})" if isinstance(out, Command) else type(out).__name__
            return c.step, f"expected ({c.cmd.v!r}, {c.cmd.omega!r}), got {got}"
    return None, ""


# ---------------------------------------------------------------------------
# the checker


def _resolve_scenario(scenario: Scenario | str | Path | None) -> Scenario:
    from harness.scenario import load_scenario

    if scenario is None:
        return Scenario.model_validate(CHECK_SCENARIO)
    if isinstance(scenario, Scenario):
        return scenario
    return load_scenario(scenario)


def _resolve_arbiter(
    arbiter: Any, params: Mapping[str, Any] | None
) -> tuple[Any, Callable[[], Any] | None, str]:
    """``(instance, factory or None, label)`` for a name, a class/factory or an instance."""
    from harness import registry

    if isinstance(arbiter, str):

        def factory() -> Any:
            return registry.make_arbiter(arbiter, params)

        return factory(), factory, arbiter
    if isinstance(arbiter, type):

        def factory() -> Any:
            return registry.build(arbiter, params, where=arbiter.__name__)

        return factory(), factory, f"{arbiter.__module__}:{arbiter.__qualname__}"
    if params:
        raise HarnessError(
            "params are only used when the arbiter is given by name or class, not as an instance"
        )
    return arbiter, None, f"{type(arbiter).__module__}:{type(arbiter).__qualname__} instance"


def check_arbiter(
    arbiter: Any,
    scenario: Scenario | str | Path | None = None,
    *,
    params: Mapping[str, Any] | None = None,
    user: str = "planner",
    steps: int = 100,
    seed: int = 0,
    atol: float = 0.0,
    probe: bool = True,
    raise_on_error: bool = True,
) -> CheckReport:
    """Check an arbiter against the plug-in contract.

    Args:
        arbiter: a registered name or import string (``"cbf_qp"``,
            ``"my_lab.arbiters:VfhArbiter"``), a class (built with its
            ``Config`` from ``params``), or an instance (then determinism is
            checked by resetting the same instance).
        scenario: a :class:`~harness.scenario.Scenario`, a YAML path, or
            ``None`` for the built-in :data:`CHECK_SCENARIO`.
        params: the arbiter's parameters (by name or class only).
        user: the simulated user driving the episode (a registered name).
        steps: control steps of the closed-loop episode.
        seed: the episode seed.
        atol: tolerance of the determinism comparison [m/s, rad/s]; 0 is bit for bit.
        probe: also feed extreme but valid user commands.
        raise_on_error: raise :class:`ArbiterCheckError` when a check fails.

    Returns:
        the :class:`CheckReport` (also when it has problems, with ``raise_on_error=False``).
    """
    from harness.episode import run_episode
    from harness.registry import make_user

    sc = _resolve_scenario(scenario)
    inst, factory, label = _resolve_arbiter(arbiter, params)
    report = CheckReport(arbiter=label, scenario=sc.source or sc.name)
    for attr in ("reset", "__call__"):
        if not callable(getattr(inst, attr, None)):
            report.add(
                "api",
                f"the arbiter has no {attr}(); an arbiter needs reset(scenario) and __call__(obs, user)",
            )
    if report.problems:
        return _finish(report, raise_on_error)
    if factory is not None and not hasattr(type(inst), "Config"):
        report.warnings.append(
            "no pydantic Config model: parameters are passed as keyword arguments, unvalidated"
        )

    short = sc.model_copy(update={"time_limit": steps * sc.dt})
    short._source = sc.source
    rec = _Recorder(inst, report)
    res = run_episode(short, make_user(user), rec, seed=seed, user_name=user, arbiter_name="checked")
    report.steps = len(rec.calls)
    err = res.record.get("error")
    if err and not rec.raised and err.get("phase") not in ("arbiter", "arbiter.reset"):
        report.add(
            "episode", f"the episode failed outside the arbiter ({err.get('phase')}): {err.get('message')}"
        )
    calls = [c for c in rec.calls if c.cmd is not None]
    if not calls:
        return _finish(report, raise_on_error)
    if not any("authority" in (c.cmd.info or {}) for c in calls if c.cmd is not None):
        report.warnings.append("info never reports 'authority' (the robot's share in [0, 1])")

    # determinism: a fresh instance replays the episode
    if factory is not None:
        try:
            fresh = factory()
            fresh.reset(short)
            step, how = _replay(fresh, rec.calls, atol)
            if step is not None:
                report.add(
                    "determinism",
                    f"a fresh instance fed the same observations returned a different command: {how}; "
                    "draw randomness from a seeded generator and keep no global state",
                    step,
                )
        except Exception as e:
            report.add("determinism", f"could not build or reset a second instance: {type(e).__name__}: {e}")

    # reset: the used instance, reset twice, replays the episode
    try:
        inst.reset(short)
        inst.reset(short)
        step, how = _replay(inst, rec.calls, atol)
        if step is not None:
            report.add(
                "reset",
                f"after reset() (called twice) the same inputs gave a different command: {how}; "
                "reset must clear all per-episode state (warm starts, filters, counters) and be idempotent",
                step,
            )
    except Exception as e:
        report.add("reset", f"reset() raised {type(e).__name__}: {e}{_where(e)}")

    if probe:
        _probe(inst, short, calls, report)
    return _finish(report, raise_on_error)


def _probe(inst: Any, sc: Scenario, calls: list[_Call], report: CheckReport) -> None:
    prof = sc.chair
    extremes = [
        (prof.v_max, 0.0),
        (prof.v_min, 0.0),
        (0.0, prof.omega_max),
        (0.0, -prof.omega_max),
        (prof.v_max, prof.omega_max),
        (prof.v_max, -prof.omega_max),
        (0.0, 0.0),
    ]
    try:
        inst.reset(sc)
    except Exception as e:
        report.add("probe", f"reset() raised {type(e).__name__}: {e}")
        return
    idx = sorted({min(len(calls) - 1, int(f * (len(calls) - 1))) for f in _PROBE_FRACTIONS})
    for i in idx:
        c = calls[i]
        for v, w in extremes:
            u = Command(v, w)
            try:
                out = inst(_writable_copy(c.obs), u)
            except Exception as e:
                report.add(
                    "probe",
                    f"with the user command ({v}, {w}) __call__ raised {type(e).__name__}: {e}",
                    c.step,
                )
                continue
            _check_output(out, c.obs, report, c.step, f"with the user command ({v}, {w}) ")


def _finish(report: CheckReport, raise_on_error: bool) -> CheckReport:
    if raise_on_error and not report.ok:
        raise ArbiterCheckError(report)
    return report


# ---------------------------------------------------------------------------
# command line: sctest check-arbiter


def add_cli(subparsers: Any) -> None:
    """Add ``sctest check-arbiter`` to the CLI's subparsers."""
    p = subparsers.add_parser("check-arbiter", help="check an arbiter against the plug-in contract")
    p.add_argument("arbiter", help="registered name or import string (pkg.module:Class)")
    p.add_argument("--scenario", help="scenario YAML (default: a built-in room with every obstacle kind)")
    p.add_argument(
        "--arbiter-param",
        action="append",
        metavar="KEY=VALUE",
        help="arbiter parameter, the value in YAML (repeatable; robot.cruise=0.5 sets a nested one)",
    )
    p.add_argument("--user", default="planner", help="user driving the episode (default: planner)")
    p.add_argument("--steps", type=int, default=100, help="control steps of the episode (default 100)")
    p.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    p.add_argument("--no-probe", action="store_true", help="skip the extreme-command probe")
    p.set_defaults(func=cmd_check_arbiter)


def cmd_check_arbiter(args: Any) -> int:
    """Run the checker and print its report; exit code 0 when every check passed, 1 otherwise."""
    from harness.cli import EXIT_FAIL, EXIT_PASS, _parse_params

    params = _parse_params(args.arbiter_param, "--arbiter-param")
    report = check_arbiter(
        args.arbiter,
        args.scenario,
        params=params,
        user=args.user,
        steps=args.steps,
        seed=args.seed,
        probe=not args.no_probe,
        raise_on_error=False,
    )
    print(report)
    return EXIT_PASS if report.ok else EXIT_FAIL


__all__ = ["CHECK_SCENARIO", "ArbiterCheckError", "CheckReport", "Problem", "add_cli", "check_arbiter"]
