"""Simulation throughput: the harness's full control step against raw pybullet stepping.

For each starter scenario, on one core:

- *harness*: a 60 s episode (``planner`` user, ``passthrough`` arbiter; the
  chair keeps running after it reaches the goal, so every episode is 60 s)
  through :func:`harness.episode.run_episode`: observe, plan look-up, user,
  arbiter, apply, physics, metrics, step log;
- *raw*: the same world (same bodies, same substeps, same lidar) stepped
  directly, replaying the harness episode's wheel targets and moving-obstacle
  positions (worked out before the clock starts), so the raw chair drives
  exactly the same path: those pybullet calls, ``stepSimulation`` x
  substeps, one lidar cast.

Prints simulated seconds per wall second for both, their ratio (the harness
overhead; target <= 1.25: fastest harness over fastest raw, and the median
of each repeat's own harness / raw, which a change of load between repeats
moves less), the same in CPU seconds of the process's thread
(``time.thread_time``: what a loaded machine's other jobs do not inflate,
unlike wall time), the plan look-up cost (target < 50 us); then,
in the same run and interleaved with the default, the harness with other
settings (the analytic lidar, the swivel caster model, fewer solver
iterations: x real time, wall-time ratio and how far the trajectory departs
from the default one) and, for lower physics rates, how far the trajectory
departs from the 240 Hz one. Writes ``bench/results/sim_throughput.json``.

    python bench/sim_throughput.py [--quick] [--scenarios a b ...] [--no-settings] [--no-rates]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import harness.world as world_mod  # noqa: E402
from harness.episode import run_episode  # noqa: E402
from harness.planner import make_planner  # noqa: E402
from harness.registry import make_arbiter, make_user  # noqa: E402
from harness.scenario import Scenario, load_scenario  # noqa: E402
from harness.seeding import episode_rngs  # noqa: E402
from harness.types import Command  # noqa: E402
from harness.world import World  # noqa: E402


def sixty_seconds(sc: Scenario, physics: float | None = None) -> Scenario:
    """A copy that runs exactly 60 s (no stop at the goal, no stuck stop)."""
    data = sc.model_dump()
    data["time_limit"] = 60.0
    data["termination"]["stop_at_goal"] = False
    data["termination"]["stuck_time"] = 1e6
    if physics is not None:
        data["rates"]["physics"] = physics
    out = Scenario.model_validate(data)
    out._source = sc.source
    return out


def harness_run(sc: Scenario, seed: int = 0) -> dict:
    """One full episode: ``loop_s`` (wall) and ``cpu_s`` (CPU) seconds of its control loop,
    ``sim_s``, ``setup_s``, ``poses`` and the executed commands ``cmds``.

    The loop time covers every control step (observe, plan look-up, user,
    arbiter, apply, physics, step log); setup (planner field, world build,
    feasibility) and the final metrics are reported apart.
    """
    res = run_episode(sc, make_user("planner"), make_arbiter("passthrough"), seed=seed,
                      user_name="planner", arbiter_name="passthrough")
    if res.record["status"] != "ok":
        raise RuntimeError(f"{sc.name}: {res.record['error']['message']}")
    t = res.record["timings"]
    return {"loop_s": t["loop_s"], "cpu_s": t["loop_cpu_s"], "sim_s": t["sim_s"], "setup_s": t["setup_s"],
            "poses": res.log.pose, "cmds": res.log.cmd}


def with_settings(sc: Scenario, **changes: dict) -> Scenario:
    """A copy of ``sc`` with ``changes`` merged into its blocks, e.g. ``lidar={"backend": "analytic"}``."""
    data = sc.model_dump()
    for block, vals in changes.items():
        data[block].update(vals)
    out = Scenario.model_validate(data)
    out._source = sc.source
    return out


@contextlib.contextmanager
def solver_iterations(n: int | None) -> Iterator[None]:
    """Build worlds with ``n`` constraint-solver iterations per physics step (None: the default)."""
    old = world_mod.SOLVER_ITERATIONS
    if n is not None:
        world_mod.SOLVER_ITERATIONS = n
    try:
        yield
    finally:
        world_mod.SOLVER_ITERATIONS = old


#: The settings compared with the default in the same run: (label, scenario changes, solver iterations).
SETTINGS: list[tuple[str, dict, int | None]] = [
    ("default", {}, None),
    ("lidar analytic", {"lidar": {"backend": "analytic"}}, None),
    ("swivel casters", {"chair": {"casters": "swivel"}}, None),
    ("solver 30 it", {}, 30),
    ("solver 20 it", {}, 20),
]


def path_deviation(poses: np.ndarray, ref: np.ndarray) -> float:
    """Largest distance from a pose of ``poses`` to the polyline of ``ref`` [m] (time-free)."""
    a, b = ref[:-1, :2], ref[1:, :2]
    ab = b - a
    L2 = np.maximum((ab**2).sum(1), 1e-12)
    worst = 0.0
    for p in poses[:, :2]:
        t = np.clip(((p - a) * ab).sum(1) / L2, 0.0, 1.0)
        d = np.hypot(*(a + t[:, None] * ab - p).T).min()
        worst = max(worst, float(d))
    return worst


def raw_run(sc: Scenario, cmds: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Wall and CPU seconds of raw control steps of the same world replaying ``cmds``; the final pose.

    ``cmds`` (steps, 2) are the harness episode's executed ``(v, omega)``.
    Before the clock starts, the replay schedule is worked out with the
    world's own arithmetic: the wheel targets of every substep (the command
    ramped within the acceleration limits; a call where the target changes)
    and the moving obstacles' positions (a reset where the world makes
    one). The timed loop then makes only those pybullet calls, the
    ``stepSimulation`` x substeps and one lidar cast per control step, so
    the raw chair drives exactly the harness episode's path (the final pose
    is returned to check that).
    """
    # the scenario as the episode realised it (seed 0: start jitter, obstacle jitter, ...)
    sc = sc.realize(episode_rngs(0, sc.name, "planner", "passthrough", 0)["scenario"])
    w = World(sc, rng=np.random.default_rng(0))
    p, cid = w._p, w.client
    wheels = list(w.wheel_joints)
    force = [sc.chair.wheel_torque] * 2
    n = w.substeps
    steps = len(cmds)
    prof = sc.chair
    dtp = w.dt_physics
    dv, dw = prof.a_max * dtp, prof.alpha_max * dtp
    half, rw = 0.5 * prof.track, prof.wheel_radius
    # motors[i * n + k]: wheel targets to set before substep k of step i (None: unchanged)
    motors: list[list[float] | None] = [None] * (steps * n)
    v = om = 0.0
    for i, (cv, cw) in enumerate(cmds):
        c = prof.clamp(Command(float(cv), float(cw)))
        cv, cw = float(c.v), float(c.omega)
        for k in range(n):
            if k == 0 or v != cv or om != cw:
                nv = min(max(cv, v - dv), v + dv)
                nw = min(max(cw, om - dw), om + dw)
                if k == 0 or nv != v or nw != om:
                    v, om = nv, nw
                    motors[i * n + k] = [(v - om * half) / rw, (v + om * half) / rw]
    # moves[i * n + k]: [(body, (x, y, z)), ...] to reset before substep k of step i
    moves: list[list] = [[] for _ in range(steps * n)]
    for b, mv, z in zip(w.moving_ids, w._movers, w._mover_z, strict=True):
        settled = mv.end_time == -math.inf
        for i in range(steps):
            t0 = i * w.dt
            if settled or not t0 + n * dtp > mv.start_time:
                continue
            for k in range(n):
                tk = t0 + (k + 1) * dtp
                x, y = mv.position(tk)
                moves[i * n + k].append((b, (x, y, z)))
                if tk >= mv.end_time:
                    settled = True
                    break
    ident = (0.0, 0.0, 0.0, 1.0)
    try:
        t0 = time.perf_counter()
        c0 = time.thread_time()
        j = 0
        for _ in range(steps):
            for _ in range(n):
                tv = motors[j]
                if tv is not None:
                    p.setJointMotorControlArray(w.chair_id, wheels, p.VELOCITY_CONTROL, targetVelocities=tv,
                                                forces=force, physicsClientId=cid)
                for b, pos in moves[j]:
                    p.resetBasePositionAndOrientation(b, pos, ident, physicsClientId=cid)
                p.stepSimulation(physicsClientId=cid)
                j += 1
            w.step_count += 1  # the world's per-step caches (its pose) follow the state
            w.cast()
        wall = time.perf_counter() - t0
        cpu = time.thread_time() - c0
        return wall, cpu, w.pose()
    finally:
        w.close()


def plan_lookup_us(sc: Scenario, n: int = 20000) -> float:
    """Median cost of one plan look-up [us] over random free points."""
    pl = make_planner(sc)
    rng = np.random.default_rng(0)
    b = sc.map.bounds
    pts = []
    while len(pts) < 200:
        x, y = rng.uniform(b.xmin, b.xmax), rng.uniform(b.ymin, b.ymax)
        if pl.is_free(x, y) and pl.reachable(x, y):
            pts.append((float(x), float(y)))
    reps = []
    for _ in range(5):
        t0 = time.perf_counter()
        for i in range(n):
            x, y = pts[i % len(pts)]
            pl.plan(x, y)
        reps.append((time.perf_counter() - t0) / n * 1e6)
    return float(np.median(reps))


def deviations(poses: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """(max distance at equal times, max distance from the reference path) [m]."""
    n = min(len(ref), len(poses))
    return float(np.max(np.hypot(*(poses[:n, :2] - ref[:n, :2]).T))), path_deviation(poses, ref)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="two scenarios, no settings comparison, no physics-rate sweep")
    ap.add_argument("--scenarios", nargs="*", help="scenario names (default: all starters)")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved repeats; the fastest is kept")
    ap.add_argument("--settings-repeats", type=int, default=3, help="interleaved repeats of the settings")
    ap.add_argument("--no-settings", action="store_true", help="skip the settings comparison")
    ap.add_argument("--no-rates", action="store_true", help="skip the physics-rate sweep")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "sim_throughput.json"))
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    files = sorted((ROOT / "scenarios").glob("*.yaml"))
    if args.scenarios:
        files = [f for f in files if f.stem in args.scenarios]
    elif args.quick:
        files = files[:2]
    started = time.strftime("%Y-%m-%d %H:%M:%S %Z")
    load0 = os.getloadavg() if hasattr(os, "getloadavg") else None
    rows = []
    print(f"{'scenario':22s} {'harness x rt':>12s} {'raw x rt':>9s} {'overhead':>9s} {'paired':>7s} "
          f"{'plan us':>8s}   {'(CPU time: harness':>19s} {'raw':>6s} {'overhead':>9s} {'paired)':>8s}")
    for f in files:
        sc = sixty_seconds(load_scenario(f))
        walls_h, walls_r, cpus_h, cpus_r, setups, raw_end = [], [], [], [], [], 0.0
        for _ in range(args.repeats):  # interleaved, so both see the same load
            h = harness_run(sc)
            sim_s, steps = h["sim_s"], len(h["cmds"])
            walls_h.append(h["loop_s"])
            cpus_h.append(h["cpu_s"])
            setups.append(h["setup_s"])
            wall_r, cpu_r, end = raw_run(sc, h["cmds"])
            walls_r.append(wall_r)
            cpus_r.append(cpu_r)
            raw_end = float(np.hypot(*(end[:2] - h["poses"][-1, :2])))
        paired = float(np.median(np.array(walls_h) / np.array(walls_r)))  # each repeat's own ratio
        paired_cpu = float(np.median(np.array(cpus_h) / np.array(cpus_r)))
        wall_h, wall_r = min(walls_h), min(walls_r)
        cpu_h, cpu_r = min(cpus_h), min(cpus_r)
        plan_us = plan_lookup_us(sc)
        row = {
            "scenario": sc.name,
            "sim_s": sim_s,
            "harness_wall_s": wall_h,
            "raw_wall_s": wall_r,
            "harness_cpu_s": cpu_h,
            "raw_cpu_s": cpu_r,
            "setup_s": min(setups),
            "per_step_ms_harness": wall_h / steps * 1e3,
            "per_step_ms_raw": wall_r / steps * 1e3,
            "harness_realtime": sim_s / wall_h,
            "raw_realtime": sim_s / wall_r,
            "overhead_ratio": wall_h / wall_r,
            "overhead_ratio_paired": paired,
            "overhead_ratio_cpu_paired": paired_cpu,
            "harness_realtime_cpu": sim_s / cpu_h,
            "raw_realtime_cpu": sim_s / cpu_r,
            "overhead_ratio_cpu": cpu_h / cpu_r,
            "plan_lookup_us": plan_us,
            "raw_final_distance_m": raw_end,
        }
        rows.append(row)
        print(f"{sc.name:22s} {row['harness_realtime']:12.1f} {row['raw_realtime']:9.1f} "
              f"{row['overhead_ratio']:9.2f} {paired:7.2f} {plan_us:8.1f}   "
              f"{row['harness_realtime_cpu']:19.1f} {row['raw_realtime_cpu']:6.1f} "
              f"{row['overhead_ratio_cpu']:9.2f} {paired_cpu:8.2f}")

    settings = []
    if not (args.quick or args.no_settings):
        print("\nsettings against the default in the same run (harness x real time and wall ratio to "
              "the default; the same in CPU time; max distance from the default run at equal times / "
              "from its path)")
        for f in files:
            base = sixty_seconds(load_scenario(f))
            walls: dict[str, list[float]] = {lab: [] for lab, _, _ in SETTINGS}
            cpus: dict[str, list[float]] = {lab: [] for lab, _, _ in SETTINGS}
            runs: dict[str, tuple] = {}
            for _ in range(args.settings_repeats):  # interleaved
                for lab, changes, iters in SETTINGS:
                    sc = with_settings(base, **changes)
                    with solver_iterations(iters):
                        h = harness_run(sc)
                    walls[lab].append(h["loop_s"])
                    cpus[lab].append(h["cpu_s"])
                    runs[lab] = (h["sim_s"], h["poses"])
            ref = runs["default"][1]
            w0, c0 = min(walls["default"]), min(cpus["default"])
            for lab, _, _ in SETTINGS:
                sim_s, poses = runs[lab]
                dev, pdev = deviations(poses, ref)
                w, c = min(walls[lab]), min(cpus[lab])
                settings.append({"scenario": base.name, "setting": lab, "realtime": sim_s / w,
                                 "wall_ratio_to_default": w / w0, "realtime_cpu": sim_s / c,
                                 "cpu_ratio_to_default": c / c0, "max_deviation_m": dev,
                                 "max_path_deviation_m": pdev})
                print(f"  {base.name:20s} {lab:15s} {sim_s / w:6.1f}x  {w / w0:5.2f}  "
                      f"(CPU {sim_s / c:6.1f}x {c / c0:5.2f})  "
                      f"{dev * 100:6.2f} cm / {pdev * 100:5.2f} cm")

    rates = []
    if not (args.quick or args.no_rates):
        print("\nphysics rate vs 240 Hz over the 60 s episode: max distance at equal times, "
              "and max distance from the 240 Hz path (time-free)")
        for name in ("corridor", "doorway", "cluttered_room"):
            f = ROOT / "scenarios" / f"{name}.yaml"
            if not f.exists():
                continue
            base = sixty_seconds(load_scenario(f))
            h0 = harness_run(base)
            wall0, sim0, ref = h0["loop_s"], h0["sim_s"], h0["poses"]
            for hz in (120.0, 60.0):
                sc = sixty_seconds(load_scenario(f), physics=hz)
                h = harness_run(sc)
                wall, sim_s, poses = h["loop_s"], h["sim_s"], h["poses"]
                dev, pdev = deviations(poses, ref)
                rates.append({"scenario": name, "physics_hz": hz, "max_deviation_m": dev,
                              "max_path_deviation_m": pdev, "realtime": sim_s / wall,
                              "realtime_240": sim0 / wall0})
                print(f"  {name:18s} {hz:5.0f} Hz: {dev * 100:6.2f} cm at equal times, "
                      f"{pdev * 100:5.2f} cm from the path; {sim_s / wall:6.1f}x real time "
                      f"(240 Hz: {sim0 / wall0:5.1f}x)")
    summary = {
        "median_harness_realtime": float(np.median([r["harness_realtime"] for r in rows])),
        "median_raw_realtime": float(np.median([r["raw_realtime"] for r in rows])),
        "median_overhead_ratio": float(np.median([r["overhead_ratio"] for r in rows])),
        "max_overhead_ratio": float(np.max([r["overhead_ratio"] for r in rows])),
        "median_overhead_ratio_paired": float(np.median([r["overhead_ratio_paired"] for r in rows])),
        "max_overhead_ratio_paired": float(np.max([r["overhead_ratio_paired"] for r in rows])),
        "median_harness_realtime_cpu": float(np.median([r["harness_realtime_cpu"] for r in rows])),
        "median_raw_realtime_cpu": float(np.median([r["raw_realtime_cpu"] for r in rows])),
        "median_overhead_ratio_cpu": float(np.median([r["overhead_ratio_cpu"] for r in rows])),
        "max_overhead_ratio_cpu": float(np.max([r["overhead_ratio_cpu"] for r in rows])),
        "max_plan_lookup_us": float(np.max([r["plan_lookup_us"] for r in rows])),
    }
    for lab, _, _ in SETTINGS[1:]:
        sel = [s_ for s_ in settings if s_["setting"] == lab]
        if sel:
            summary[f"median_realtime[{lab}]"] = float(np.median([s_["realtime"] for s_ in sel]))
            summary[f"median_cpu_ratio[{lab}]"] = float(
                np.median([s_["cpu_ratio_to_default"] for s_ in sel]))
            summary[f"median_wall_ratio[{lab}]"] = float(
                np.median([s_["wall_ratio_to_default"] for s_ in sel]))
    out = {
        "benchmark": "sim_throughput",
        "started": started,
        "load_average_at_start": load0,
        "load_average_at_end": os.getloadavg() if hasattr(os, "getloadavg") else None,
        "machine": {"python": platform.python_version(), "cpu_count": os.cpu_count(),
                    "platform": platform.platform()},
        "one_core": True,
        "scenarios": rows,
        "settings": settings,
        "physics_rates": rates,
        "summary": summary,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    s = out["summary"]
    print(f"\nmedian {s['median_harness_realtime']:.1f}x real time (raw {s['median_raw_realtime']:.1f}x); "
          f"harness/raw ratio median {s['median_overhead_ratio']:.2f}, max {s['max_overhead_ratio']:.2f}; "
          f"plan look-up max {s['max_plan_lookup_us']:.1f} us -> {args.out}")
    print(f"in CPU time: median {s['median_harness_realtime_cpu']:.1f}x "
          f"(raw {s['median_raw_realtime_cpu']:.1f}x); ratio median {s['median_overhead_ratio_cpu']:.2f}, "
          f"max {s['max_overhead_ratio_cpu']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
