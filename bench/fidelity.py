"""evaluate-style: what its training and few-shot users cost, against the settings they replaced.

Measured in one run, interleaved, on one thread:

* a training step of each baseline (``style_models.fidelity.baselines``:
  the real networks and likelihood head at the shipped model's sizes,
  batch 256): BC and the CVAE with ``torch.optim.Adam(fused=True)`` against
  the single-tensor Adam they used before; the CVAE with its encoder at the
  LORD style encoder's width (``gen_hidden``) against the driver's width
  (256) it had before;
* a new person's ``lord:demos=...`` user (K = 3, the shipped model) made in
  a fresh process's state with the code cache empty (the default ``method:
  adapt``: the code, then the person's own head) against the same with
  both already cached (``style_models.lord.codecache``).

Writes ``bench/results/fidelity.json`` and the "## evaluate-style" section of
``docs/performance.md`` (a rerun replaces that section only).

    python bench/fidelity.py [--model DIR] [--demos DIR] [--quick]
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

from doc_section import cpu  # noqa: E402


def training_steps(card: dict, steps: int, repeats: int) -> dict:
    """Seconds per training step of each variant (fastest of ``repeats`` interleaved runs)."""
    import torch

    from style_models.fidelity.baselines import ENC_FEATURES, _nets, baseline_config
    from style_models.lord import head
    from style_models.lord.features import driver_width

    torch.set_num_threads(1)
    base = baseline_config(card["config"])
    persons = len(card["persons"]) + len(card["config"].get("population", []))
    width = driver_width(base["history"], base.get("clearance", False))
    g = torch.Generator().manual_seed(0)
    b = base["batch"]
    x = torch.randn(b, width, generator=g)
    win = torch.randn(b, base["window"], ENC_FEATURES, generator=g)
    target = torch.rand(b, 2, generator=g) * 2 - 1
    prev = torch.rand(b, 2, generator=g) * 2 - 1
    y = torch.randint(0, persons, (b,), generator=g)
    variants = {
        "bc, single-tensor Adam (before)": ("bc", base, {"foreach": False}),
        "bc, fused Adam (now)": ("bc", base, {"fused": True}),
        "cvae, encoder 256 wide, single-tensor Adam (before)": ("cvae", {**base, "enc_hidden": 256},
                                                                {"foreach": False}),
        "cvae, encoder 256 wide, fused Adam": ("cvae", {**base, "enc_hidden": 256}, {"fused": True}),
        f"cvae, encoder {base['enc_hidden']} wide, fused Adam (now)": ("cvae", base, {"fused": True}),
    }
    built = {}
    for name, (kind, cfg, opt_kw) in variants.items():
        torch.manual_seed(0)
        model = _nets()(kind, cfg, persons)
        built[name] = (kind, cfg, model, torch.optim.Adam(model.parameters(), lr=1e-3, **opt_kw))

    def step(kind, cfg, model, opt) -> None:
        if kind == "bc":
            c = torch.nn.functional.one_hot(y, persons).float()
            kl = torch.zeros(())
        else:
            mu, logvar = model.encoder(win)
            c = mu + torch.exp(0.5 * logvar) * torch.randn(mu.shape, generator=g)
            kl = (0.5 * (mu**2 + logvar.exp() - 1.0 - logvar).sum(1)).mean()
        nll = head.nll(model.driver(x, c), target, prev, cfg["components"], cfg["sigma_min"]).sum(1).mean()
        loss = nll + cfg["beta"] * kl
        opt.zero_grad()
        loss.backward()
        opt.step()

    best = {name: float("inf") for name in built}
    for _ in range(repeats):
        for name, v in built.items():
            for _ in range(5):
                step(*v)
            t0 = time.perf_counter()
            for _ in range(steps):
                step(*v)
            best[name] = min(best[name], (time.perf_counter() - t0) / steps)
    return {"batch": b, "steps": steps, "repeats": repeats, "seconds_per_step": best}


def few_shot_user(model_dir: str | None, demos: str, repeats: int) -> dict:
    """Seconds to make ``lord:demos=...`` (K = 3) with the code cache empty and with it filled."""
    import torch

    from harness.registry import make_user
    from style_models.demos import Demonstrations
    from style_models.lord import user as U

    torch.set_num_threads(1)
    d = Demonstrations.load(demos)
    person = next(p for p in ("gentle_weaver", "quick_weaver") if p in d.labels)
    tmp = Path(tempfile.mkdtemp(prefix="bench-fidelity-"))
    sub = tmp / "demos"
    d.select(d.label == person).save(sub)
    params = {"k": 3} | ({"model": model_dir} if model_dir else {})
    cold, warm = [], []
    for r in range(repeats):
        os.environ["SCTEST_CACHE"] = str(tmp / f"cache{r}")
        for bucket in (cold, warm):  # the first finds the code and stores it, the second reads it
            U._CODES.clear()  # a new process's state
            t0 = time.perf_counter()
            make_user(f"lord:demos={sub}", params)
            bucket.append(time.perf_counter() - t0)
    return {"person": person, "k": 3, "cold_s": float(np.median(cold)), "cached_s": float(np.median(warm))}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", help="LORD model directory (default: the shipped one)")
    p.add_argument("--demos", default=str(ROOT / "data" / "lord-training"),
                   help="a dataset holding gentle_weaver or quick_weaver (default: data/lord-training)")
    p.add_argument("--quick", action="store_true")
    args = p.parse_args()
    from style_models.lord.user import load_cached

    _, card = load_cached(args.model)
    steps, repeats = (20, 2) if args.quick else (100, 5)
    res = {
        "training": training_steps(card, steps, repeats),
        "cpu_count": os.cpu_count(),
        "cpu": cpu(),
        "when": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    if Path(args.demos).exists():
        res["few_shot_user"] = few_shot_user(args.model, args.demos, 1 if args.quick else 3)
    out = ROOT / "bench" / "results" / "fidelity.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    sps = res["training"]["seconds_per_step"]
    names = list(sps)
    bc0, bc1 = sps[names[0]], sps[names[1]]
    cv0, cv_now = sps[names[2]], sps[names[4]]
    lines = [
        "",
        "## evaluate-style",
        "",
        f"`python bench/fidelity.py` ({res['when']}, {res['cpu']}, {res['cpu_count']} cores shared "
        f"with other work; one thread, batch {res['training']['batch']}, fastest of {repeats} interleaved "
        f"runs of {steps} steps).",
        "",
        "| baseline training step | ms | against the first row of its kind |",
        "|---|---|---|",
    ]
    for name in names:
        ref = bc0 if name.startswith("bc") else cv0
        lines.append(f"| {name} | {1e3 * sps[name]:.2f} | {ref / sps[name]:.2f}x |")
    lines += [
        "",
        f"BC is {bc0 / bc1:.2f}x and the CVAE {cv0 / cv_now:.2f}x quicker a step than before, alone on a "
        "core; what the whole evaluation costs is in docs/fidelity.md (\"Cost\").",
        "",
    ]
    if "few_shot_user" in res:
        f = res["few_shot_user"]
        lines[-1:-1] = ["", f"A new person's `lord:demos=...` user (K = {f['k']}, {f['person']}, the default "
                        f"`method: adapt`: their code, then their own head): {f['cold_s']:.2f} s "
                        f"with the code cache empty, {f['cached_s']:.3f} s with both cached "
                        f"({f['cold_s'] / f['cached_s']:.0f}x); every process after the first reads them."]
    from doc_section import write_section

    write_section("evaluate-style", lines[2:])
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
