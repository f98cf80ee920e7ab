"""Episode metrics computed from a :class:`harness.steplog.StepLog`.

Every definition (formula, unit, where it comes from) is in ``docs/metrics.md``;
this module is its vectorised implementation. :func:`compute_metrics` returns
exactly the keys of :data:`METRIC_NAMES`, as plain Python scalars (``bool``,
``int``, ``float`` or ``None`` where a metric is undefined for the episode).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from harness.chair import ChairProfile
    from harness.steplog import StepLog

#: Every metric name a criterion may refer to, with its unit.
METRIC_UNITS: dict[str, str] = {
    "success": "bool",
    "time_to_goal": "s",
    "duration": "s",
    "path_length": "m",
    "spl": "1",
    "route_completion": "1",
    "final_goal_distance": "m",
    "collision_count": "count",
    "contact_time": "s",
    "min_clearance": "m",
    "mean_clearance": "m",
    "time_in_danger": "s",
    "min_ttc": "s",
    "jerk_rms": "m/s^3",
    "jerk_max": "m/s^3",
    "angular_accel_rms": "rad/s^2",
    "stall_time": "s",
    "mean_intervention": "1",
    "override_fraction": "1",
    "intent_reversals": "count",
    "mean_authority": "1",
    "solve_time_mean": "s",
    "solve_time_p99": "s",
    "solve_time_max": "s",
    "solver_failures": "count",
    "stuck": "bool",
    "timed_out": "bool",
    "mean_speed": "m/s",
}
METRIC_NAMES: list[str] = list(METRIC_UNITS)

#: Metrics that measure wall-clock time: they differ between runs of the same
#: seed and are excluded from determinism comparisons.
TIMING_METRICS: frozenset[str] = frozenset({"solve_time_mean", "solve_time_p99", "solve_time_max"})


def deterministic(metrics: dict) -> dict:
    """The metrics that the same seed must reproduce exactly (all but wall-clock timings)."""
    return {k: v for k, v in metrics.items() if k not in TIMING_METRICS}


#: Why a metric can be ``None`` (undefined) for an episode; criteria quote it.
UNDEFINED_REASONS: dict[str, str] = {
    "time_to_goal": "the goal was not reached",
    "final_goal_distance": "the episode recorded no steps",
    "min_clearance": "the episode recorded no steps",
    "mean_clearance": "the episode recorded no steps",
    "min_ttc": "the chair never moved faster than the stall speed with an obstacle in range ahead",
    "jerk_rms": "fewer than 3 steps were recorded",
    "jerk_max": "fewer than 3 steps were recorded",
    "angular_accel_rms": "fewer than 2 steps were recorded",
    "mean_intervention": "the episode recorded no steps",
    "mean_authority": "the arbiter reported no authority",
    "solve_time_mean": "no solve times were recorded",
    "solve_time_p99": "no solve times were recorded",
    "solve_time_max": "no solve times were recorded",
    "mean_speed": "the episode recorded no steps",
}

#: Turn rate below which a slow chair counts as stalled [rad/s].
STALL_OMEGA = 0.05
#: Dead band for intent reversals, as a fraction of the axis limit.
REVERSAL_DEADBAND = 0.05

_default_profile: ChairProfile | None = None


def _profile(profile: ChairProfile | None) -> ChairProfile:
    global _default_profile
    if profile is not None:
        return profile
    if _default_profile is None:
        from harness.chair import ChairProfile

        _default_profile = ChairProfile()
    return _default_profile


def _num(x: Any) -> float | None:
    """A Python float, or None for NaN (``inf`` is kept)."""
    x = float(x)
    return None if math.isnan(x) else x


def _rms(x: np.ndarray) -> float | None:
    if x.size == 0:
        return None
    return _num(np.sqrt(np.mean(x * x)))


def _absmax(x: np.ndarray) -> float | None:
    if x.size == 0:
        return None
    return _num(np.max(np.abs(x)))


def count_collisions(contact: np.ndarray, debounce_steps: int = 2) -> int:
    """Number of debounced contact onsets.

    The first contact step is an onset; a later contact step is a new onset
    only when at least ``debounce_steps`` non-contact steps separate it from
    the previous contact step. ``debounce_steps=1`` counts every rising edge.
    """
    if debounce_steps < 1:
        raise ValueError(f"debounce_steps must be >= 1, got {debounce_steps}")
    idx = np.flatnonzero(np.asarray(contact, dtype=bool))
    if idx.size == 0:
        return 0
    gaps = np.diff(idx) - 1  # non-contact steps between consecutive contact steps
    return 1 + int(np.count_nonzero(gaps >= debounce_steps))


def path_length(pose: np.ndarray, final_pose: np.ndarray | None = None) -> float:
    """Length of the polyline through the positions of ``pose`` (then ``final_pose``) [m]."""
    xy = np.asarray(pose, dtype=float)[:, :2]
    if final_pose is not None:
        xy = np.concatenate([xy, np.asarray(final_pose, dtype=float)[None, :2]])
    if xy.shape[0] < 2:
        return 0.0
    d = np.diff(xy, axis=0)
    return float(np.sum(np.hypot(d[:, 0], d[:, 1])))


def compute_metrics(
    log: StepLog,
    *,
    optimal_length: float,
    profile: ChairProfile | None = None,
    danger_clearance: float = 0.2,
    override_threshold: float = 0.05,
    stall_speed: float = 0.05,
    debounce_steps: int = 2,
    goal: Any = None,
) -> dict[str, float | int | bool | None]:
    """Every metric of one episode (definitions in ``docs/metrics.md``).

    Args:
        log: the episode's step log.
        optimal_length: length of the shortest feasible path from start to
            goal [m] (the planner's path from the start pose), for SPL.
        profile: the chair's limits, which normalise the control-authority
            metrics; default :class:`~harness.chair.ChairProfile`.
        danger_clearance: clearance below which a step is "in danger" [m].
        override_threshold: normalised command difference above which a step
            counts as overridden (fraction of the axis limit).
        stall_speed: speed below which the chair is stalled and TTC is not
            computed [m/s].
        debounce_steps: non-contact steps needed between two contacts for
            the second to count as a new collision (>= 1).
        goal: optional goal position ``(x, y[, theta])``; when given (or when
            the log has a ``goal`` attribute) the final goal distance is
            measured from ``log.final_pose``, otherwise it is the last
            recorded ``goal_distance``.

    Returns:
        A dict with exactly the keys of :data:`METRIC_NAMES`; values are
        ``bool``, ``int``, ``float`` or ``None`` (undefined, see
        :data:`UNDEFINED_REASONS`). ``min_clearance`` and ``mean_clearance``
        are at most :data:`harness.world.CLEARANCE_RANGE` (3 m) for a log
        the world recorded (it records 3 m when nothing is nearer); ``inf``
        only for a log whose clearance entries are ``inf``.
    """
    prof = _profile(profile)
    n = len(log)
    dt = float(log.dt)
    tol = float(log.goal_tolerance)
    reason = str(log.end_reason)

    # -- progress ----------------------------------------------------------
    if goal is None:
        goal = getattr(log, "goal", None)
    if goal is not None and not np.all(np.isfinite(np.asarray(goal, dtype=float)[:2])):
        goal = None
    if goal is not None:
        g = np.asarray(goal, dtype=float)
        fp = np.asarray(log.final_pose, dtype=float)
        final_gd: float | None = float(math.hypot(g[0] - fp[0], g[1] - fp[1]))
    elif n:
        final_gd = _num(log.goal_distance[-1])
    else:
        final_gd = None
    success = reason == "goal"
    if success and goal is not None and final_gd is not None:
        success = final_gd <= tol + 1e-9

    duration = n * dt
    plen = path_length(log.pose, log.final_pose) if n else 0.0
    opt = float(optimal_length)
    denom = max(plen, opt)
    if success:
        spl = opt / denom if denom > 0 else 1.0
    else:
        spl = 0.0

    if success:
        completion = 1.0
    elif n:
        pr = np.asarray(log.path_remaining, dtype=float)
        pr = pr[np.isfinite(pr)]
        if pr.size and pr[0] > 0:
            completion = float(np.clip(1.0 - pr[-1] / pr[0], 0.0, 1.0))
        else:
            completion = 0.0
    else:
        completion = 0.0

    # -- safety -------------------------------------------------------------
    contact = np.asarray(log.contact, dtype=bool)
    collisions = count_collisions(contact, debounce_steps)
    contact_time = int(np.count_nonzero(contact)) * dt

    clear = np.asarray(log.clearance, dtype=float)
    if n:
        min_clear = _num(np.min(clear))
        fin = clear[np.isfinite(clear)]
        mean_clear = _num(np.mean(fin)) if fin.size else math.inf
    else:
        min_clear = mean_clear = None
    time_in_danger = int(np.count_nonzero(clear < danger_clearance)) * dt

    vel = np.asarray(log.velocity, dtype=float).reshape(n, 2)
    v = vel[:, 0]
    w = vel[:, 1]
    speed = np.abs(v)
    free = np.asarray(log.free_ahead, dtype=float)
    moving = (speed > stall_speed) & np.isfinite(free)
    min_ttc = _num(np.min(free[moving] / speed[moving])) if moving.any() else None

    # -- comfort ------------------------------------------------------------
    acc = np.diff(v) / dt
    jerk = np.diff(acc) / dt
    alpha = np.diff(w) / dt
    jerk_rms = _rms(jerk)
    jerk_max = _absmax(jerk)
    ang_rms = _rms(alpha)

    gd = np.asarray(log.goal_distance, dtype=float)
    stalled = (speed < stall_speed) & (np.abs(w) < STALL_OMEGA) & ~(gd <= tol)
    stall_time = int(np.count_nonzero(stalled)) * dt

    # -- control authority ----------------------------------------------------
    user = np.asarray(log.user_cmd, dtype=float).reshape(n, 2)
    cmd = np.asarray(log.cmd, dtype=float).reshape(n, 2)
    scale = np.array([prof.v_max, prof.omega_max])
    lo = np.array([prof.v_min, -prof.omega_max])
    hi = np.array([prof.v_max, prof.omega_max])
    user_c = np.clip(user, lo, hi)
    diff = np.max(np.abs(cmd - user_c) / scale, axis=1) if n else np.zeros(0)
    mean_intervention = _num(np.mean(diff)) if n else None
    override_fraction = float(np.count_nonzero(diff > override_threshold) / n) if n else 0.0
    un = user / scale
    cn = cmd / scale
    rev = (np.abs(un) > REVERSAL_DEADBAND) & (np.abs(cn) > REVERSAL_DEADBAND) & (np.sign(un) != np.sign(cn))
    intent_reversals = int(np.count_nonzero(rev.any(axis=1))) if n else 0

    auth = np.asarray(log.authority, dtype=float)
    auth = auth[~np.isnan(auth)]
    mean_authority = _num(np.mean(auth)) if auth.size else None

    # -- solver -----------------------------------------------------------------
    st = np.asarray(log.solve_time, dtype=float)
    st = st[~np.isnan(st)]
    if st.size:
        st_mean = _num(np.mean(st))
        st_p99 = _num(np.percentile(st, 99))
        st_max = _num(np.max(st))
    else:
        st_mean = st_p99 = st_max = None
    failures = int(np.count_nonzero(~np.asarray(log.solver_ok, dtype=bool)))

    return {
        "success": bool(success),
        "time_to_goal": float(log.t[-1]) + dt if success and n else None,
        "duration": float(duration),
        "path_length": float(plen),
        "spl": float(spl),
        "route_completion": float(completion),
        "final_goal_distance": final_gd,
        "collision_count": collisions,
        "contact_time": float(contact_time),
        "min_clearance": min_clear,
        "mean_clearance": mean_clear,
        "time_in_danger": float(time_in_danger),
        "min_ttc": min_ttc,
        "jerk_rms": jerk_rms,
        "jerk_max": jerk_max,
        "angular_accel_rms": ang_rms,
        "stall_time": float(stall_time),
        "mean_intervention": mean_intervention,
        "override_fraction": override_fraction,
        "intent_reversals": intent_reversals,
        "mean_authority": mean_authority,
        "solve_time_mean": st_mean,
        "solve_time_p99": st_p99,
        "solve_time_max": st_max,
        "solver_failures": failures,
        "stuck": reason == "stuck",
        "timed_out": reason == "time_limit",
        "mean_speed": float(plen / duration) if duration > 0 else None,
    }


__all__ = [
    "METRIC_NAMES",
    "METRIC_UNITS",
    "UNDEFINED_REASONS",
    "compute_metrics",
    "count_collisions",
    "path_length",
]
