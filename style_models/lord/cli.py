"""``sctest train lord``: train the LORD style model on a demonstrations dataset.

::

    sctest train lord --demos data/persons --out models/lord
    sctest train lord --demos data/persons --out models/lord --set driver_epochs=40 --set history=24
    sctest train lord --demos data/persons --out models/lord --config lord.yaml
    sctest train lord --demos data/persons --out models/lord --evaluate-only --set speed_floor=true

Run the same command again after an interruption: it resumes from the last
finished epoch. Imports torch only when the command runs.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from harness.errors import ConfigError


def _sets(args: argparse.Namespace) -> dict[str, Any]:
    """The ``--set KEY=VALUE`` settings, values read as YAML."""
    import yaml

    data: dict[str, Any] = {}
    for item in args.set or []:
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE", path="--set", value=item)
        data[key] = yaml.safe_load(value)
    return data


def _config(args: argparse.Namespace) -> Any:
    import yaml
    from pydantic import ValidationError

    from style_models.lord.config import LordConfig

    data: dict[str, Any] = {}
    if args.config:
        try:
            with open(args.config) as fh:
                data = yaml.safe_load(fh) or {}
        except OSError as e:
            raise ConfigError(f"cannot read ({e.strerror})", file=args.config) from None
    data.update(_sets(args))
    if args.seed is not None:
        data["seed"] = args.seed
    if args.persons:
        data["persons"] = [p.strip() for p in args.persons.split(",") if p.strip()]
    if args.population:
        data["population"] = [p.strip() for p in args.population.split(",") if p.strip()]
    if args.few_shot:
        data["eval_few_shot"] = [p.strip() for p in args.few_shot.split(",") if p.strip()]
    if args.tiny:
        return LordConfig.tiny(**data)
    try:
        return LordConfig.model_validate(data)
    except ValidationError as e:
        err = e.errors(include_url=False)[0]
        loc = ".".join(str(p) for p in err["loc"])
        raise ConfigError(f"{err['msg']} (value {err.get('input')!r}); valid keys: "
                          f"{', '.join(LordConfig.model_fields)}", file=args.config, path=loc,
                          value=err.get("input")) from None


def cmd_train_lord(args: argparse.Namespace) -> int:
    """Train, write the model and its card, print where."""
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    from style_models.lord.train import reevaluate, train

    if args.evaluate_only:
        card = reevaluate(args.demos, args.out, use=_sets(args))  # how the users draw: USE_FIELDS only
        print(f"evaluated {args.out} again in {card['evaluation_time_s']:.0f} s -> {args.out}/model.json",
              file=sys.stderr)
        return 0
    cfg = _config(args)
    card = train(args.demos, args.out, cfg, evaluate=not args.no_eval, keep_state=args.keep_state, jobs=args.jobs)
    assert card is not None
    print(f"trained {len(card['persons'])} persons ({', '.join(card['persons'])}) in "
          f"{card['training_time_s']:.0f} s -> {args.out}/model.pt, {args.out}/model.json", file=sys.stderr)
    return 0


def add(sub: Any) -> None:
    """Add ``train`` (with the ``lord`` model) to the ``sctest`` subcommands."""
    t = sub.add_parser("train", help="train a style model on demonstrations")
    models = t.add_subparsers(dest="model", required=True, metavar="MODEL")
    p = models.add_parser("lord", help="the LORD style space and driver (docs/style-model.md)")
    p.add_argument("--demos", required=True, help="demonstrations directory (sctest demos generate)")
    p.add_argument("--out", required=True, help="model directory to write (resumed when it holds a state)")
    p.add_argument("--config", help="YAML file of LordConfig settings")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="one LordConfig setting")
    p.add_argument("--seed", type=int, help="training seed (default 0)")
    p.add_argument("--persons", help="comma-separated labels to train on (default: all)")
    p.add_argument("--few-shot", help="comma-separated unseen labels for the few-shot figure")
    p.add_argument("--population", help="comma-separated labels trained on to fill the style space, neither "
                   "driven nor compared with in the model card's figures")
    p.add_argument("--tiny", action="store_true", help="the tests' tiny configuration (seconds)")
    p.add_argument("--no-eval", action="store_true", help="skip the model card's figures")
    p.add_argument("--evaluate-only", action="store_true", help="compute the card's figures of the model "
                   "already in --out again (its weights are kept; --demos must be its training dataset); "
                   "--set then takes only how its users draw (joint_hold, speed_floor)")
    p.add_argument("--keep-state", action="store_true", help="keep train_state.* after training")
    p.add_argument("--threads", type=int, help="torch threads (default: torch's)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes of the closed-loop rounds "
                   "(dagger_rounds); 2 or more also trains Stage 2 in a thread beside the driver (the "
                   "numbers do not depend on it)")
    p.set_defaults(func=cmd_train_lord)
