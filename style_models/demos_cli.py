"""``sctest demos``: record, import, inspect and check demonstration datasets.

::

    sctest demos generate --users person=steady,person=weaver --per-user 20 --out data/demo
    sctest demos paper --out data/paper                 # the paper's protocol (2 styles x 35)
    sctest demos import run1.csv run2.bag --label p07 --scenario scenarios/office.yaml --out data/p07
    sctest demos info data/demo
    sctest demos separability data/demo --json data/demo/separability.json
    sctest demos export data/demo --episode 3 --out ep3.csv
    sctest demos merge data/lord-persons data/lord-population --out data/lord-training
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from harness.errors import ConfigError

#: The paper's numbers (Sec. III-A).
PAPER = {"trajectories_per_style": 35, "windows": 6994, "train": 6792, "test": 202, "length": 64}


def _users(text: str) -> list[str]:
    from harness.registry import known

    out = []
    for item in [s.strip() for s in text.split(",") if s.strip()]:
        if item == "persons":
            from style_models.synthetic import PERSONS

            out += [f"synthetic:person={p}" for p in PERSONS]
        elif item == "styles":
            from style_models.styles import STYLES

            out += [f"synthetic:{s}" for s in STYLES]
        elif ":" in item or item in known("user"):
            out.append(item)
        else:
            out.append(f"synthetic:{item}")
    if not out:
        raise ConfigError("no user given", path="--users", value=text, expected="e.g. person=steady,sinusoid")
    return out


def _floats(text: str, n: int, flag: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != n:
        raise ConfigError(f"expected {n} comma-separated numbers", path=flag, value=text)
    return vals


def _progress(total: int) -> Any:
    from style_models.recording import Progress

    bar = Progress(total)
    return bar.update


def cmd_generate(args: argparse.Namespace) -> int:
    """Record users on drawn scenes and save the dataset."""
    from style_models.recording import DEFAULT_SCENARIOS, draw_scenes, generate

    users = _users(args.users)
    scenarios = [s.strip() for s in args.scenarios.split(",")] if args.scenarios else list(DEFAULT_SCENARIOS)
    scenes = draw_scenes(
        scenarios,
        args.per_user,
        seed=args.seed,
        test_fraction=args.test_fraction,
        nominal=not args.no_nominal,
        distance=_floats(args.distance, 2, "--distance"),
    )
    print(
        f"{len(users)} users x {len(scenes)} scenes ({sum(s.split == 'test' for s in scenes)} held out) "
        f"= {len(users) * len(scenes)} episodes",
        file=sys.stderr,
    )
    if args.user_param:
        from harness.cli import _parse_params

        params = _parse_params(args.user_param, "--user-param")
        users = [(u, params) for u in users]  # type: ignore[misc]
    demos = generate(
        users, scenes, seed=args.seed, jobs=args.jobs, progress=_progress(len(users) * len(scenes)),
        gui=args.gui, label=args.label,
    )
    manifest = demos.save(args.out, extra={"command": " ".join(sys.argv[1:]) or "demos generate"})
    _print_summary(demos, manifest)
    if demos.info.get("stopped"):
        print(f"{demos.info['stopped']}; the {len(demos)} recorded are saved in {args.out}", file=sys.stderr)
        return 1
    return 0


def paper_preset(
    out: str | Path, *, seed: int = 0, jobs: int = 1, per_style: int = 35, progress: bool = True
) -> tuple[Any, dict[str, Any]]:
    """The paper's protocol: ``none`` and ``sinusoid`` on the same scenes, one held out.

    Returns:
        the dataset and the window counts next to the paper's.
    """
    from style_models.recording import draw_scenes, generate
    from style_models.windows import Windows, paper_window_count

    scenes = draw_scenes(
        ["open_room"],
        per_style,
        seed=seed,
        n_test=1 if per_style >= 2 else 0,
        nominal=False,
        distance=PAPER_DISTANCE,
        clearance=0.8,
    )
    users = ["synthetic:none", "synthetic:sinusoid"]
    demos = generate(
        users, scenes, seed=seed, jobs=jobs, progress=_progress(2 * len(scenes)) if progress else None
    )
    L = PAPER["length"]
    lengths = demos.lengths()
    train = demos.split == "train"
    counts = {
        "paper_formula": {  # sum(|r_i| - X), the paper's count
            "windows": paper_window_count(lengths, L),
            "train": paper_window_count(lengths[train], L),
            "test": paper_window_count(lengths[~train], L),
        },
        "complete_windows": Windows(demos, L, 1, form="paper", pad=0).describe(),
        "padded_windows": Windows(demos, L, 1, form="canonical").describe(),
        "paper": PAPER,
        "frames_per_trajectory": float(lengths.mean()),
    }
    demos.save(out, extra={"command": "demos paper", "preset": "paper", "window_counts": counts})
    return demos, counts


#: Straight-line start-goal distances of the paper preset's scenes [m]: chosen
#: so that a trajectory lasts ~16.5 s at 10 Hz, as the paper's average
#: (6,994 windows + 70 x 64 = 11,474 frames over 70 trajectories).
PAPER_DISTANCE = (6.5, 8.5)


def format_paper_counts(counts: dict[str, Any]) -> str:
    """The preset's window counts next to the paper's."""
    p = counts["paper"]
    f = counts["paper_formula"]
    c = counts["complete_windows"]
    pad = counts["padded_windows"]

    head = f"windows of {p['length']} frames, stride 1"
    rows = [
        f"  {head:38s}{'this':>8s}  {'paper':>6s}   difference",
        _row("total  (sum |r_i| - X)", f["windows"], p["windows"]),
        _row("train", f["train"], p["train"]),
        _row("test (held-out scene)", f["test"], p["test"]),
        _split("complete windows (|r_i| - X + 1)", c),
        _split("padded from rest (every frame)", pad),
        f"  {'frames per trajectory (mean)':38s}{counts['frames_per_trajectory']:8.1f}  "
        f"{(p['windows'] + 70 * p['length']) / 70:6.1f}",
    ]
    return "\n".join(rows)


def _split(name: str, d: dict[str, Any]) -> str:
    return f"  {name:38s}{d['windows']:8d}   ({d['train']} train, {d['test']} test)"


def _row(name: str, ours: int, paper: int) -> str:
    return f"  {name:38s}{ours:8d}  {paper:6d}   {100 * (ours - paper) / paper:+.1f}%"


def cmd_paper(args: argparse.Namespace) -> int:
    """Record the paper preset and print its window counts."""
    demos, counts = paper_preset(args.out, seed=args.seed, jobs=args.jobs, per_style=args.per_style)
    _print_summary(demos, Path(args.out) / "manifest.json")
    print(format_paper_counts(counts))
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    """Import CSV files or bags as a dataset."""
    from style_models.importers import import_files

    goal = None
    if args.goal:
        try:
            goal = "last" if args.goal.strip() == "last" else _floats(args.goal, 3, "--goal")
        except ConfigError:
            raise ConfigError(f"{args.goal!r} is not a goal", path="--goal", value=args.goal,
                              expected="x,y,theta (three numbers) or 'last' (each recording's last pose)",
                              ) from None
    axes = tuple(int(v) for v in _floats(args.joy_axes, 2, "--joy-axes"))
    demos = import_files(
        args.files,
        label=args.label,
        fmt=args.format,
        dt=args.dt,
        scenario=args.scenario,
        goal=goal,
        split=args.split,
        held_out=args.held_out or (),
        pose_topic=args.pose_topic,
        plan_topic=args.plan_topic,
        cmd_topic=args.cmd_topic,
        joy_axes=axes,  # type: ignore[arg-type]
        scan_topic=args.scan_topic,
        scan_origin=tuple(_floats(args.scan_origin, 2, "--scan-origin")),  # type: ignore[arg-type]
    )
    manifest = demos.save(args.out, extra={"command": " ".join(sys.argv[1:]) or "demos import"})
    _print_summary(demos, manifest)
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    """Print a dataset's summary and window counts."""
    from style_models.demos import Demonstrations

    demos = Demonstrations.load(args.dataset)
    _print_summary(demos, Path(args.dataset))
    w = demos.windows(args.length, 1)
    print(f"windows of {args.length} (stride 1, padded from rest): {w.describe()}")
    return 0


def cmd_separability(args: argparse.Namespace) -> int:
    """Train the window classifier on train scenes, score it on held-out scenes."""
    from style_models.demos import Demonstrations
    from style_models.separability import separability

    demos = Demonstrations.load(args.dataset)
    rep = separability(demos, length=args.length, classifier=args.classifier)
    print(rep.format())
    if args.json:
        Path(args.json).write_text(json.dumps(rep.to_dict(), indent=2) + "\n")
        print(f"written {args.json}")
    worst = min(min(rep.trajectory.values()), min(rep.command.values()))
    return 0 if worst >= args.min else 1


def cmd_export(args: argparse.Namespace) -> int:
    """Write one episode as CSV."""
    from style_models.demos import Demonstrations
    from style_models.importers import write_csv

    demos = Demonstrations.load(args.dataset)
    if not -len(demos) <= args.episode < len(demos):
        raise ConfigError(f"{args.dataset}: no episode {args.episode}; it holds {len(demos)} "
                          f"(0..{len(demos) - 1})", path="--episode", value=args.episode,
                          expected=f"0..{len(demos) - 1}")
    write_csv(demos.episode(args.episode), args.out)
    print(f"written {args.out}")
    return 0


def _print_summary(demos: Any, where: Path) -> None:
    s = demos.summary()
    print(f"{s['episodes']} episodes, {s['frames']} frames at {1 / s['dt']:g} Hz -> {where}")
    for lab, d in s["labels"].items():
        print(
            f"  {lab:16s} {d['episodes']:4d} episodes ({d['train_episodes']} train, "
            f"{d['test_episodes']} test), {d['frames']} frames"
        )
    print(f"  end reasons: {s['end_reasons']}")
    print(f"  content hash: {demos.content_hash()}")


def cmd_merge(args: argparse.Namespace) -> int:
    """``sctest demos merge A B ... --out C``."""
    from style_models.demos import Demonstrations

    demos = Demonstrations.concat([Demonstrations.load(d) for d in args.datasets], where=args.datasets)
    where = demos.save(args.out)
    _print_summary(demos, where)
    return 0


def add(sub: Any) -> None:
    """Add ``sctest demos`` and its subcommands."""
    p = sub.add_parser("demos", help="record, import and check demonstration datasets")
    ds = p.add_subparsers(dest="demos_command", required=True, metavar="ACTION")

    g = ds.add_parser("generate", help="record users on drawn scenes (pybullet, pass-through)")
    g.add_argument(
        "--users",
        required=True,
        help="comma-separated user specs (person=weaver, tremor+sinusoid, synthetic:drift, planner); "
        "'persons' for every built-in person, 'styles' for every style",
    )
    g.add_argument("--per-user", type=int, required=True, help="scenes each user drives (one episode each)")
    g.add_argument("--out", required=True, help="dataset directory")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument(
        "--scenarios",
        help="comma-separated scenario names or files (default: open_room,cluttered_room,office)",
    )
    g.add_argument("--test-fraction", type=float, default=0.25, help="share of scenes held out")
    g.add_argument("--distance", default="4,10", help="start-goal distance range of random scenes [m]")
    g.add_argument("--no-nominal", action="store_true", help="draw every scene at random")
    g.add_argument("--jobs", type=int, default=1, help="worker processes")
    g.add_argument("--gui", action="store_true", help="drive in the pybullet window at the clock's pace "
                   "(a person at --users joystick:/dev/input/js0)")
    g.add_argument("--label", help="the dataset label of the one user (default: from its spec)")
    g.add_argument("--user-param", action="append", metavar="KEY=VALUE",
                   help="a parameter of every user, the value in YAML (repeatable), e.g. start_button=0")
    g.set_defaults(func=cmd_generate)

    pp = ds.add_parser("paper", help="the paper's protocol: none and sinusoid, 35 trajectories each")
    pp.add_argument("--out", required=True)
    pp.add_argument("--seed", type=int, default=0)
    pp.add_argument("--jobs", type=int, default=1)
    pp.add_argument("--per-style", type=int, default=35)
    pp.set_defaults(func=cmd_paper)

    im = ds.add_parser("import", help="import CSV files or ROS 1/2 bags")
    im.add_argument("files", nargs="+")
    im.add_argument("--label", required=True, help="the person who drove them")
    im.add_argument("--out", required=True)
    im.add_argument("--format", choices=("auto", "csv", "bag"), default="auto")
    im.add_argument("--scenario", help="scenario whose map recomputes missing plans and gives the chair "
                    "(and the goal, without --goal or a whole recorded plan); every recording a scene on it")
    im.add_argument("--goal", help="goal pose x,y,theta, or 'last': each recording's last pose")
    im.add_argument("--dt", type=float, help="control period to resample to [s]")
    im.add_argument("--split", choices=("train", "test"), default="train", help="the split of FILES")
    im.add_argument("--held-out", nargs="+", metavar="FILE", default=None,
                    help="more recordings of the same person, into the test split (held out)")
    im.add_argument("--pose-topic", default="/odom")
    im.add_argument("--plan-topic")
    im.add_argument("--cmd-topic")
    im.add_argument("--joy-axes", default="1,0", help="Joy axis indices of forward,left")
    im.add_argument("--scan-topic", help="a sensor_msgs/LaserScan topic, kept as the clearance field "
                    "(what a LORD model with clearance: true needs; docs/demonstrations.md)")
    im.add_argument("--scan-origin", default="0,0",
                    help="where the scanner sits, x,y [m] in the chair frame (x forward from the pose point)")
    im.set_defaults(func=cmd_import)

    inf = ds.add_parser("info", help="print a dataset's summary")
    inf.add_argument("dataset")
    inf.add_argument("--length", type=int, default=64)
    inf.set_defaults(func=cmd_info)

    sp = ds.add_parser(
        "separability", help="can a window classifier tell the labels apart on held-out scenes?"
    )
    sp.add_argument("dataset")
    sp.add_argument("--length", type=int, default=64)
    sp.add_argument("--json", help="write the report as JSON")
    sp.add_argument("--classifier", choices=("mlp", "linear"), default="mlp")
    sp.add_argument("--min", type=float, default=0.95, help="exit 1 when any label's recall is below")
    sp.set_defaults(func=cmd_separability)

    mg = ds.add_parser("merge", help="one dataset of several (distinct labels; scenes united by id)")
    mg.add_argument("datasets", nargs="+")
    mg.add_argument("--out", required=True)
    mg.set_defaults(func=cmd_merge)

    ex = ds.add_parser("export", help="write one episode as CSV")
    ex.add_argument("dataset")
    ex.add_argument("--episode", type=int, required=True)
    ex.add_argument("--out", required=True)
    ex.set_defaults(func=cmd_export)
