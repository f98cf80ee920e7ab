"""The episode loop: observe, plan look-up, user, arbiter, apply, physics, metrics.

One control step (default 10 Hz control, 240 Hz physics)::

    world.pose/velocity/scan/clearance -> Observation (plan: next 10 waypoints)
    user.act(obs)          -> Command   (the user's joystick, as v, omega)
    arbiter(obs, user_cmd) -> Command   (plus info: authority, solver status)
    world.apply(cmd)       -> physics substeps, contacts
    recorder.add(...)      -> metrics at the end; termination checks

A component that raises, or returns a non-finite command, ends the episode
with ``status="error"``: the traceback and the step are recorded in the
result, and whatever was logged up to then is kept. It never propagates to
the caller (a batch goes on).
"""

from __future__ import annotations

import functools
import math
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from harness.errors import ConfigError, EpisodeError, HarnessError
from harness.scenario import Scenario
from harness.seeding import episode_rngs
from harness.steplog import StepLog, StepRecorder
from harness.types import Command, Observation, wrap_angle

RESULT_SCHEMA = "sctest.episode/1"


@dataclass
class EpisodeResult:
    """Everything one episode produced.

    Attributes:
        record: the JSON-serialisable result row (see docs/results.md).
        log: the per-step log (``None`` when the episode failed before step 0).
    """

    record: dict[str, Any]
    log: StepLog | None = field(default=None, repr=False)

    @property
    def passed(self) -> bool:
        """True when every criterion passed."""
        return self.record["verdict"] == "pass"


def _check_command(cmd: Any, who: str, step: int) -> Command:
    if not isinstance(cmd, Command):
        raise EpisodeError(
            f"returned {type(cmd).__name__}, expected harness.types.Command", step=step, component=who
        )
    if not cmd.is_finite():
        raise EpisodeError(
            f"returned a non-finite command (v={cmd.v}, omega={cmd.omega})", step=step, component=who
        )
    return cmd


def _info_float(info: Any, key: str, default: float) -> float:
    try:
        v = info.get(key, default)
        return float(v) if v is not None else default
    except (AttributeError, TypeError, ValueError):
        return default


def software_versions() -> dict[str, str]:
    """Versions of the parts that determine the numbers of a result (read once per process)."""
    return dict(_software_versions())


@functools.cache
def _software_versions() -> dict[str, str]:
    import platform
    from importlib import metadata

    import harness

    out = {"sctest": harness.__version__, "python": platform.python_version()}
    for dist in ("numpy", "scipy", "pybullet", "pydantic"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "absent"
    out["platform"] = platform.platform()
    return out


def run_episode(
    scenario: Scenario,
    user: Any,
    arbiter: Any,
    *,
    seed: int = 0,
    repetition: int = 0,
    user_name: str = "user",
    arbiter_name: str = "arbiter",
    user_params: dict | None = None,
    arbiter_params: dict | None = None,
    gui: bool = False,
    realtime: bool = False,
    episode_id: str | None = None,
    raise_config_errors: bool = False,
) -> EpisodeResult:
    """Run one episode and return its result; never raises for component failures.

    Args:
        scenario: the nominal scenario; its randomisation is drawn from the seed.
        user: a :class:`harness.types.User`.
        arbiter: a :class:`harness.types.Arbiter`.
        seed: the suite seed; streams are derived from it and the names.
        repetition: index of this repetition of the same cell.
        user_name: the user's name, recorded in the result and mixed into the seed.
        arbiter_name: the arbiter's name, recorded and mixed into the arbiter's stream.
        user_params: the user's parameters, recorded in the result.
        arbiter_params: the arbiter's parameters, recorded in the result.
        gui: watch in the pybullet GUI.
        realtime: sleep to run at wall-clock speed (with ``gui``).
        episode_id: identifier recorded in the result (default derived from the names).
        raise_config_errors: raise, instead of recording, a
            :class:`~harness.errors.ConfigError` that the user's or the arbiter's
            ``reset`` raises (its parameters do not suit this scenario, e.g. a
            tremor band above the Nyquist frequency of its control rate): bad
            input, not an episode. ``sctest run`` sets it; a batch records it.

    Component failures (an exception, a non-finite command) and an infeasible
    randomised scenario are recorded as an error result, not raised.
    """
    from harness.criteria import evaluate
    from harness.feasibility import check_feasible
    from harness.metrics import compute_metrics
    from harness.planner import make_planner
    from harness.world import World

    wall0 = time.perf_counter()
    rngs = episode_rngs(seed, scenario.name, user_name, arbiter_name, repetition)
    eid = episode_id or f"{scenario.name}__{user_name}__{arbiter_name}__s{seed}r{repetition}"
    record: dict[str, Any] = {
        "schema": RESULT_SCHEMA,
        "episode_id": eid,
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
        "end_reason": None,
        "verdict": None,
        "criteria": [],
        "metrics": {},
        "timings": {},
        "versions": software_versions(),
        "started_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    rec = StepRecorder()
    loop0 = None
    cpu0 = 0.0
    sc = scenario
    world = None
    end_reason = "error"
    step = 0
    optimal = math.nan
    phase = "setup"
    try:
        sc = scenario.realize(rngs["scenario"])
        check_feasible(sc)
        planner = make_planner(sc, seed=int(rngs["planner"].integers(2**31)))
        world = World(sc, rng=rngs["world"], gui=gui)
        phase = "user.reset"
        user.reset(sc, rngs["user"])
        phase = "arbiter.reset"
        arbiter.reset(sc)
        phase = "setup"
        x0, y0, _ = world.pose()
        optimal = float(planner.remaining_length(x0, y0))  # around the static obstacles
        moving = bool(sc.map.moving)
        n_cyl = len(sc.map.cylinders)
        if moving:  # the field at t = 0 with the moving obstacles is part of the setup
            planner.update_dynamic(world.obstacles().circles[n_cyl:])
        phase = "loop"
        loop0 = time.perf_counter()
        cpu0 = time.thread_time()
        dt = sc.dt
        n_max = int(math.ceil(sc.time_limit / dt - 1e-9))
        prof = sc.chair
        goal = sc.goal.as_array()
        goal.setflags(write=False)
        angles = world.scan_angles
        scan_origin = np.array(world.scan_origin, dtype=float)
        scan_origin.setflags(write=False)
        replan_every = max(1, int(round(1.0 / dt)))
        progress: deque[float] = deque(maxlen=max(2, int(round(sc.termination.stuck_time / dt)) + 1))
        tol = sc.goal.tolerance
        htol = sc.goal.heading_tolerance
        vmax_goal = sc.goal.max_speed
        end_reason = "time_limit"
        for step in range(n_max):
            t = step * dt
            pose = world.pose()
            vel = world.velocity()
            x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
            gdist = math.hypot(goal[0] - x, goal[1] - y)
            if (
                gdist <= tol
                and (htol is None or abs(wrap_angle(th - goal[2])) <= htol)
                and (vmax_goal is None or abs(float(vel[0])) <= vmax_goal)
            ):
                if sc.termination.stop_at_goal:
                    end_reason = "goal"
                    break
            obstacles = world.obstacles()
            if moving and step % replan_every == 0:
                planner.update_dynamic(obstacles.circles[n_cyl:])
            plan = planner.plan(x, y)
            preview = planner.preview(x, y)
            remaining = float(planner.remaining_length(x, y))
            scan = world.scan()
            clearance = float(world.clearance())
            for a in (pose, vel, plan, preview, scan):
                a.setflags(write=False)
            obs = Observation(
                t=t,
                step=step,
                pose=pose,
                velocity=vel,
                plan=plan,
                preview=preview,
                goal=goal,
                goal_tolerance=tol,
                scan=scan,
                scan_angles=angles,
                scan_origin=scan_origin,
                scan_range=sc.lidar.range,
                obstacles=obstacles,
                dt=dt,
                profile=prof,
                path_remaining=lambda x=x, y=y: planner.remaining_path(x, y),
            )
            phase = "user.act"
            ucmd = _check_command(user.act(obs), "user", step)
            phase = "arbiter"
            t0 = time.perf_counter()
            acmd = arbiter(obs, ucmd)
            solve = time.perf_counter() - t0
            acmd = _check_command(acmd, "arbiter", step)
            phase = "loop"
            info = acmd.info
            solve = _info_float(info, "solve_time_s", solve)
            ok = bool(info.get("solver_ok", True)) if info else True
            auth = _info_float(info, "authority", math.nan) if info else math.nan
            cmd = prof.clamp(acmd)
            world.apply(cmd)
            if realtime:
                time.sleep(max(0.0, dt - (time.perf_counter() - loop0 - t)))  # from the loop's start
            contact = bool(world.last_contact)
            rec.add(
                t=t,
                pose=pose,
                velocity=vel,
                user_cmd=(ucmd.v, ucmd.omega),
                cmd=(cmd.v, cmd.omega),
                clearance=clearance,
                contact=contact,
                free_ahead=world.free_ahead(cmd.v),
                goal_distance=gdist,
                path_remaining=remaining,
                authority=auth,
                solver_ok=ok,
                solve_time=solve,
                plan=plan,
            )
            if contact and sc.termination.stop_on_collision:
                end_reason = "collision"
                step += 1
                break
            progress.append(remaining)
            if (
                len(progress) == progress.maxlen
                and progress[0] - min(progress) < sc.termination.stuck_distance
            ):
                end_reason = "stuck"
                step += 1
                break
        else:
            step = n_max
            # the last action may have brought the chair to the goal
            pose, vel = world.pose(), world.velocity()
            if math.hypot(goal[0] - pose[0], goal[1] - pose[1]) <= tol and (
                vmax_goal is None or abs(float(vel[0])) <= vmax_goal
            ):
                end_reason = "goal"
    except HarnessError as e:
        if raise_config_errors and isinstance(e, ConfigError) and phase in ("user.reset", "arbiter.reset"):
            raise
        record["status"] = "error"
        record["error"] = {
            "type": type(e).__name__,
            "message": str(e),
            "phase": phase,
            "step": step,
            "traceback": traceback.format_exc(),
        }
        end_reason = "error"
    except Exception as e:  # a component's bug: record it, never crash the batch
        record["status"] = "error"
        record["error"] = {
            "type": type(e).__name__,
            "message": f"{phase} raised {type(e).__name__}: {e} at step {step}",
            "phase": phase,
            "step": step,
            "traceback": traceback.format_exc(),
        }
        end_reason = "error"
    finally:
        loop_s = time.perf_counter() - loop0 if loop0 is not None else 0.0
        loop_cpu_s = time.thread_time() - cpu0 if loop0 is not None else 0.0
        final_pose = world.pose() if world is not None else sc.start.as_array()
        if world is not None:
            world.close()

    log = rec.finish(
        dt=sc.dt,
        goal_tolerance=sc.goal.tolerance,
        final_pose=final_pose,
        end_reason=end_reason,
        goal=sc.goal.as_array(),
    )
    metrics = compute_metrics(log, optimal_length=optimal, profile=sc.chair)
    passed, results = evaluate(sc.criteria, metrics)
    wall = time.perf_counter() - wall0
    record["end_reason"] = end_reason
    record["metrics"] = metrics
    record["criteria"] = [r.to_dict() for r in results]
    record["verdict"] = "error" if record["status"] == "error" else ("pass" if passed else "fail")
    record["timings"] = {
        "wall_s": wall,
        "setup_s": wall - loop_s,
        "loop_s": loop_s,
        "loop_cpu_s": loop_cpu_s,
        "steps": len(log),
        "sim_s": len(log) * sc.dt,
        "realtime_factor": (len(log) * sc.dt / wall) if wall > 0 else None,
    }
    record["optimal_length"] = optimal if math.isfinite(optimal) else None
    record["realized"] = {
        "start": sc.start.as_array().tolist(),
        "goal": sc.goal.as_array().tolist(),
    }
    return EpisodeResult(record=record, log=log)
