"""The ``sctest`` command line.

    sctest run SCENARIO.yaml [--user NAME] [--arbiter NAME] [--seed N] [--out DIR] [--gui]
    sctest validate FILE.yaml ...
    sctest list
    sctest batch SUITE.yaml --out DIR [--executor serial|process|ray] [--resume]   (harness.batch)
    sctest report DIR                                                            (reports.cli)

Exit codes: 0 pass, 1 the scenario failed its criteria, 2 bad input (a clear
message on stderr, no traceback), 3 the episode errored.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from harness.errors import ConfigError, HarnessError

EXIT_PASS, EXIT_FAIL, EXIT_USAGE, EXIT_ERROR = 0, 1, 2, 3

#: Extra subcommands contributed by other modules: name -> import string of a
#: function ``add(subparsers)`` that adds the subcommand (imported when the
#: parser is built, so these modules must not import heavy dependencies at load).
EXTRA_COMMANDS: dict[str, str] = {
    "batch": "harness.batch:add_command",
    "report": "reports.cli:add_command",
    "demos": "style_models.demos_cli:add",
    "check-arbiter": "harness.checks:add_cli",
    "train": "style_models.lord.cli:add",
    "evaluate-style": "style_models.fidelity.cli:add",
    "check-person": "style_models.fidelity.cli:add_check_person",
    "compare": "harness.compare:add_command",
}


def _parse_params(items: Sequence[str] | None, flag: str) -> dict[str, Any]:
    """``["k=v", "a.b=v", ...]`` -> a parameter dict; each value is parsed as YAML.

    A value may be a number, a bool, a string, a list ``[4.0, 4.5]`` or a
    mapping ``{cruise: 0.5}``. A dotted key sets a nested value:
    ``robot.cruise=0.5`` gives ``{"robot": {"cruise": 0.5}}``; items are
    merged in order (mappings deep-merged, anything else replaced), so
    ``robot.cruise=0.5 robot.k_turn=2`` sets both.

    Raises:
        ConfigError: an item that is not ``KEY=VALUE``, a value that is not
            valid YAML, or a dotted key below a value that is not a mapping.
    """
    import yaml

    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        key = key.strip()
        parts = key.split(".")
        if not sep or not key or not all(parts):
            raise ConfigError(
                f"{item!r} is not KEY=VALUE",
                path=flag,
                value=item,
                expected=f"KEY=VALUE or KEY.SUBKEY=VALUE, e.g. {flag} alpha=0.5 or {flag} robot.cruise=0.5",
            )
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            problem = getattr(e, "problem", None) or str(e).splitlines()[0]
            at = f" at character {mark.column + 1}" if mark is not None else ""
            raise ConfigError(
                f"{item!r}: the value {text!r} is not valid YAML: {problem}{at}",
                path=flag,
                value=text,
                expected="a YAML value such as 0.5, true, [4.0, 4.5] or {band: [4.0, 4.5]}; "
                "quote the whole KEY=VALUE for the shell",
            ) from None
        node = out
        for i, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(
                    f"{item!r}: {'.'.join(parts[: i + 1])} is already set to {child!r}, not a mapping",
                    path=flag,
                    value=item,
                    expected=f"either {'.'.join(parts[: i + 1])}=VALUE or {key}=VALUE, not both",
                )
            node = child
        last = parts[-1]
        if isinstance(value, dict) and isinstance(node.get(last), dict):
            from harness.suite import _deep_merge  # a suite's override merges the same way

            node[last] = _deep_merge(node[last], value)
        else:
            node[last] = value
    return out


def cmd_run(args: argparse.Namespace) -> int:
    """Run one scenario and print its criteria table."""
    from harness.episode import run_episode
    from harness.registry import make_arbiter, make_user
    from harness.results import ResultsWriter, free_episode_id, to_json
    from harness.scenario import load_scenario

    if args.gui:
        from harness.world import gui_unavailable

        if why := gui_unavailable():
            raise HarnessError(f"--gui: {why}")
    scenario = load_scenario(args.scenario)
    uparams = _parse_params(args.user_param, "--user-param")
    aparams = _parse_params(args.arbiter_param, "--arbiter-param")
    user = make_user(args.user, uparams, where="--user")
    from harness.registry import interactive

    if interactive(args.user) and not args.gui:
        print("sctest: note: a joystick user without --gui drives blind and as fast as the simulator runs; "
              "add --gui to drive at the clock's pace in the window", file=sys.stderr)
    arbiter = make_arbiter(args.arbiter, aparams, where="--arbiter")
    # named as a suite names them (blend(alpha=0.5)): a report keeps runs of other parameters apart, and the
    # episode is the one a batch runs for that label and seed (its seeds come from the names)
    from harness.suite import ComponentEntry

    ulabel = ComponentEntry(name=args.user, params=uparams).display_label()
    alabel = ComponentEntry(name=args.arbiter, params=aparams).display_label()
    res = run_episode(
        scenario,
        user,
        arbiter,
        seed=args.seed,
        user_name=ulabel,
        arbiter_name=alabel,
        user_params=uparams,
        arbiter_params=aparams,
        gui=args.gui,
        realtime=args.gui,
        raise_config_errors=True,  # a user or arbiter unfit for this scenario is bad input (exit 2)
    )
    rec = res.record
    again = ""
    if args.out:
        eid = free_episode_id(args.out, rec["episode_id"])
        if eid != rec["episode_id"]:
            again = f" as {eid} ({args.out} already held {rec['episode_id']}, kept as it was)"
            rec["episode_id"] = eid
        rec = ResultsWriter(args.out).write(rec, res.log)
    if args.json:
        print(to_json(rec))  # as results.jsonl holds it: strict JSON, non-finite numbers as null
    else:
        _print_episode(rec)
        if args.out:
            print(f"results appended to {Path(args.out) / 'results.jsonl'}{again}")
    if rec["status"] == "error":
        return EXIT_ERROR
    return EXIT_PASS if rec["verdict"] == "pass" else EXIT_FAIL


def _print_episode(rec: dict[str, Any]) -> None:
    from harness.criteria import CriterionResult, format_table

    t = rec["timings"]
    rtf = t.get("realtime_factor")
    print(
        f"{rec['scenario']}  user={rec['user']}  arbiter={rec['arbiter']}  seed={rec['seed']}  "
        f"end={rec['end_reason']}  sim={t['sim_s']:.1f}s  wall={t['wall_s']:.2f}s"
        + (f"  ({rtf:.0f}x real time)" if rtf else "")
    )
    if rec["status"] == "error":
        err = rec["error"]
        print(f"ERROR ({err['type']}): {err['message']}", file=sys.stderr)
    results = [CriterionResult(**c) for c in rec["criteria"]]
    print(format_table(results, rec["verdict"]))


def cmd_validate(args: argparse.Namespace) -> int:
    """Validate scenario files (schema and feasibility)."""
    from harness.scenario import load_scenario

    bad = 0
    for f in args.files:
        try:
            sc = load_scenario(f, check=not args.schema_only)
            print(f"ok    {f}  ({sc.name})")
        except HarnessError as e:
            bad += 1
            print(f"FAIL  {e}")
            for other in getattr(e, "more", []):
                print(f"      {other}")
    return EXIT_USAGE if bad else EXIT_PASS


def cmd_list(args: argparse.Namespace) -> int:
    """List the registered users and arbiters."""
    from harness.registry import specs

    for kind in ("user", "arbiter"):
        print(f"{kind}s:")
        for s in specs(kind):  # type: ignore[arg-type]
            name = s.name + (":<...>" if s.prefix else "")
            print(f"  {name:24s} {s.description}")
    return EXIT_PASS


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sctest``."""
    p = argparse.ArgumentParser(
        prog="sctest", description="Test shared-control arbiters for powered wheelchairs in simulation."
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("run", help="run one scenario and print its criteria table")
    r.add_argument("scenario", help="scenario YAML file")
    r.add_argument("--user", default="planner", help="user name or import string (default: planner)")
    r.add_argument(
        "--arbiter", default="passthrough", help="arbiter name or import string (default: passthrough)"
    )
    r.add_argument(
        "--user-param",
        action="append",
        metavar="KEY=VALUE",
        help="user parameter, the value in YAML (repeatable; a.b=VALUE sets a nested one)",
    )
    r.add_argument(
        "--arbiter-param",
        action="append",
        metavar="KEY=VALUE",
        help="arbiter parameter, the value in YAML (repeatable; robot.cruise=0.5 sets a nested one)",
    )
    r.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    r.add_argument("--out", help="append the result and step log to this directory")
    r.add_argument("--gui", action="store_true", help="watch the run in the pybullet GUI")
    r.add_argument("--json", action="store_true", help="print the result record as JSON")
    r.set_defaults(func=cmd_run)

    v = sub.add_parser("validate", help="validate scenario files")
    v.add_argument("files", nargs="+")
    v.add_argument("--schema-only", action="store_true", help="skip the feasibility check")
    v.set_defaults(func=cmd_validate)

    ls = sub.add_parser("list", help="list registered users and arbiters")
    ls.set_defaults(func=cmd_list)

    from harness.registry import import_string

    for target in EXTRA_COMMANDS.values():
        add: Callable[[Any], None] = import_string(target, kind="command")
        add(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sctest``; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except HarnessError as e:
        print(f"sctest: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except (IsADirectoryError, NotADirectoryError, FileExistsError, PermissionError) as e:
        # an output path that cannot be written (a directory given for a file, a file for a directory, no
        # permission): bad input, with the path, not a traceback (and not exit 1, which says "a check failed")
        where = f"{e.filename}: " if e.filename else ""
        print(f"sctest: error: {where}{e.strerror or e}; give a path that can be written", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("sctest: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
