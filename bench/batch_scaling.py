"""Batch throughput: serial, the process pool on all cores, and Ray on a local instance.

Runs the same suite (default: scenarios/suites/default.yaml, its repetitions
raised until it has at least --min-episodes episodes) on each executor in
the same run, prints episodes per second and the speedups, checks that the
three give identical metrics, then renders the report of a synthetic run of
--report-episodes episodes and times it. Writes bench/results/batch_scaling.json.

Targets: the process pool on 2 cores >= 1.8x serial; Ray within 15% of the
process pool for batches of 100 episodes or more; the report of 1,000
episodes under 60 s and 20 MB.

    python bench/batch_scaling.py                    # the full measurement (minutes)
    python bench/batch_scaling.py --quick            # a smoke run
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run from a checkout without `pip install -e .`
    sys.path.insert(0, str(ROOT))


def _burn(n: int) -> float:
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i * i
    return time.perf_counter() - t0


def effective_parallelism(workers: int, n: int = 8_000_000) -> float:
    """How many cores the machine gives us now: ``workers`` x (one burn's time / time of ``workers`` at once).

    The machines are shared: with another tenant on a core, no executor can
    scale, and this says so next to the throughputs.
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    alone = _burn(n)
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        list(pool.map(_burn, [1000] * workers))  # start the workers first
        t0 = time.perf_counter()
        list(pool.map(_burn, [n] * workers))
        together = time.perf_counter() - t0
    return workers * alone / together


def _suite(path: Path, min_episodes: int, time_limit: float | None) -> Any:
    from harness.suite import load_suite

    suite = load_suite(path)
    per_rep = len(suite.cells()) * len(suite.spec.seeds)
    reps = max(suite.spec.repetitions, math.ceil(min_episodes / per_rep))
    suite.spec = suite.spec.model_copy(update={"repetitions": reps})
    if time_limit is not None:
        for i, sc in enumerate(suite.scenarios):
            data = dict(sc.data, time_limit=min(sc.time_limit, time_limit))
            suite.scenarios[i] = type(sc)(sc.name, sc.file, data, sc.tags, data["time_limit"])
    return suite


def _metrics(out: Path) -> dict[str, dict]:
    from harness.results import read_results
    from harness.stats import TIMING_METRICS

    return {
        r["episode_id"]: {k: v for k, v in r["metrics"].items() if k not in TIMING_METRICS}
        for r in read_results(out)
    }


def measure_executors(suite: Any, workers: int, tmp: Path, rounds: int) -> dict[str, Any]:
    """Throughput of each executor over the same episodes.

    The machine is shared, so its load drifts: the plan is cut into ``rounds``
    interleaved shards, and each round runs its shard on every executor, in
    an order that rotates from round to round; each executor's time is the sum
    over the rounds. Ray's local instance starts once (timed apart).
    """
    import os

    from harness.batch import run_suite
    from harness.executors import ProcessExecutor, RayExecutor, SerialExecutor

    n = len(suite.episodes())
    out: dict[str, Any] = {"episodes": n, "cells": len(suite.cells()), "workers": workers, "rounds": rounds}
    executors = {
        "serial": SerialExecutor(),
        "process": ProcessExecutor(workers),  # the default: a forkserver on Linux
        "process_spawn": ProcessExecutor(workers, start_method="spawn"),  # each worker re-imports
        "ray": RayExecutor(workers=workers),
    }
    t0 = time.perf_counter()
    executors["ray"].start()
    init_s = time.perf_counter() - t0
    names = list(executors)
    wall = dict.fromkeys(names, 0.0)
    errors = dict.fromkeys(names, 0)
    load: dict[str, list[float]] = {k: [] for k in names}
    try:
        for r in range(rounds):
            for name in names[r % len(names) :] + names[: r % len(names)]:
                t0 = time.perf_counter()
                s = run_suite(
                    suite,
                    tmp / name,
                    executor=executors[name],
                    resume=True,
                    shard=(r + 1, rounds),
                    progress=False,
                    check=False,
                )
                took = time.perf_counter() - t0
                wall[name] += took
                errors[name] += s.errors
                load[name].append(os.getloadavg()[0])
                print(
                    f"  round {r + 1}/{rounds} {name:8s} {s.ran} episodes in {took:6.1f} s "
                    f"(load {load[name][-1]:.1f})",
                    flush=True,
                )
    finally:
        import ray

        ray.shutdown()
    runs = {}
    for name in names:
        runs[name] = {
            "wall_s": wall[name],
            "eps_per_s": n / wall[name],
            "errors": errors[name],
            "load_avg_1min": load[name],
        }
    runs["ray"]["init_s"] = init_s
    runs["ray"]["eps_per_s_with_init"] = n / (wall["ray"] + init_s)
    for name in names:
        extra = (
            f"  (with Ray's start, {init_s:.1f} s: {runs['ray']['eps_per_s_with_init']:.2f})"
            if name == "ray"
            else ""
        )
        print(
            f"  {name:8s} {n} episodes in {wall[name]:7.1f} s  {n / wall[name]:6.2f} episodes/s{extra}",
            flush=True,
        )
    base = _metrics(tmp / "serial")
    out["identical"] = {}
    for k in ("process", "process_spawn", "ray"):
        other = _metrics(tmp / k)
        diffs = [
            f"{eid}: {m} {v!r} vs {other.get(eid, {}).get(m)!r}"
            for eid, ms in base.items()
            for m, v in ms.items()
            if other.get(eid, {}).get(m) != v
        ]
        out["identical"][k] = not diffs and set(other) == set(base)
        if diffs:
            out.setdefault("differences", {})[k] = diffs[:10]
            print(f"  {k} differs from serial in {len(diffs)} values, e.g. {diffs[0]}", flush=True)
    out["runs"] = runs
    sp = runs["process"]["eps_per_s"] / runs["serial"]["eps_per_s"]
    ray_vs = runs["ray"]["eps_per_s_with_init"] / runs["process"]["eps_per_s"]
    out["speedup_process_vs_serial"] = sp
    out["speedup_ray_vs_serial"] = runs["ray"]["eps_per_s_with_init"] / runs["serial"]["eps_per_s"]
    out["ray_vs_process"] = ray_vs
    out["ray_vs_process_excluding_start"] = runs["ray"]["eps_per_s"] / runs["process"]["eps_per_s"]
    out["start_method"] = executors["process"].start_method
    out["speedup_process_spawn_vs_serial"] = runs["process_spawn"]["eps_per_s"] / runs["serial"]["eps_per_s"]
    out["process_vs_process_spawn"] = runs["process"]["eps_per_s"] / runs["process_spawn"]["eps_per_s"]
    return out


# ---------------------------------------------------------------------------
# A synthetic run for the report benchmark: real metrics on made-up trajectories


def synthetic_episode(
    scenario: Any,
    user: Any,
    arbiter: Any,
    *,
    seed: int = 0,
    repetition: int = 0,
    user_name: str = "u",
    arbiter_name: str = "a",
    user_params: dict | None = None,
    arbiter_params: dict | None = None,
    episode_id: str | None = None,
    **_: Any,
) -> Any:
    """60 s of a wobbly drive from start to goal (600 steps), with collisions now and then."""
    from harness.criteria import evaluate
    from harness.metrics import compute_metrics
    from harness.seeding import episode_rngs
    from harness.steplog import StepLog

    rngs = episode_rngs(seed, scenario.name, user_name, arbiter_name, repetition)
    rng = rngs["user"]
    sc = scenario.realize(rngs["scenario"])
    start, goal = sc.start.as_array(), sc.goal.as_array()
    n = 600
    risk = (sum(map(ord, arbiter_name)) % 5) / 10
    reach = rng.random() > risk / 2
    s = np.linspace(0.0, 1.0 if reach else 0.7, n)
    xy = (
        start[:2] + s[:, None] * (goal[:2] - start[:2]) + np.cumsum(rng.normal(0, 0.01, (n, 2)), axis=0) * 0.2
    )
    th = np.full(n, math.atan2(goal[1] - start[1], goal[0] - start[0]))
    t = np.arange(n) * sc.dt
    user = np.column_stack([0.6 + 0.1 * np.sin(t), 0.3 * np.sin(t * 2.1) + rng.normal(0, 0.05, n)])
    cmd = user * np.array([1.0, 0.5 + risk])
    contact = np.zeros(n, bool)
    if rng.random() < risk:
        contact[rng.integers(50, n - 50, size=2)] = True
    clear = 0.3 + 0.2 * np.cos(t / 4) - contact * 0.3
    gd = np.hypot(*(goal[:2] - xy).T)
    log = StepLog(
        t=t,
        pose=np.column_stack([xy, th]),
        velocity=cmd,
        user_cmd=user,
        cmd=cmd,
        clearance=clear,
        contact=contact,
        free_ahead=np.full(n, 2.0),
        goal_distance=gd,
        path_remaining=gd,
        authority=np.full(n, risk),
        solver_ok=np.ones(n, bool),
        solve_time=rng.gamma(2, 5e-4, n),
        plan=np.repeat(xy[:, None, :], 10, axis=1),
        dt=sc.dt,
        goal_tolerance=sc.goal.tolerance,
        final_pose=goal.copy() if reach else np.array([*xy[-1], th[-1]]),
        end_reason="goal" if reach else "time_limit",
    )
    metrics = compute_metrics(log, optimal_length=float(np.hypot(*(goal[:2] - start[:2]))), profile=sc.chair)
    passed, results = evaluate(sc.criteria, metrics)
    record = {
        "schema": "sctest.episode/1",
        "episode_id": episode_id,
        "scenario": scenario.name,
        "scenario_file": scenario.source,
        "user": user_name,
        "user_params": user_params or {},
        "arbiter": arbiter_name,
        "arbiter_params": arbiter_params or {},
        "seed": seed,
        "repetition": repetition,
        "status": "ok",
        "error": None,
        "end_reason": log.end_reason,
        "verdict": "pass" if passed else "fail",
        "criteria": [r.to_dict() for r in results],
        "metrics": metrics,
        "timings": {"wall_s": 1.0, "steps": n, "sim_s": n * sc.dt},
    }
    return SimpleNamespace(record=record, log=log)


def measure_report(n_episodes: int, tmp: Path) -> dict[str, Any]:
    from harness.batch import run_suite
    from harness.suite import suite_from_text
    from reports.render import render_report

    scen = sorted((ROOT / "scenarios").glob("*.yaml"))[:5]
    seeds = max(1, math.ceil(n_episodes / (len(scen) * 4 * 5)))
    text = (
        "name: synthetic-report\n"
        f"scenarios: [{', '.join(str(p) for p in scen)}]\n"
        "users: [" + ", ".join(f"{{name: planner, label: user{i}}}" for i in range(4)) + "]\n"
        "arbiters: [" + ", ".join(f"{{name: passthrough, label: arb{i}}}" for i in range(5)) + "]\n"
        f"seeds: [{', '.join(str(i) for i in range(seeds))}]\n"
        "criteria: [{rate: collision, bound: upper, max: 0.2}]\n"
    )
    suite = suite_from_text(text, file=str(tmp / "synthetic.yaml"), check=False, build=False)
    d = tmp / "report-run"
    t0 = time.perf_counter()
    run_suite(
        suite, d, executor="serial", episode_fn=synthetic_episode, overwrite=True, progress=False, check=False
    )
    gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    paths = render_report(d)
    secs = time.perf_counter() - t0
    size = paths.size_bytes
    n = paths.episodes
    print(
        f"  report   {n} episodes ({paths.cells} cells, {paths.figures} episode figures): "
        f"{secs:.1f} s, {size / 1e6:.2f} MB  (generating the run took {gen:.0f} s)",
        flush=True,
    )
    return {"episodes": n, "cells": paths.cells, "figures": paths.figures, "seconds": secs, "bytes": size}


def main(argv: list[str] | None = None) -> int:
    from harness.executors import default_workers

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--suite", default=str(ROOT / "scenarios" / "suites" / "default.yaml"))
    p.add_argument("--min-episodes", type=int, default=100, help="raise the repetitions until this many")
    p.add_argument("--time-limit", type=float, help="cap every scenario's time limit [s]")
    p.add_argument("--workers", type=int, default=default_workers())
    p.add_argument(
        "--rounds", type=int, default=3, help="interleaved shards, against the drift of a shared machine"
    )
    p.add_argument("--report-episodes", type=int, default=1000)
    p.add_argument("--quick", action="store_true", help="16 episodes of at most 10 s, a 100-episode report")
    p.add_argument("--out", default=str(ROOT / "bench" / "results" / "batch_scaling.json"))
    a = p.parse_args(argv)
    if a.quick:
        a.min_episodes, a.time_limit, a.report_episodes, a.rounds = 16, a.time_limit or 10.0, 100, 1
    suite = _suite(Path(a.suite), a.min_episodes, a.time_limit)
    print(
        f"batch scaling: suite {suite.name}, {len(suite.episodes())} episodes, {a.workers} workers "
        f"({platform.processor() or platform.machine()})",
        flush=True,
    )
    par_before = effective_parallelism(a.workers)
    print(f"  effective parallelism before: {par_before:.2f} of {a.workers} cores", flush=True)
    with tempfile.TemporaryDirectory(prefix="sctest-bench-") as tmp:
        ex = measure_executors(suite, a.workers, Path(tmp), a.rounds)
        par_after = effective_parallelism(a.workers)
        print(f"  effective parallelism after: {par_after:.2f} of {a.workers} cores", flush=True)
        rep = measure_report(a.report_episodes, Path(tmp))
    targets = {
        "process_vs_serial_min": 1.8 if a.workers >= 2 else None,
        "ray_vs_process_min": 0.85,
        "report_seconds_max": 60.0,
        "report_bytes_max": 20e6,
    }
    met = {
        "process_vs_serial": ex["speedup_process_vs_serial"] >= 1.8 if a.workers >= 2 else None,
        "ray_vs_process": ex["ray_vs_process"] >= 0.85 if ex["episodes"] >= 100 else None,
        "report_time": rep["seconds"] < 60.0 if rep["episodes"] >= 1000 else None,
        "report_size": rep["bytes"] < 20e6 if rep["episodes"] >= 1000 else None,
    }
    print(
        f"speedup process/serial {ex['speedup_process_vs_serial']:.2f}x, ray/serial "
        f"{ex['speedup_ray_vs_serial']:.2f}x, ray/process {ex['ray_vs_process']:.2f} "
        f"({ex['ray_vs_process_excluding_start']:.2f} without Ray's start); pool with spawn "
        f"{ex['speedup_process_spawn_vs_serial']:.2f}x serial ({ex['start_method']} / spawn "
        f"{ex['process_vs_process_spawn']:.2f}); identical results: "
        f"{ex['identical']}"
    )
    print(f"targets met: {met}")
    result = {
        "benchmark": "batch_scaling",
        "when": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "machine": {
            "cores": default_workers(),
            "effective_parallelism": {"before": par_before, "after": par_after},
            "python": platform.python_version(),
            "platform": platform.platform(),
        },
        "suite": str(a.suite),
        "executors": ex,
        "report": rep,
        "targets": targets,
        "met": met,
    }
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
