"""LORD style model: training time per epoch and inference cost per control step.

Inference: the ``lord:<person>`` user's ``act`` on recorded-like observations
(a kinematic loop, no physics), at batch 1, on one thread and on all cores;
and the driver network alone at batch 1 and batched (64), each against the
planner user's ``act`` measured in the same run (the baseline: a user that
costs next to nothing). Training: seconds per epoch of each stage on a small
dataset recorded here (or ``--demos DIR``), and Stage 2 beside the driver
(``jobs`` 2) against stage after stage (``jobs`` 1). Writes ``bench/results/lord.json``
and appends a "## LORD" section to ``docs/performance.md`` (a rerun replaces that section only).

    python bench/lord.py [--model DIR] [--demos DIR] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT / "tests" / "style_models"))

from doc_section import cpu  # noqa: E402


def _time(fn, n: int) -> float:
    """Median seconds of ``fn()`` over ``n`` calls (after 5 warm-up calls)."""
    for _ in range(5):
        fn()
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def inference(model_dir: str | None, n: int) -> dict:
    import sm_kinematic as K
    import torch

    from harness.registry import make_user
    from style_models.lord.user import DEFAULT_MODEL, PRIOR, LordUser, adapt_head, embed_demos, load_cached

    model, card = load_cached(model_dir)
    person = card["persons"][0]
    path = K.straight(14.0)
    out: dict = {"person": person}
    # every observation with a 180-ray scan that sees a wall ahead (what a clearance: true model reads)
    import dataclasses

    from style_models.base import clearance

    angles = np.linspace(-np.pi, np.pi, 180, endpoint=False)
    angles.setflags(write=False)  # as the world hands them out (style_models.base caches their cos, sin)
    wall = np.where(np.abs(angles) < 0.6, 1.5 / np.maximum(np.cos(angles), 1e-3), 8.0)
    obs = [dataclasses.replace(K.observation((1.0 + 0.05 * k, 4.0, 0.0), path, step=k, velocity=(0.5, 0.0)),
                               scan=wall, scan_angles=angles) for k in range(n + 5)]
    planner = make_user("planner")
    planner.reset(K.scenario(), np.random.default_rng(0))
    it = iter(obs * 3)
    out["planner_act_ms"] = 1e3 * _time(lambda: planner.act(next(it)), n)
    out["clearance"] = bool(model.cfg.clearance)
    out["history"] = int(model.cfg.history)
    out["clearance_ms"] = 1e3 * _time(lambda: clearance(obs[0]), n)
    spec = {"model": str(model_dir or DEFAULT_MODEL)}
    out["joint_hold"], out["speed_floor"] = bool(model.cfg.joint_hold), bool(model.cfg.speed_floor)
    for threads in (1, os.cpu_count() or 1):
        torch.set_num_threads(threads)
        user = make_user(f"lord:{person}", spec)  # drawn as the card says (the shipped: joint, floored)
        user.reset(K.scenario(), np.random.default_rng(0))
        it = iter(obs * 3)
        out[f"act_ms_threads{threads}"] = 1e3 * _time(lambda u=user, it=it: u.act(next(it)), n)
        user.reset(K.scenario(), np.random.default_rng(0))
        it = iter(obs * 3)
        out[f"features_ms_threads{threads}"] = 1e3 * _time(lambda u=user, it=it: u.features(next(it)), n)
        x = user.features(obs[0])
        out[f"driver_batch1_ms_threads{threads}"] = 1e3 * _time(lambda u=user, x=x: u.outputs(x), n)

        def every_call(u=user, x=x):  # the code's constants (Driver.constants) made again at every call
            with torch.no_grad():
                return model.drive(model.norm_driver(torch.from_numpy(x)), u._style).double().numpy()

        out[f"driver_every_call_batch1_ms_threads{threads}"] = 1e3 * _time(every_call, n)
        params = model.drive_constants(user._style)  # once, but on the parameters themselves (autograd's)

        def on_params(x=x, c=params):  # the control step before 2026-12-17's second change
            with torch.no_grad():
                return model.driver.run(model.norm_driver(torch.from_numpy(x)), c).double().numpy()

        out[f"driver_on_params_batch1_ms_threads{threads}"] = 1e3 * _time(on_params, n)
        xb = np.repeat(x, 64, axis=0)
        t = _time(lambda u=user, xb=xb: u.outputs(xb), max(20, n // 10))
        out[f"driver_batch64_ms_per_step_threads{threads}"] = 1e3 * t / 64
    torch.set_num_threads(1)
    out["act_vs_planner"] = out["act_ms_threads1"] / out["planner_act_ms"]
    # the card's draws against the axes drawn apart, unfloored (before session 16), interleaved in rounds
    users = {"card": make_user(f"lord:{person}", spec),
             "apart": make_user(f"lord:{person}", {**spec, "joint_hold": False, "speed_floor": False})}
    times: dict[str, list[float]] = {k: [] for k in users}
    for _ in range(5):
        for k, u in users.items():
            u.reset(K.scenario(), np.random.default_rng(0))
            it = iter(obs * 3)
            times[k].append(_time(lambda u=u, it=it: u.act(next(it)), max(40, n // 5)))
    out["act_card_draws_ms"] = 1e3 * float(np.median(times["card"]))
    out["act_apart_draws_ms"] = 1e3 * float(np.median(times["apart"]))
    out["card_vs_apart_draws"] = out["act_card_draws_ms"] / out["act_apart_draws_ms"]
    # a new person's code from K = 3 demonstrations (lord:demos=...), once per objective
    few = sorted((Path(model_dir or DEFAULT_MODEL) / "few_shot").glob("*/demos.npz"))
    if few:
        from style_models.demos import Demonstrations

        d = Demonstrations.load(few[0].parent)
        out["embed_person"] = d.labels[0]
        embed_demos(model, card, d, k=3, steps=5)  # warm-up, not timed
        out["embed_prior"] = PRIOR
        for key, prior in (("embed_k3_s_no_prior", 0.0), ("embed_k3_s", PRIOR)):
            t0 = time.perf_counter()
            code = embed_demos(model, card, d, k=3, prior=prior)
            out[key] = time.perf_counter() - t0
        if not model.cfg.hand_rows:  # the person's own head (method adapt, the default), under that code
            t0 = time.perf_counter()
            own = adapt_head(model, code, d, k=3)
            out["adapt_k3_s"] = time.perf_counter() - t0
            # the driver at batch 1 with its own head against the model's, interleaved in rounds: the same
            # operations on other weights (an act would time the draws too, which follow each head's outputs)
            pair = {"own_head": LordUser(model, card, code, head=own),
                    "model_head": LordUser(model, card, code)}
            times = {k: [] for k in pair}
            for _ in range(5):
                for k, u in pair.items():
                    u.reset(K.scenario(), np.random.default_rng(0))
                    xs = u.features(obs[0])
                    times[k].append(_time(lambda u=u, xs=xs: u.outputs(xs), max(40, n // 5)))
            out["driver_own_head_ms"] = 1e3 * float(np.median(times["own_head"]))
            out["driver_model_head_ms"] = 1e3 * float(np.median(times["model_head"]))
            out["own_vs_model_head"] = out["driver_own_head_ms"] / out["driver_model_head_ms"]
    return out


def training(demos: str | None, quick: bool) -> dict:
    import torch

    from style_models.lord.config import LordConfig
    from style_models.lord.train import train

    torch.set_num_threads(1)
    tmp = Path(tempfile.mkdtemp())
    if demos is None:
        from style_models.recording import draw_scenes, generate

        scenes = draw_scenes(["open_room"], 4 if quick else 8, seed=0, n_test=1, nominal=False,
                             distance=(3.0, 6.0))
        d = generate([f"synthetic:person={p}" for p in ("steady", "weaver", "tremor")], scenes, seed=0)
        d.save(tmp / "demos")
        demos = str(tmp / "demos")
    from style_models.lord.pretrained import SETTINGS

    loop_scenes = 2 if quick else 4
    keys = ("gen_hidden", "sigma_min", "dagger_rounds", "code_noise", "driver_code_lr", "history",
            "clearance", "clearance_dropout")
    shipped = {k: SETTINGS[k] for k in keys}
    cfg = LordConfig(**shipped, stage1_epochs=2, stage2_epochs=2, driver_epochs=2, eval_seeds=0,
                     dagger_epochs=2, dagger_scenes=loop_scenes)
    card = train(demos, tmp / "model", cfg, stream=None, evaluate=False)
    r = card["dagger"][0]
    episodes = len(card["persons"]) * loop_scenes
    # Stage 2 beside the driver's epochs (jobs > 1) against stage after stage (jobs 1), the same epochs
    # (no closed-loop round: its processes would share the two cores); the same bits either way (tested)
    n = 3 if quick else 8
    both = cfg.model_copy(update={"stage2_epochs": n, "driver_epochs": n, "dagger_rounds": 0})
    beside = {}
    for jobs in (1, 2):
        c = train(demos, tmp / f"beside{jobs}", both, stream=None, evaluate=False, jobs=jobs)
        beside[f"jobs{jobs}_s"] = c["training_time_s"]
    beside["epochs"] = {"stage1": both.stage1_epochs, "stage2": n, "driver": n}
    beside["ratio"] = beside["jobs1_s"] / beside["jobs2_s"]
    return {"dataset": card["dataset"], "seconds_per_epoch": card["seconds_per_epoch"], "threads": 1,
            "closed_loop": {"episodes": episodes, "seconds": r["seconds"], "driven_steps": r["driven_steps"],
                            "seconds_per_episode": r["seconds"] / episodes, "jobs": 1},
            "stage2_beside": beside,
            "config": "the shipped model's settings (pretrained.SETTINGS) with 2 epochs a stage"}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", help="model directory (default: the shipped one)")
    p.add_argument("--demos", help="dataset to time training on (default: a small one recorded here)")
    p.add_argument("--quick", action="store_true")
    args = p.parse_args()
    n = 200 if args.quick else 1000
    res = {"inference": inference(args.model, n), "training": training(args.demos, args.quick),
           "cpu_count": os.cpu_count(), "cpu": cpu(), "when": time.strftime("%Y-%m-%d %H:%M:%S")}
    from style_models.lord.checkpoint import WEIGHTS
    from style_models.lord.user import DEFAULT_MODEL

    w = Path(args.model or DEFAULT_MODEL) / WEIGHTS
    res["checkpoint_mb"] = w.stat().st_size / 2**20
    out = ROOT / "bench" / "results" / "lord.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    inf, tr = res["inference"], res["training"]
    bs = tr["stage2_beside"]
    c = os.cpu_count()
    lines = [
        "",
        "## LORD",
        "",
        f"`python bench/lord.py` ({res['when']}, {res['cpu']}, {c} cores shared with other work; medians).",
        "",
        "| per control step | 1 thread | all cores |",
        "|---|---|---|",
        f"| `lord:` user `act` (features, driver, sampling) | {inf['act_ms_threads1']:.3f} ms | "
        f"{inf[f'act_ms_threads{c}']:.3f} ms |",
        f"| its input (`LordUser.features`: the history pushed, `driver_features`, the clearance) | "
        f"{inf['features_ms_threads1']:.3f} ms | {inf[f'features_ms_threads{c}']:.3f} ms |",
        f"| driver network, batch 1 | {inf['driver_batch1_ms_threads1']:.3f} ms | "
        f"{inf[f'driver_batch1_ms_threads{c}']:.3f} ms |",
        f"| driver network, batch 1, the code's constants made at every call (baseline of the row above) | "
        f"{inf['driver_every_call_batch1_ms_threads1']:.3f} ms | "
        f"{inf[f'driver_every_call_batch1_ms_threads{c}']:.3f} ms |",
        "| driver network, batch 1, constants once but the parameters themselves under `no_grad` "
        f"(baseline of the first driver row) | {inf['driver_on_params_batch1_ms_threads1']:.3f} ms | "
        f"{inf[f'driver_on_params_batch1_ms_threads{c}']:.3f} ms |",
        f"| driver network, batch 64, per step | {inf['driver_batch64_ms_per_step_threads1']:.4f} ms | "
        f"{inf[f'driver_batch64_ms_per_step_threads{c}']:.4f} ms |",
        f"| lidar clearance input (`clearance: true` models only; 180 rays; inside the `act` row when "
        f"the model has it) | {inf['clearance_ms']:.3f} ms | |",
        f"| baseline: `planner` user `act` | {inf['planner_act_ms']:.3f} ms | |",
        f"| `lord:` act, the card's draws (joint_hold {inf['joint_hold']}, speed_floor "
        f"{inf['speed_floor']}), interleaved with the next row | {inf['act_card_draws_ms']:.3f} ms | |",
        f"| baseline: `lord:` act, the axes drawn apart, unfloored (before session 16) | "
        f"{inf['act_apart_draws_ms']:.3f} ms | |",
        "",
        f"`lord:` act / planner act: {inf['act_vs_planner']:.0f}x; the card's draws / the axes drawn apart: "
        f"{inf['card_vs_apart_draws']:.2f}x; the driver at batch 1 (the code's "
        "constants made once per episode, the weights detached from autograd, in `inference_mode`: the same "
        "bits, tested) "
        f"{inf['driver_every_call_batch1_ms_threads1'] / inf['driver_batch1_ms_threads1']:.2f}x quicker than "
        "with the constants made at every call and "
        f"{inf['driver_on_params_batch1_ms_threads1'] / inf['driver_batch1_ms_threads1']:.2f}x quicker than "
        "with them made once but on the parameters themselves; target 0.5 ms per "
        f"step at batch 1 on one thread (this model: {inf['history']} steps of history, "
        + ("the lidar clearance included in its act" if inf["clearance"] else "no lidar clearance input")
        + "). "
        f"Checkpoint {res['checkpoint_mb']:.1f} MB (target 20 MB).",
        "",
        "Training, seconds per epoch on one thread ("
        f"{tr['dataset']['train_windows']} windows, {tr['dataset']['driver_samples']} driver samples): "
        + ", ".join(f"{k} {v:.2f} s" for k, v in tr["seconds_per_epoch"].items())
        + ". Epochs grow faster than the windows (the shipped model's 62620 windows: stage1 5.0 s an epoch); "
        "its training time is in its model card.",
        "",
        "Stage 2 beside the driver's epochs (`jobs` 2, a thread on the second core) against stage after "
        f"stage (`jobs` 1), {bs['epochs']['stage2']} epochs of each and the same Stage 1, the same bits: "
        f"{bs['jobs2_s']:.2f} s against {bs['jobs1_s']:.2f} s ({bs['ratio']:.2f}x quicker; at most "
        "(stage1 + stage2 + driver) / (stage1 + driver)).",
        "",
        f"Closed-loop round (pybullet, one process): {tr['closed_loop']['seconds']:.1f} s for "
        f"{tr['closed_loop']['episodes']} episodes ({tr['closed_loop']['driven_steps']} steps), "
        f"{tr['closed_loop']['seconds_per_episode']:.2f} s per episode; the shipped model drives "
        "19 persons (6 named + the population) x 30 scenes.",
        "",
    ]
    if "embed_person" in inf:
        p0, p1 = inf["embed_k3_s_no_prior"], inf["embed_k3_s"]
        lines[-1:-1] = ["", f"A new person's code from K = 3 demonstrations (`lord:demos=...`, 300 steps, "
                        f"{inf['embed_person']}): {p1:.2f} s with the pull toward the trained codes "
                        f"(`prior` {inf['embed_prior']:g}), {p0:.2f} s without ({p1 / p0:.2f}x; the pull "
                        "adds one distance to each trained code a step); once per user, cached."]
        if "adapt_k3_s" in inf:
            lines[-1:-1] = ["", f"Their own head (`method: adapt`, the default; 600 full-batch steps on the "
                            f"3 demonstrations): {inf['adapt_k3_s']:.2f} s more, once per user, cached. The "
                            f"driver network at batch 1 with it: {inf['driver_own_head_ms']:.3f} ms against "
                            f"{inf['driver_model_head_ms']:.3f} ms with the model's head, interleaved "
                            f"({inf['own_vs_model_head']:.2f}x; the same operations on other weights)."]
    from doc_section import write_section

    write_section("LORD", lines[2:])
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
