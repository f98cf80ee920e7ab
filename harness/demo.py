"""``make demo``: the main job.

Runs the default suite (``scenarios/suites/default.yaml``: every starter
scenario x the built-in users, synthetic and LORD, x every built-in arbiter)
on all cores, writes the results to ``runs/demo`` and renders the report
(``runs/demo/report.html``, plus ``episodes.csv`` and ``junit.xml``), then
prints where everything is. A rerun resumes an interrupted run, or starts
over when the earlier run was made with another configuration (the code,
a scenario or the shipped model changed since); ``--fresh`` starts over.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    """Run the demo; returns 0 (the demo's job is the report, not a verdict)."""
    from harness.batch import print_summary, run_suite
    from harness.errors import StaleResultsError
    from reports.render import render_report

    root = Path(__file__).resolve().parent.parent
    ap = argparse.ArgumentParser(prog="python -m harness.demo", description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default=str(root / "scenarios" / "suites" / "default.yaml"))
    ap.add_argument("--out", default=str(root / "runs" / "demo"))
    ap.add_argument("--executor", default="process", choices=["serial", "process", "ray"])
    ap.add_argument("--fresh", action="store_true", help="discard an earlier run instead of resuming it")
    args = ap.parse_args(argv)

    out = Path(args.out)
    resume = (out / "results.jsonl").exists() and not args.fresh
    print(f"sctest demo: suite {args.suite}\n             results -> {out}" + (" (resuming)" if resume else ""))
    t0 = time.perf_counter()
    try:
        summary = run_suite(args.suite, out, executor=args.executor, resume=resume, overwrite=not resume)
    except StaleResultsError as e:
        print(f"sctest demo: the earlier run cannot be resumed ({e}); starting over")
        summary = run_suite(args.suite, out, executor=args.executor, resume=False, overwrite=True)
    print_summary(summary)
    paths = render_report(out)
    print(f"\ndemo finished in {time.perf_counter() - t0:.0f} s")
    print(f"  report : {paths.html}")
    print(f"  CSV    : {paths.csv}")
    print(f"  JUnit  : {paths.junit}")
    print(f"  results: {out / 'results.jsonl'}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
