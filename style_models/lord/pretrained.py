"""Rebuild the shipped default model in ``style_models/pretrained/`` with one command.

    python -m style_models.lord.pretrained                     # record the persons if missing, then train
    python -m style_models.lord.pretrained --seed 1 --out runs/lord-s1   # the second training seed
    python -m style_models.lord.pretrained --no-population --out runs/six   # the six persons alone
    python -m style_models.lord.pretrained --no-clearance --history 20 --out runs/blind
                                        # the recipe before session 12: no lidar, 20 steps of history

It records eleven built-in synthetic persons on 40 scenes each (10 held
out; seed 1) into ``data/lord-persons``, and the thirteen persons of the
training population (``style_models.synthetic.POPULATION``: other weaving
amplitudes and frequencies, other tremors, three compositions of two
styles) on the same scenes into ``data/lord-population`` (about 2.5 min
each with two jobs), merges the two into ``data/lord-training`` (``sctest
demos merge``) and trains on six named persons (``none``, ``sinusoid``,
``tremor``, ``drift``, ``slow``, ``laggy`` styles) plus the population. The
population fills the style space between the six; the in-loop figures
drive and compare with the named persons only. Five persons stay unseen
for the few-shot figure (K = 3): ``gentle_weaver`` (another amplitude),
``quick_weaver`` (another frequency), ``shaky_weaver`` (a composition none
of the population has), and ``spastic`` and ``noisy`` (styles the model
never saw).

The settings (:data:`SETTINGS`) put the head's sigma floor at 0.0002, the
noise on the style codes at 0.03 of their spread (the population's codes
lie closer together than the six's) and add one closed-loop round (the LORD
users drive the training scenes with their synthetic demonstrators as
shadow experts; ``style_models.lord.dagger``), and let the driver's
likelihood move the person codes (``driver_code_lr``), which pulls the
crowded Stage-1 codes apart, with a code encoder refitted to the moved
codes at the end (``code_encoder_epochs``). Since session 12 the driver
sees 40 steps of history and the lidar clearance (``clearance``, the free
distance ahead and the nearest hit: what the synthetic persons slow and wait
on), hidden in a quarter of its training samples (``clearance_dropout``) so
that demonstrations recorded without a lidar still give a new person's code.
Since session 16 its users draw both stick axes' hold / release / move
class together (``joint_hold``) and never push the speed axis below the
lowest their person's demonstrations show (``speed_floor``): how the users
draw, not how the model trains (the closed-loop round draws per axis as
before, ``dagger_draws: per_axis``), so the weights are those of the
recipe before, bit for bit. Everything is explained, with what it bought,
in docs/style-model.md.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from style_models.synthetic import POPULATION as _POPULATION

PERSONS = ["steady", "weaver", "tremor", "veer", "cautious", "laggy"]
UNSEEN = ["gentle_weaver", "quick_weaver", "shaky_weaver", "spastic", "noisy"]
SCENES = 40
SEED = 1
#: The shipped model's settings (everything else: ``LordConfig`` defaults).
SETTINGS = {"persons": PERSONS, "eval_few_shot": UNSEEN, "gen_hidden": 128, "eval_seeds": 2, "eval_scenes": 4,
            "sigma_min": 2e-4, "dagger_rounds": 1, "code_noise": 0.03, "driver_code_lr": 1.0,
            "code_encoder_epochs": 5, "history": 40, "clearance": True, "clearance_dropout": 0.25,
            "joint_hold": True, "speed_floor": True}
#: The training population (``style_models.synthetic.POPULATION``), recorded apart on the same scenes.
POPULATION = list(_POPULATION)
OUT = Path(__file__).resolve().parent.parent / "pretrained"


def record(out: Path, persons: list[str], jobs: int) -> int:
    """Record ``persons`` on the shipped model's scenes into ``out`` (``sctest demos generate``)."""
    from harness.cli import main as sctest

    users = ",".join(f"person={x}" for x in persons)
    return sctest(["demos", "generate", "--users", users, "--per-user", str(SCENES), "--test-fraction",
                   "0.25", "--seed", str(SEED), "--out", str(out), "--jobs", str(jobs)])


def merge(out: Path, parts: list[Path]) -> Path:
    """``out``: the parts as one dataset, made again whenever a part was recorded again."""
    from style_models.demos import Demonstrations

    merged = Demonstrations.concat([Demonstrations.load(d) for d in parts], where=[str(d) for d in parts])
    if not (out / "demos.npz").exists() or Demonstrations.load(out).content_hash() != merged.content_hash():
        merged.save(out)
    return out


def main(argv: list[str] | None = None) -> int:
    """Record (unless ``--demos`` exists) and train the shipped model."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--demos", default="data/lord-persons", help="dataset directory (recorded when missing)")
    p.add_argument("--population", default="data/lord-population",
                   help="the training population's dataset (recorded when missing; same scenes)")
    p.add_argument("--training", default="data/lord-training",
                   help="the two merged, what the model trains on (made again when a part changed)")
    p.add_argument("--no-population", action="store_true",
                   help="train on the persons alone (the recipe before session 5: "
                   "docs/style-model-experiments.md)")
    p.add_argument("--out", default=str(OUT))
    p.add_argument("--persons", default=",".join(PERSONS),
                   help="persons to train on (default: the shipped model's six); the unseen persons "
                   f"({', '.join(UNSEEN)}) not among them are recorded too and kept for the few-shot figure")
    p.add_argument("--seed", type=int, default=0, help="training seed (the shipped model: 0)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="recording and closed-loop worker processes (default: all cores; the numbers do not "
                   "depend on it)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest on a busy machine)")
    p.add_argument("--no-clearance", action="store_true",
                   help="the driver does not see the lidar clearance (clearance: false, the recipe before "
                   "session 12; the only way to train on datasets recorded before the clearance field)")
    p.add_argument("--history", type=int, default=SETTINGS["history"], metavar="N",
                   help="control steps of history the driver sees (default: %(default)s)")
    p.add_argument("--clearance-dropout", type=float, default=SETTINGS["clearance_dropout"], metavar="P",
                   help="the fraction of the driver's training samples whose clearance is hidden "
                   "(clearance_dropout), so that demonstrations without the field still fit a code "
                   "(default: %(default)s; 0: the field is required everywhere)")
    p.add_argument("--hand-rows", type=int, default=0, metavar="N",
                   help="a driver of two trunks, a path and a hand that sees the last N history rows "
                   "(hand_rows; default 0: one trunk, the shipped model; "
                   "docs/style-model-experiments.md, \"A path and a hand\")")
    p.add_argument("--hand-dropout", type=float, default=0.0, metavar="P",
                   help="with --hand-rows: the fraction of training samples whose hand output is left out "
                   "(hand_dropout; default 0)")
    p.add_argument("--hand-path-target", choices=("raw", "smoothed"), default="raw",
                   help="with --hand-dropout: a sample whose hand is left out is scored against its own "
                   "deflection (raw, the default) or the mean of the last --hand-smoothing deflections "
                   "(hand_path_target)")
    p.add_argument("--hand-noise", type=float, default=0.0, metavar="SD",
                   help="with --hand-rows: extra noise on the hand's own view of its rows in training "
                   "(hand_noise; default 0)")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    persons = [x.strip() for x in args.persons.split(",") if x.strip()]
    unseen = [x for x in UNSEEN if x not in persons]
    population = [] if args.no_population else [x for x in POPULATION if x not in persons]
    parts = [(Path(args.demos), persons + unseen)]
    if population:
        parts.append((Path(args.population), population))
    for d, who in parts:
        if not (d / "demos.npz").exists():
            rc = record(d, who, args.jobs)
            if rc:
                return rc
    from style_models.lord.config import LordConfig
    from style_models.lord.train import train

    demos = parts[0][0] if len(parts) == 1 else merge(Path(args.training), [d for d, _ in parts])
    settings = {**SETTINGS, "persons": persons, "population": population, "eval_few_shot": unseen,
                "seed": args.seed, "history": args.history, "clearance": not args.no_clearance,
                "clearance_dropout": 0.0 if args.no_clearance else args.clearance_dropout,
                "hand_rows": args.hand_rows, "hand_dropout": args.hand_dropout, "hand_noise": args.hand_noise,
                "hand_path_target": args.hand_path_target}
    card = train(demos, args.out, LordConfig.model_validate(settings), jobs=args.jobs)
    print(f"trained {len(card['persons'])} persons in {card['training_time_s']:.0f} s -> {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
