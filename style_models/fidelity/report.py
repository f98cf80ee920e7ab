"""``fidelity.md``: the figures of ``figures.json`` as Markdown tables (mean ± spread over training seeds)."""

from __future__ import annotations

import math
from typing import Any

from style_models.fidelity.figures import SCALARS


def _f(v: Any, digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:.{digits}f}"


def _ms(s: dict[str, Any] | None, digits: int = 2) -> str:
    """``mean ± std`` of a spread (just the mean when there is one value)."""
    if not s or s.get("mean") is None or not math.isfinite(s["mean"]):
        return "–"
    if s.get("n", 0) >= 2:
        return f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f}"
    return f"{s['mean']:.{digits}f}"


def _yn(d: dict[str, Any], key: str) -> str:
    return "yes" if d.get(key) else ("no" if key in d else "–")


COLUMNS = (
    "recall_trajectory",
    "recall_command",
    "recall_trajectory_trained",
    "d_own",
    "dominance_margin",
    "own_nearest_share",
    "two_sample_acc",
    "peak_hz",
    "tremor_band_peak_hz",
    "log_spectral_distance",
    "reach_and_stop",
    "stop",
    "collision",
)
HEAD = (
    "classifier recall, trajectory",
    "classifier recall, command",
    "recall among the trained persons, trajectory",
    "d' own",
    "dominance margin",
    "own nearest, share of resamples",
    "two-sample acc.",
    "omega peak Hz (imitated)",
    "omega peak 2-5 Hz (imitated)",
    "log-spectral dist.",
    "reach-and-stop",
    "stop",
    "collision",
)


def _row_table(summary: dict[str, Any], rows: list[str]) -> list[str]:
    lines = ["| row | imitates | nearest | " + " | ".join(HEAD) + " |", "|---" * (len(HEAD) + 3) + "|"]
    for row in rows:
        r = summary[row]
        near = r.get("nearest") or []
        dom = r.get("dominant") or []
        near_s = ", ".join(sorted(set(n for n in near if n))) or "–"
        if dom and all(d is True for d in dom):
            near_s += " ✓"
        cells = []
        for c in COLUMNS:
            cell = _ms(r.get(c))
            if c in ("peak_hz", "tremor_band_peak_hz"):
                cell += f" ({_f(r.get('imitated_' + c), 3)})"
            cells.append(cell)
        lines.append(f"| {row} | {r['imitates']} | {near_s} | " + " | ".join(cells) + " |")
    return lines


def markdown(fig: dict[str, Any]) -> str:
    """The whole report."""
    c = fig["command"]
    s = fig["summary"]
    n_models = len(fig["models"])
    lines = [
        "# Style fidelity",
        "",
        f"Dataset `{fig['dataset']['path']}` (content hash `{fig['dataset']['content_hash'][:12]}...`); "
        f"{n_models} model(s) (training seeds {', '.join(str(m['seed']) for m in fig['models'])}): "
        + ", ".join(f"`{m}`" for m in c["models"])
        + ".",
        f"Trained persons: {', '.join(fig['persons']['trained'])}; unseen: "
        f"{', '.join(fig['persons']['unseen']) or 'none'}. In the loop: {c['scenes']} held-out scenes "
        f"({', '.join(fig['held_out_scenes'])}) x {c['seeds']} seeds, pybullet, pass-through arbiter; "
        f"windows of {c['window']} frames. Figures are mean ± standard deviation over the training seeds "
        "(one value: no spread).",
        "",
        "Reading: classifier recall is the share of a row's windows the synthetic-only classifier "
        "gives the imitated person (ceiling rows: the synthetic persons themselves at other seeds); "
        "`d'` is the distance to the imitated person in within-person standard deviations, ✓ when the "
        "row is nearer its own person than every other for every seed (diagonal dominance), and the "
        "margin is nearest-other / own (> 1 when dominant); the share of resamples is how often the "
        "imitated person is the nearest when the row's and the persons' episodes are resampled (1000 "
        "bootstrap draws: near 0.5, the verdict is the draw's); a two-sample accuracy near 0.5 means the "
        "row cannot be told from the person's own "
        "held-out recordings. Recall among the trained persons: the same classifier with the trained "
        "persons alone as its classes (the unseen persons, three weavers among them, left out). "
        "See docs/fidelity.md.",
        "",
    ]
    trained = [r for r in s if ":" in r and "@k" not in r]
    lines += ["## In the loop: trained persons", ""] + _row_table(s, trained) + [""]
    few = [r for r in s if "@k" in r]
    if few:
        few.sort(key=lambda r: (r.split(":", 1)[1], r.split("@")[0], int(r.split("@k")[1].split(":")[0])))
        lines += ["## Few-shot: unseen persons from K demonstrations", ""] + _row_table(s, few) + [""]
        lines += [
            "Does it improve with K (smallest to largest K)?",
            "",
            "| system | person | recall ↑ | d' own ↓ | two-sample → 0.5 | nearest right at each K |",
            "|---|---|---|---|---|---|",
        ]
        for system, by_p in fig["few_shot"].items():
            for person, by_k in by_p.items():
                imp = by_k.get("improves", {})
                ks = sorted((k for k in by_k if k != "improves"), key=int)
                right = ", ".join(f"K={k}: {_f(by_k[k]['nearest_right'])}" for k in ks)
                lines.append(
                    f"| {system} | {person} | {_yn(imp, 'recall_trajectory')} | {_yn(imp, 'd_own')} | "
                    f"{_yn(imp, 'two_sample_acc')} | {right} |"
                )
        lines.append("")
    cs = fig["ceiling"].get("summary", {})
    if cs:
        lines += ["## Ceiling: the synthetic generator against itself (other seeds)", ""] + _row_table(
            cs, list(cs)
        )
        lines += [""]
    # distance matrix (means over models)
    rows = [r for r in s if s[r].get("distance_to")]
    persons = fig["persons"]["classifier_classes"]
    if rows:
        lines += [
            "## Distance matrix (d', mean over training seeds), generated row x synthetic person",
            "",
            "| | " + " | ".join(persons) + " |",
            "|---" * (len(persons) + 1) + "|",
        ]
        for r in rows + [r for r in cs if cs[r].get("distance_to")]:
            d = (s.get(r) or cs.get(r))["distance_to"]
            vals = {p: d.get(p) for p in persons}
            finite = {p: v for p, v in vals.items() if v is not None and math.isfinite(v)}
            best = min(finite, key=finite.get) if finite else None
            lines.append(
                f"| {r} | "
                + " | ".join((f"**{_f(v, 1)}**" if p == best else _f(v, 1)) for p, v in vals.items())
                + " |"
            )
        lines.append("")
    tf = fig["models"][0].get("teacher_forced") if fig["models"] else None
    if tf and tf.get("one_step"):
        lines += [
            "## Teacher-forced on the held-out windows: one-step error and the style-swap effect",
            "",
            "| person | one-step MAE jx, jy | hold-previous MAE jx, jy | NLL own code | "
            "NLL swapped code (mean) | "
            "swapped worse (share) |",
            "|---|---|---|---|---|---|",
        ]
        for p in tf["one_step"]:
            vals = [m.get("teacher_forced", {}) for m in fig["models"]]
            one = [v.get("one_step", {}).get(p, {}) for v in vals]
            sw = [v.get("style_swap", {}).get(p, {}) for v in vals]

            def ms(rows: list[dict[str, Any]], key: str) -> str:
                from style_models.fidelity.evaluate import spread

                return _ms(spread([r.get(key, math.nan) for r in rows]), 3)

            lines.append(
                f"| {p} | {ms(one, 'mae_jx')}, {ms(one, 'mae_jy')} | {ms(one, 'hold_mae_jx')}, "
                f"{ms(one, 'hold_mae_jy')} | {ms(sw, 'nll_own')} | {ms(sw, 'nll_swapped_mean')} | "
                f"{ms(sw, 'swapped_worse_share')} |"
            )
        lines.append("")
    cl = fig["ceiling"]["classifier_on_dataset_held_out"]
    lines += [
        "Classifier recall on the dataset's own held-out recordings: trajectory "
        + ", ".join(f"{p} {_f(v)}" for p, v in cl["trajectory"]["recall"].items())
        + "; command "
        + ", ".join(f"{p} {_f(v)}" for p, v in cl["command"]["recall"].items())
        + (
            "; among the trained persons alone, trajectory "
            + ", ".join(f"{p} {_f(v)}" for p, v in cl["trajectory_trained"]["recall"].items())
            if "trajectory_trained" in cl
            else ""
        )
        + ".",
        "",
    ]
    pre = fig.get("prerecorded") or {}
    if pre:
        lines += [
            f"## Pre-recorded test (Fig. 5): rolled forward from frame {c['prefix']}, up to {c['horizon']} "
            "steps, kinematic unicycle",
            "",
            "| row | imitates | ADE train [m] | FDE train [m] | ADE test [m] | FDE test [m] | "
            "recall over the horizon (trajectory) | omega peak Hz over the horizon |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r, v in pre.items():
            lines.append(
                f"| {r} | {v['imitates']} | {_ms(v['train_ade'])} | {_ms(v['train_fde'])} | "
                f"{_ms(v['test_ade'])} | {_ms(v['test_fde'])} | {_ms(v['horizon_recall_trajectory'])} | "
                f"{_ms(v['horizon_peak_hz'], 3)} |"
            )
        lines.append("")
    t = fig.get("targets", {})
    if t:
        lines += ["## Targets of issue 7", "", "| target | met |", "|---|---|"]
        lines += [f"| {k.replace('_', ' ')} | {'yes' if v else '**no**'} |" for k, v in t.items()]
        lines.append("")
    if fig.get("plots"):
        lines += ["## Plots", ""] + [f"- `{p}`" for p in fig["plots"]] + [""]
    tm = fig.get("timings", {})
    if tm:
        lines += [
            "Timings: " + ", ".join(f"{k.removesuffix('_s')} {v:.0f} s" for k, v in tm.items()) + ".",
            "",
        ]
    lines += ["Scalar figures: " + "; ".join(f"`{n}` ({b})" for n, _, b in SCALARS) + ".", ""]
    return "\n".join(lines)
