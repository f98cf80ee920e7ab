"""``sctest compare BASE NEW``: did a change make any cell better or worse?

Two run directories (``sctest batch`` or ``sctest run --out``), typically
the same suite before and after a change to an arbiter, a user or the
harness::

    sctest compare runs/nightly-old runs/nightly-new [--out compare.md] [--json compare.json] [--alpha 0.05]

Cells (scenario, user, arbiter) are matched by their labels. For each
matched cell and each rate (success, collision, pass, error) the change is
tested:

* *paired*, when the cell holds the same (seed, repetition) episodes in
  both runs, each once (the same suite and seeds; the seeds come from the
  labels, so the rooms and persons are the same): an exact McNemar test,
  the two-sided binomial test on the episodes whose outcome changed;
* otherwise *unpaired*: Fisher's exact test on the two 2x2 counts.

The p-values of all tests are adjusted together (Holm's step-down), so that
the chance of calling any unchanged cell changed stays at ``--alpha``
however many cells there are. A rate whose adjusted p-value is below
``--alpha`` is *worse* or *better* (a lower success or pass rate, a higher
collision or error rate is worse); the rest are *same* (which includes "too
few episodes to tell": see each test's p-value). A few metrics are shown as
the means of both runs and their difference, untested (``--metric`` picks
others).

Exit status: 0 when no cell is worse, 1 when one is (so a CI job can gate on
it), 2 on bad input (a directory without results, no cell in common).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from harness.errors import ConfigError, DataError

SCHEMA = "sctest.compare/1"
RATES = ("success", "collision", "pass", "error")
#: Which direction of each rate is worse.
WORSE_IF_LOWER = {"success": True, "pass": True, "collision": False, "error": False}
DEFAULT_METRICS = ("min_clearance", "mean_intervention", "time_to_goal", "jerk_rms")


def _outcome(r: Mapping[str, Any], rate: str) -> bool | None:
    """One episode's outcome for ``rate`` (None: not counted, an errored episode for the ok-only rates)."""
    from harness.stats import collided, succeeded

    if rate == "error":
        return r.get("status") != "ok"
    if r.get("status") != "ok":
        return None
    if rate == "success":
        return bool(succeeded(r))
    if rate == "collision":
        return bool(collided(r))
    return r.get("verdict") == "pass"


def _test(base: Sequence[Mapping[str, Any]], new: Sequence[Mapping[str, Any]], rate: str) -> dict[str, Any]:
    """The counts of ``rate`` in both runs and the exact test of their difference."""
    from scipy.stats import binomtest, fisher_exact

    def key(r: Mapping[str, Any]) -> tuple[int, int]:  # the episode within its cell
        return (int(r.get("seed", 0)), int(r.get("repetition", 0)))

    ob = {key(r): _outcome(r, rate) for r in base}
    on = {key(r): _outcome(r, rate) for r in new}
    kb = [o for o in (_outcome(r, rate) for r in base) if o is not None]
    kn = [o for o in (_outcome(r, rate) for r in new) if o is not None]
    out: dict[str, Any] = {
        "base": {"k": int(sum(kb)), "n": len(kb)},
        "new": {"k": int(sum(kn)), "n": len(kn)},
    }
    for side in ("base", "new"):
        s = out[side]
        s["rate"] = s["k"] / s["n"] if s["n"] else math.nan
    paired = (len(ob) == len(base) and len(on) == len(new) and set(ob) == set(on)
              and all((ob[e] is None) == (on[e] is None) for e in ob))
    if paired:
        up = sum(1 for e in ob if ob[e] is not None and not ob[e] and on[e])
        down = sum(1 for e in ob if ob[e] is not None and ob[e] and not on[e])
        p = binomtest(up, up + down, 0.5).pvalue if up + down else 1.0
        out.update(test="paired", changed_up=up, changed_down=down)
    else:
        a, b = out["base"], out["new"]
        if a["n"] and b["n"]:
            p = float(fisher_exact([[a["k"], a["n"] - a["k"]], [b["k"], b["n"] - b["k"]]])[1])
        else:
            p = 1.0
        out["test"] = "unpaired"
    out["p"] = float(p)
    return out


def _holm(ps: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the input order."""
    m = len(ps)
    order = sorted(range(m), key=lambda i: ps[i])
    adj = [1.0] * m
    run = 0.0
    for rank, i in enumerate(order):
        run = max(run, min(1.0, (m - rank) * ps[i]))
        adj[i] = run
    return adj


def _mean(records: Sequence[Mapping[str, Any]], metric: str) -> float:
    """The metric's mean over the episodes that ran without error, as a report's cells have it."""
    from harness.stats import summarize

    m = summarize((r.get("metrics") or {}).get(metric) for r in records if r.get("status") == "ok").mean
    return math.nan if m is None else m


def _load(d: str | Path, which: str) -> dict[tuple[str, str, str], list[dict[str, Any]]]:
    from harness.results import read_results

    p = Path(d)
    if not p.exists():
        raise DataError(f"{p}: no such run directory ({which})")
    recs = read_results(p)
    if not recs:
        raise DataError(f"{p}: the results file holds no episode ({which})")
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in recs:
        groups.setdefault((str(r.get("scenario")), str(r.get("user")), str(r.get("arbiter"))), []).append(r)
    return groups


def compare_runs(
    base: str | Path, new: str | Path, *, alpha: float = 0.05, metrics: Sequence[str] | None = None
) -> dict[str, Any]:
    """Compare two run directories cell by cell (see the module docstring); returns the JSON-ready result.

    Raises:
        DataError: a directory without results, or no cell in common.
        ConfigError: ``alpha`` outside (0, 1).
    """
    if not 0 < alpha < 1:
        raise ConfigError("alpha must be in (0, 1)", path="--alpha", value=alpha, expected="e.g. 0.05")
    a, b = _load(base, "BASE"), _load(new, "NEW")
    known = {m for recs in (*a.values(), *b.values()) for r in recs for m in (r.get("metrics") or {})}
    if metrics is None:  # the defaults the records have
        metrics = [m for m in DEFAULT_METRICS if m in known]
    bad = [m for m in metrics if m not in known]
    if bad:
        import difflib

        close = difflib.get_close_matches(bad[0], sorted(known), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"unknown metric(s) {', '.join(bad)}{hint}", path="--metric", value=bad,
                          expected=", ".join(sorted(known)))
    common = [k for k in a if k in b]
    if not common:
        raise DataError(
            f"{base} and {new} have no cell (scenario, user, arbiter) in common: BASE has "
            f"{', '.join('/'.join(k) for k in list(a)[:3])}{'...' if len(a) > 3 else ''}, NEW has "
            f"{', '.join('/'.join(k) for k in list(b)[:3])}{'...' if len(b) > 3 else ''}"
        )
    cells = []
    for k in common:
        cells.append({
            "scenario": k[0], "user": k[1], "arbiter": k[2],
            "rates": {rate: _test(a[k], b[k], rate) for rate in RATES},
            "metrics": {m: {"base": _mean(a[k], m), "new": _mean(b[k], m)} for m in metrics},
        })
    flat = [(c, rate) for c in cells for rate in RATES]
    adj = _holm([c["rates"][rate]["p"] for c, rate in flat])
    for (c, rate), p in zip(flat, adj, strict=True):
        t = c["rates"][rate]
        t["p_adjusted"] = p
        diff = t["new"]["rate"] - t["base"]["rate"] if t["new"]["n"] and t["base"]["n"] else math.nan
        if p < alpha and math.isfinite(diff) and diff != 0:
            t["change"] = "worse" if (diff < 0) == WORSE_IF_LOWER[rate] else "better"
        else:
            t["change"] = "same"
    for c in cells:
        for m in c["metrics"].values():
            m["diff"] = m["new"] - m["base"]
        changes = {t["change"] for t in c["rates"].values()}
        c["change"] = "worse" if "worse" in changes else ("better" if "better" in changes else "same")
    return {
        "schema": SCHEMA,
        "base": str(base),
        "new": str(new),
        "alpha": alpha,
        "cells": cells,
        "only_in_base": ["/".join(k) for k in a if k not in b],
        "only_in_new": ["/".join(k) for k in b if k not in a],
        "same_run": Path(base).resolve() == Path(new).resolve(),
        "worse": sum(c["change"] == "worse" for c in cells),
        "better": sum(c["change"] == "better" for c in cells),
    }


def _pct(r: Mapping[str, Any]) -> str:
    return f"{r['k']}/{r['n']}"


def markdown(res: Mapping[str, Any]) -> str:
    """The comparison as Markdown: one row per cell, worse cells first."""
    order = {"worse": 0, "better": 1, "same": 2}
    cells = sorted(res["cells"], key=lambda c: order[c["change"]])
    metrics = list(cells[0]["metrics"]) if cells else []
    lines = [
        f"# {res['new']} against {res['base']}",
        "",
        f"{len(res['cells'])} cells in both: **{res['worse']} worse**, {res['better']} better (exact tests, "
        f"Holm-adjusted over every cell and rate, alpha {res['alpha']:g}). Rates as k/n, BASE -> NEW; the "
        "test's adjusted p-value in brackets where it is below 1.",
        "",
        "| change | scenario | user | arbiter | test | " + " | ".join(RATES) + " | "
        + " | ".join(f"{m} (mean)" for m in metrics) + " |",
        "|" + "---|" * (5 + len(RATES) + len(metrics)),
    ]
    for c in cells:
        rates = []
        for rate in RATES:
            t = c["rates"][rate]
            mark = {"worse": " **worse**", "better": " better", "same": ""}[t["change"]]
            p = f" (p {t['p_adjusted']:.2g})" if t["p_adjusted"] < 1 else ""
            rates.append(f"{_pct(t['base'])} -> {_pct(t['new'])}{p}{mark}")
        ms = [f"{m['base']:.3g} -> {m['new']:.3g}" if math.isfinite(m["base"]) and math.isfinite(m["new"])
              else "-" for m in c["metrics"].values()]
        test = c["rates"]["error"]["test"]
        head = f"| {c['change']} | {c['scenario']} | {c['user']} | {c['arbiter']} | {test} | "
        lines.append(head + " | ".join(rates) + " | " + " | ".join(ms) + " |")
    for key, what in (("only_in_base", "Only in BASE"), ("only_in_new", "Only in NEW")):
        if res[key]:
            lines += ["", f"{what}: " + ", ".join(res[key])]
    return "\n".join(lines) + "\n"


def cmd_compare(args: argparse.Namespace) -> int:
    """Compare two runs; print the worse and better cells; exit 1 when any is worse."""
    metrics = [m.strip() for m in args.metric.split(",") if m.strip()] if args.metric else None
    res = compare_runs(args.base, args.new, alpha=args.alpha, metrics=metrics)
    for c in res["cells"]:
        if c["change"] == "same":
            continue
        what = ", ".join(f"{rate} {_pct(t['base'])} -> {_pct(t['new'])} (p {t['p_adjusted']:.2g})"
                         for rate, t in c["rates"].items() if t["change"] != "same")
        print(f"{c['change'].upper():6s} {c['scenario']} / {c['user']} / {c['arbiter']}: {what}")
    if res["same_run"]:
        print(f"note: BASE and NEW are the same run ({Path(args.base).resolve()}): nothing can differ",
              file=sys.stderr)
    print(f"{len(res['cells'])} cells compared: {res['worse']} worse, {res['better']} better"
          + (f"; {len(res['only_in_base'])} only in BASE" if res["only_in_base"] else "")
          + (f"; {len(res['only_in_new'])} only in NEW" if res["only_in_new"] else ""))
    if args.out:
        Path(args.out).write_text(markdown(res))
        print(f"written {args.out}")
    if args.json:
        from harness.results import _clean

        Path(args.json).write_text(json.dumps(_clean(res), indent=1, allow_nan=False))
        print(f"written {args.json}")
    return 1 if res["worse"] else 0


def add_command(sub: Any) -> None:
    """Add ``compare`` to the ``sctest`` subcommands."""
    p = sub.add_parser("compare", help="compare two runs cell by cell: which got worse or better? "
                       "(exit 1: one got worse)")
    p.add_argument("base", metavar="BASE", help="the run directory to compare against (before the change)")
    p.add_argument("new", metavar="NEW", help="the run directory to compare (after the change)")
    p.add_argument("--alpha", type=float, default=0.05, help="significance level, over all cells and rates "
                   "together (Holm; default 0.05)")
    p.add_argument("--metric", help=f"comma-separated metrics to show (default {','.join(DEFAULT_METRICS)})")
    p.add_argument("--out", help="write the comparison as Markdown")
    p.add_argument("--json", help="write the comparison as JSON")
    p.set_defaults(func=cmd_compare)

