"""``sctest evaluate-style``: the style-fidelity evaluation (docs/fidelity.md).

::

    sctest evaluate-style style_models/pretrained runs/lord-s1 --demos data/lord-training --out runs/fidelity
    sctest evaluate-style models/s0 models/s1 --demos data/lord-persons --scenes 4 --seeds 2 \
        --out runs/fidelity
    sctest evaluate-style models/s0 --train-seeds 2 --demos data/lord-persons --out runs/fidelity

Imports torch, pybullet and matplotlib only when the command runs.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from harness.errors import ConfigError


def _ints(text: str, flag: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(
            f"{flag} {text!r}: expected comma-separated integers, e.g. 1,3,10", path=flag, value=text
        ) from None


def cmd_evaluate_style(args: argparse.Namespace) -> int:
    """Run the evaluation and print where its outputs are."""
    import torch

    torch.set_num_threads(args.threads)
    from style_models.fidelity.evaluate import DEFAULT_NEW_PERSONS, evaluate

    if args.scenes < 0:
        raise ConfigError(
            "need at least one held-out scene", path="--scenes", value=args.scenes, expected=">= 1"
        )
    baselines = (
        [] if args.baselines.strip() in ("", "none") else [b.strip() for b in args.baselines.split(",")]
    )
    new = [] if args.no_new_persons else (args.new_person or list(DEFAULT_NEW_PERSONS))
    res = evaluate(
        args.model,
        args.demos,
        args.out,
        scenes=args.scenes or None,
        unseen=[u.strip() for u in args.unseen.split(",") if u.strip()] if args.unseen else None,
        jobs=args.jobs,
        seeds=args.seeds,
        ks=_ints(args.k, "--k"),
        baselines=baselines,
        new_persons=new,
        paper=args.paper,
        window=args.window,
        prefix=args.prefix,
        horizon=args.horizon,
        per_person=args.per_person,
        train_seeds=args.train_seeds,
        baseline_epochs=args.baseline_epochs,
        ceiling_seeds=args.ceiling_seeds,
        plots=not args.no_plots,
        stream=sys.stderr,
    )
    print(
        f"{args.out}/figures.json, {args.out}/fidelity.md"
        + "".join(f", {args.out}/{p}" for p in res.get("plots", []))
    )
    return 0


def add(sub: Any) -> None:
    """Add ``evaluate-style`` to the ``sctest`` subcommands."""
    p = sub.add_parser(
        "evaluate-style", help="measure style fidelity of LORD users against baselines (docs/fidelity.md)"
    )
    p.add_argument(
        "model",
        nargs="+",
        metavar="MODEL",
        help="LORD model directory; several = training seeds of one configuration",
    )
    p.add_argument(
        "--demos",
        required=True,
        help="the demonstrations the model was trained on (held-out scenes in its manifest)",
    )
    p.add_argument("--out", required=True, help="directory for figures.json, fidelity.md and the plots; run "
                   "again into it after an interruption, it reads what it recorded and trained")
    p.add_argument(
        "--scenes", type=int, default=4, help="held-out scenes to drive (the first N; default 4; 0: all)"
    )
    p.add_argument("--seeds", type=int, default=2, help="seeds per held-out scene and user (default 2)")
    p.add_argument(
        "--ceiling-seeds", type=int, help="seeds of the synthetic ceiling recordings (default --seeds)"
    )
    p.add_argument("--k", default="1,3,10", help="few-shot demonstration counts (default 1,3,10)")
    p.add_argument("--baselines", default="bc,cvae", help="baselines to train and compare: bc,cvae or none")
    p.add_argument(
        "--new-person",
        action="append",
        metavar="LABEL=SPEC{params}",
        help="an unseen person to record for the few-shot figures, e.g. "
        "'w2=synthetic:sinusoid{amplitude: 0.3}' (repeatable; default: a slower sinusoid and "
        "shaky_weaver)",
    )
    p.add_argument(
        "--unseen", help="comma-separated unseen persons for the few-shot rows (default: every unseen label)"
    )
    p.add_argument(
        "--jobs", type=int, default=1, help="worker processes for the pybullet recordings (default 1)"
    )
    p.add_argument("--no-new-persons", action="store_true", help="only the dataset's own unseen persons")
    p.add_argument("--paper", action="store_true", help="add the paper's form (lord-paper:<person>) rows")
    p.add_argument(
        "--train-seeds",
        type=int,
        default=0,
        help="train more seeds of the first MODEL's configuration until there are this many models",
    )
    p.add_argument(
        "--window", type=int, default=64, help="window length of the figures [frames] (default 64)"
    )
    p.add_argument(
        "--prefix",
        type=int,
        default=64,
        help="frames shown before the pre-recorded rollout (default 64; 0 skips the test)",
    )
    p.add_argument("--horizon", type=int, default=150, help="pre-recorded rollout steps (default 150)")
    p.add_argument(
        "--per-person",
        type=int,
        default=4,
        help="recordings per person and split in the pre-recorded test (default 4)",
    )
    p.add_argument(
        "--baseline-epochs", type=int, help="baseline training epochs (default: the LORD driver's)"
    )
    p.add_argument("--no-plots", action="store_true", help="skip the plots")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.set_defaults(func=cmd_evaluate_style)


def cmd_check_person(args: argparse.Namespace) -> int:
    """Run the check of one new person's LORD user and print its verdicts and where its outputs are."""
    import torch

    torch.set_num_threads(args.threads)
    from style_models.fidelity.person import check_person

    res = check_person(
        args.model,
        args.demos,
        args.out,
        label=args.label,
        ks=_ints(args.k, "--k"),
        seeds=args.seeds,
        methods=[m.strip() for m in args.methods.split(",") if m.strip()] if args.methods else None,
        compare=[p.strip() for p in args.compare.split(",") if p.strip()] if args.compare else None,
        window=args.window,
        jobs=args.jobs,
        plots=not args.no_plots,
        stream=sys.stderr,
    )
    for row, v in res["verdicts"].items():
        print(f"{row}: trust {v['trust']} (nearest {v['nearest']}, share of resamples {v['own_share']:.2f}"
              f"{'; its code lies outside the trained codes' if v['outside_trained_codes'] else ''})")
    plots = "".join(f", {args.out}/{p}" for p in res.get("plots", []))
    print(f"{args.out}/person.json, {args.out}/person.md{plots}")
    return 0


def add_check_person(sub: Any) -> None:
    """Add ``check-person`` to the ``sctest`` subcommands."""
    p = sub.add_parser(
        "check-person",
        help="does a new person's LORD user (lord:demos=DIR) drive like their held-out recordings? "
        "(docs/fidelity.md)",
    )
    p.add_argument("model", metavar="MODEL", help="LORD model directory (e.g. style_models/pretrained)")
    p.add_argument("--demos", required=True, help="the person's recordings: train ones for the code, "
                   "held-out "
                   "ones (split test) to compare with, each on a scene of its manifest (sctest demos import "
                   "... --held-out FILES --scenario SCENARIO.yaml)")
    p.add_argument("--out", required=True, help="directory for person.json, person.md and the plots; "
                   "run again "
                   "into it after an interruption, it reads what it recorded")
    p.add_argument("--label", help="the person, when --demos holds several")
    p.add_argument("--k", default="1,3", help="train recordings the code is found from (default 1,3)")
    p.add_argument("--seeds", type=int, default=2, help="drives of each held-out scene per row (default 2)")
    p.add_argument("--methods", help="how the twin is found, comma-separated: adapt (the code and its own "
                   "output layer; rows lord@k), optimise (the code alone; lord-opt@k), encoder (lord-enc@k); "
                   "default all three (adapt left out for a model with a path and a hand)")
    p.add_argument("--compare", help="comma-separated built-in persons to compare with (default: the model's "
                   "synthetic trained persons)")
    p.add_argument("--window", type=int, default=64,
                   help="window length of the figures [frames] (default 64)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes for the recordings (default 1)")
    p.add_argument("--no-plots", action="store_true", help="skip the plots")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.set_defaults(func=cmd_check_person)
