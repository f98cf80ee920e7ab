"""``sctest check-person``: does a new person's LORD user drive like that person?

``lord:demos=PATH`` gives a patient a simulated twin from a few of their
recordings. Before an arbiter is tested against it, one wants to know
whether the twin drives like the patient, and the evaluation of
``evaluate-style`` cannot tell: it compares with synthetic persons that it
can record again, and a patient is not one. This check compares with the
patient's own *held-out* recordings instead (``sctest demos import ...
--held-out FILES --scenario SCENARIO``: every recording a scene the
simulator can drive, its first pose to its goal on the scenario's map)::

    sctest check-person style_models/pretrained --demos data/p07 --out runs/p07-check [--k 1,3] [--seeds 2]

1. The twin is found from the first K of the person's train recordings,
   for each K of ``--k``, by each method of ``--methods``: ``adapt`` (the
   default of ``lord:demos``: the optimised code and the driver's output
   layer refitted to them; rows ``lord@k<K>``), ``optimise`` (the code
   alone; ``lord-opt@k<K>``) and ``encoder`` (``lord-enc@k<K>``).
2. The twin drives each held-out recording's scene (``--seeds`` times).
3. The model's trained persons that are synthetic (``lord:<person>``'s
   person, e.g. the shipped model's six) are recorded on the person's train
   and held-out scenes as the *comparison persons*, and once more at other
   seeds as their own *ceiling* (how far a person lies from itself).
4. The figures of ``evaluate-style`` (``style_models.fidelity.figures``),
   with the person's recordings and the comparison persons' as the
   reference: is the twin nearer the person than every comparison person
   (``d'``, the share of resamples that say so), can a classifier tell its
   windows from the person's (two-sample accuracy, 0.5: no), the turn-rate
   spectrum's peaks, reach-and-stop; and where the twin's code lies against
   the trained persons' codes (a code far from every trained one drives
   where the driver never learnt to).

Writes ``person.json`` (schema ``sctest.person-check/1``), ``person.md`` and
the plots ``trajectories.png`` and ``spectra.png`` into ``--out``; each
user's episodes of a seed are kept in ``OUT/recordings/parts`` as they are
recorded, and a run again into the same ``--out`` reads them back.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from harness.errors import ConfigError, DataError
from style_models.demos import MANIFEST_FILE, Demonstrations
from style_models.fidelity.evaluate import _log
from style_models.fidelity.report import _f

SCHEMA = "sctest.person-check/1"
#: The verdict's bar: the twin is nearest the person in at least this share of the resamples.
SURE_SHARE = 0.9
METHODS = ("adapt", "optimise", "encoder")
#: Each method's row name before ``@k<K>``.
ROW_PREFIX = {"adapt": "lord", "optimise": "lord-opt", "encoder": "lord-enc"}


def _scenes(demos: Demonstrations, label: str, path: Path) -> tuple[list[Any], list[Any]]:
    """The person's train and held-out scenes (from the manifest): the scenes of their recordings."""
    from style_models.lord.evaluate import scenes_of

    mine = demos.select(demos.label == label)
    out = []
    for split in ("train", "test"):
        have = {s.id: s for s in scenes_of(demos, split)}
        ids = list(dict.fromkeys(mine.scene[mine.split == split].tolist()))
        missing = [i for i in ids if i not in have]
        if missing:
            raise DataError(
                f"{path / MANIFEST_FILE}: recordings of {label!r} on scenes {missing} that the "
                "manifest does not "
                "describe (scenes_detail): the simulator cannot drive them; import the recordings with "
                "`sctest demos import FILES --held-out FILES --scenario SCENARIO.yaml --label "
                f"{label} --out DIR`"
            )
        out.append([have[i] for i in ids])
    return out[0], out[1]


def _comparison(card: dict[str, Any], compare: Sequence[str] | None, label: str) -> list[tuple[str, str]]:
    """``(person, spec)`` of the comparison persons: the model's synthetic trained persons, or ``compare``."""
    from style_models.synthetic import PERSONS, POPULATION

    population = set(card["config"].get("population") or [])
    labels = card.get("labels", {})
    if compare is None:
        out = []
        for p in card["persons"]:
            specs = [s for s in labels.get(p, []) if s.startswith("synthetic:")]
            if p in population or not specs:
                continue
            out.append((p, specs[0]))
        if not out:
            raise ConfigError(
                "the model has no synthetic trained person to compare with; name some with --compare "
                f"(built-in persons: {', '.join(PERSONS)})",
                path="--compare",
            )
    else:
        known = {**PERSONS, **POPULATION}
        bad = [p for p in compare if p not in known]
        if bad:
            raise ConfigError(
                f"--compare {', '.join(bad)}: not a built-in person",
                path="--compare",
                value=bad,
                expected=", ".join(known),
            )
        out = [(p, f"synthetic:person={p}") for p in compare]
    clash = [p for p, _ in out if p == label]
    if clash:
        raise ConfigError(
            f"the person checked, {label!r}, has the name of a comparison person; give the "
            "recordings another "
            "--label when importing them",
            path="--compare",
            value=label,
        )
    if len(out) < 1:
        raise ConfigError("need at least one comparison person", path="--compare")
    return out


def _code_position(model: Any, card: dict[str, Any], code: np.ndarray) -> dict[str, Any]:
    """Where a new code lies against the trained codes: the nearest, and its distance against their spacing.

    Distances are Euclidean in units of the trained codes' per-dimension
    spread; ``spacing`` is each trained code's distance to its own nearest
    other trained code (its median and maximum), so a new code farther from
    every trained one than the largest spacing lies outside the trained region.
    """
    codes = model.styles.detach().numpy().astype(float)
    sd = codes.std(0) + 1e-9
    z, c = codes / sd, np.asarray(code, float) / sd
    d = np.linalg.norm(z - c, axis=1)
    pair = np.linalg.norm(z[:, None] - z[None], axis=2)
    np.fill_diagonal(pair, np.inf)
    nn = pair.min(1)
    order = np.argsort(d)
    persons = list(card["persons"])
    return {
        "nearest": persons[int(order[0])],
        "distance": float(d[order[0]]),
        "next": [(persons[int(i)], float(d[i])) for i in order[1:4]],
        "spacing_median": float(np.median(nn)),
        "spacing_max": float(nn.max()),
        "outside": bool(d[order[0]] > nn.max()),
    }


def check_person(
    model: str | Path,
    demos_path: str | Path,
    out: str | Path,
    *,
    label: str | None = None,
    ks: Sequence[int] = (1, 3),
    seeds: int = 2,
    methods: Sequence[str] | None = None,
    compare: Sequence[str] | None = None,
    window: int = 64,
    jobs: int = 1,
    plots: bool = True,
    stream: IO[str] | None = sys.stderr,
) -> dict[str, Any]:
    """Run the check (see the module docstring); returns what ``person.json`` holds.

    ``methods``: of :data:`METHODS`; default all three (``adapt`` left out for a model with a path and
    a hand, which has no single head to refit).

    Raises:
        DataError: a missing or malformed model or dataset, recordings the simulator cannot drive.
        ConfigError: bad options (K larger than the train recordings, an unknown comparison person).
    """
    from style_models.fidelity import figures as FG
    from style_models.fidelity.baselines import FEW_SHOT_TARGET
    from style_models.fidelity.evaluate import (
        _embed_parallel,
        _labelled,
        _read_part,
        _subset_dir,
        _to_json,
        _write_part,
        part_key,
        record,
    )
    from style_models.lord.checkpoint import load_model
    from style_models.recording import generate

    t_start = time.perf_counter()
    out, demos_path = Path(out), Path(demos_path)
    ks = sorted({int(k) for k in ks})
    if not ks or ks[0] < 1:
        raise ConfigError("K must be >= 1", path="--k", value=ks, expected="e.g. 1,3")
    if seeds < 1:
        raise ConfigError("need at least one seed", path="--seeds", value=seeds, expected=">= 1")
    if window < 8:
        raise ConfigError("windows that short show no style", path="--window", value=window,
                          expected=">= 8 frames (default 64)")
    asked = methods is not None
    methods = list(METHODS if methods is None else methods)
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise ConfigError(
            f"unknown method(s) {bad}", path="--methods", value=list(methods), expected=", ".join(METHODS)
        )
    mdl, card = load_model(model)
    if mdl.cfg.hand_rows and "adapt" in methods:
        if asked:
            raise ConfigError(f"method adapt needs a one-trunk driver; {model} has a path and a hand "
                              f"(hand_rows {mdl.cfg.hand_rows})", path="--methods", value=",".join(methods),
                              expected="optimise, encoder")
        methods.remove("adapt")
    if not demos_path.exists():
        raise DataError(f"{demos_path}: no such demonstrations directory")
    demos = Demonstrations.load(demos_path)
    if label is None:
        if len(demos.labels) != 1:
            raise ConfigError(
                f"{demos_path} holds {len(demos.labels)} persons ({', '.join(demos.labels)}); pick "
                "one with --label",
                path="--label",
            )
        label = demos.labels[0]
    elif label not in demos.labels:
        raise ConfigError(
            f"{demos_path}: no recordings of {label!r}",
            path="--label",
            value=label,
            expected=", ".join(demos.labels),
        )
    dt_model = float(card.get("dataset", {}).get("dt", demos.dt))
    if abs(demos.dt - dt_model) > 1e-9:
        raise DataError(
            f"{demos_path}: recorded at a control period of {demos.dt:g} s, the model at "
            f"{dt_model:g} s; import "
            f"the recordings again with --dt {dt_model:g}"
        )
    train_scenes, test_scenes = _scenes(demos, label, demos_path)
    mine = demos.select(demos.label == label)
    n_train = int(np.sum(mine.split == "train"))
    if n_train < ks[-1]:
        raise ConfigError(
            f"{demos_path}: {label!r} has {n_train} train recording(s), fewer than K = {ks[-1]}",
            path="--k",
            value=ks,
            expected=f"K <= {n_train}",
        )
    if not test_scenes:
        raise DataError(
            f"{demos_path}: no held-out recordings of {label!r} (split test) to compare the "
            "simulated user with; "
            "import some with `sctest demos import ... --held-out FILES --scenario SCENARIO.yaml`"
        )
    short = [(e.scene, len(e)) for e in mine.episodes() if e.split == "test" and len(e) < window]
    if short:
        longest = max(len(e) for e in mine.episodes() if e.split == "test")
        raise DataError(
            f"{demos_path}: held-out recordings of {label!r} shorter than the window of {window} frames "
            f"({window * demos.dt:g} s), which the figures compare: "
            + ", ".join(f"{sid} ({n} frames)" for sid, n in short)
            + f"; give --window {max(8, min(n for _, n in short))} or less, or longer recordings"
            + (f" (the longest held-out one has {longest})" if longest >= window else "")
        )
    persons = _comparison(card, compare, label)
    out.mkdir(parents=True, exist_ok=True)
    parts = out / "recordings" / "parts"
    timings: dict[str, float] = {}
    _log(
        stream,
        f"check-person {label}: {n_train} train and {len(test_scenes)} held-out recordings, K = {ks}, "
        f"{seeds} seed(s), compared with {', '.join(p for p, _ in persons)}",
    )

    # ---- the comparison persons on the person's scenes (the reference), and again at other seeds (ceiling)
    t0 = time.perf_counter()
    eps = list(mine.episodes())
    scenes = train_scenes + test_scenes
    for p, spec in persons:
        where = parts / part_key((spec, {}, p), scenes, 0)
        d = _read_part(where)
        again = " (recorded before)" if d is not None else ""
        if d is None:
            d = generate([spec], scenes, seed=0, jobs=jobs)
            d = Demonstrations.from_episodes([_labelled(e, p) for e in d.episodes()], dt=d.dt)
            _write_part(d, where)
        eps.extend(d.episodes())
        _log(stream, f"  comparison person {p} ({spec}): {len(d)} episodes{again}")
    reference = Demonstrations.from_episodes(
        eps, dt=demos.dt, info={"scenes_detail": [s.to_dict() for s in scenes]}
    )
    ref = FG.Reference(reference, length=window)
    if label not in ref.persons:
        raise DataError(
            f"{demos_path}: no window of {window} frames in the recordings of {label!r} "
            f"(shorter than {window * demos.dt:g} s?); try a shorter --window"
        )
    ceiling = record(
        [(spec, {}, f"synthetic:{p}") for p, spec in persons],
        test_scenes,
        seeds,
        jobs=jobs,
        stream=stream,
        parts=parts,
    )
    timings["reference_s"] = time.perf_counter() - t0

    # ---- the twins: from the first K train recordings, each method
    t0 = time.perf_counter()
    users = []
    for k in ks:
        d, n = _subset_dir(demos, label, k, out / "few_shot" / f"k{k}")
        for m in methods:
            row = f"{ROW_PREFIX[m]}@k{k}:{label}"
            users.append((FEW_SHOT_TARGET, {"model": str(model), "demos": str(d), "k": n, "method": m}, row))
    _embed_parallel([(s, p) for s, p, _ in users], jobs)
    from harness.registry import make_user

    codes = {}
    for spec, params, row in users:
        code = np.asarray(make_user(spec, params).code, dtype=float)
        codes[row] = {**_code_position(mdl, card, code), "values": code.tolist()}
    gen = record(users, test_scenes, seeds, jobs=jobs, stream=stream, parts=parts)
    timings["in_loop_s"] = time.perf_counter() - t0

    # ---- the figures
    assert gen is not None
    rows = FG.row_figures(ref, gen, {row: label for _, _, row in users})
    for row, c in codes.items():
        rows[row]["code"] = c
    ceiling_rows = FG.row_figures(ref, ceiling, {f"synthetic:{p}": p for p, _ in persons}) if ceiling else {}
    own = reference.select((reference.label == label) & (reference.split == "test"))
    recorded = {
        "episodes": int(len(own)),
        "outcomes": _recorded_outcomes(own, test_scenes),
        "peak_hz": FG.spectral_peak(ref.freq, ref.spectra[label]),
        "tremor_band_peak_hz": FG.spectral_peak(ref.freq, ref.spectra[label], FG.TREMOR_BAND),
    }
    result: dict[str, Any] = {
        "schema": SCHEMA,
        "command": {
            "model": str(model),
            "demos": str(demos_path),
            "label": label,
            "ks": ks,
            "seeds": seeds,
            "methods": list(methods),
            "window": window,
        },
        "model": {
            "persons": list(card["persons"]),
            "content_hash": card.get("dataset", {}).get("content_hash"),
        },
        "dataset": {
            "content_hash": demos.content_hash(),
            "train": n_train,
            "held_out": len(test_scenes),
            "held_out_scenes": [s.id for s in test_scenes],
        },
        "compared_with": [p for p, _ in persons],
        "recorded": recorded,
        "rows": rows,
        "ceiling": ceiling_rows,
        "verdicts": {row: verdict(r, label, _ceiling_scale(ceiling_rows)) for row, r in rows.items()},
    }
    timings["total_s"] = time.perf_counter() - t_start
    result["timings"] = timings
    (out / "person.json").write_text(json.dumps(_to_json(result), indent=1, allow_nan=False))
    (out / "person.md").write_text(markdown(result))
    if plots:
        result["plots"] = [p.name for p in _plots(result, reference, gen, test_scenes, out) if p is not None]
    _log(stream, f"check-person {label}: {timings['total_s']:.0f} s")
    return result


def _recorded_outcomes(own: Demonstrations, scenes: list[Any]) -> dict[str, float]:
    """reach-and-stop and stop of recordings, which end as ``recorded``: at rest, within the goal's tolerance.

    A simulated episode reaches and stops when the harness ends it at the
    goal; a recording has no such end, so it counts when its last frame is
    at rest (``figures.REST_V``, ``REST_W``) within the scene's goal tolerance.
    """
    from harness.scenario import load_scenario
    from style_models.fidelity.figures import REST_V, REST_W

    tol = {s.id: float(load_scenario(s.scenario, check=False).goal.tolerance) for s in scenes}
    reach, rest = [], []
    for e in own.episodes():
        v = e.velocity[-1]
        still = bool(abs(v[0]) < REST_V and abs(v[1]) < REST_W)
        near = math.dist(e.pose[-1, :2], e.goal[:2]) <= tol.get(e.scene, 0.3)
        reach.append(still and near)
        rest.append(still)
    return {
        "reach_and_stop": float(np.mean(reach)) if reach else math.nan,
        "stop": float(np.mean(rest)) if rest else math.nan,
        "episodes": len(reach),
    }


def _ceiling_scale(ceiling_rows: dict[str, Any]) -> float:
    """The median ``d'`` of the comparison persons driven again, to themselves (a person from itself)."""
    own = [float(r["distance"]["own"]) for r in ceiling_rows.values()]
    own = [v for v in own if math.isfinite(v)]
    return float(np.median(own)) if own else math.nan


def verdict(row: dict[str, Any], label: str, ceiling_d: float = math.nan) -> dict[str, Any]:
    """``trust``: ``yes`` (nearest the person in >= SURE_SHARE of resamples), ``borderline`` or ``no``.

    ``vs_ceiling``: the row's ``d'`` to the person over ``ceiling_d`` (the
    comparison persons' median ``d'`` to themselves when driven again): near 1,
    the twin lies as near the person as a person lies to itself; well above,
    it is nearest the person without driving quite like them.
    """
    d = row.get("distance", {})
    share = float(d.get("own_share", math.nan))
    nearest = d.get("nearest")
    if not math.isfinite(share) or not math.isfinite(float(d.get("own", math.nan))):
        trust = "no"  # nothing to compare: never a verdict in the person's favour
    elif nearest == label and share >= SURE_SHARE:
        trust = "yes"
    elif nearest == label or (math.isfinite(share) and share >= 0.5):
        trust = "borderline"
    else:
        trust = "no"
    others = {p: v for p, v in d.get("to", {}).items() if p != label}
    nxt = min(others, key=others.get) if others else None
    return {
        "trust": trust,
        "nearest": nearest,
        "own_share": share,
        "own": d.get("own"),
        "next": nxt,
        "next_d": others.get(nxt) if nxt else math.nan,
        "vs_ceiling": float(d.get("own", math.nan)) / ceiling_d if ceiling_d and ceiling_d > 0 else math.nan,
        "outside_trained_codes": bool(row.get("code", {}).get("outside", False)),
    }


def markdown(res: dict[str, Any]) -> str:
    """The check as Markdown: a verdict per row, the figures, the comparison persons' own ceiling."""
    c = res["command"]
    label = c["label"]
    rec = res["recorded"]
    lines = [
        f"# Check of the simulated {label}",
        "",
        f"Model `{c['model']}`; recordings `{c['demos']}` (content hash "
        f"`{res['dataset']['content_hash'][:12]}...`): "
        f"{res['dataset']['train']} train, {res['dataset']['held_out']} held out. The simulated {label} "
        "(`lord:demos=...`, from the first K train recordings) drove each held-out "
        "recording's scene "
        f"{c['seeds']} time(s); compared with {label}'s held-out recordings and with the comparison persons "
        f"({', '.join(res['compared_with'])}) recorded on the same scenes.",
        "",
        f"Reading: **trust** is *yes* when the simulated {label} is nearer {label} than every "
        "comparison person "
        f"(`d'`, within-person standard deviations) in at least {SURE_SHARE:.0%} of the resamples, "
        "*borderline* "
        "when only just, *no* otherwise; two-sample accuracy near 0.5 means a classifier cannot "
        "tell its windows "
        f"from {label}'s; a code *outside* the trained codes lies farther from every trained "
        "person's code than "
        "any two neighbouring trained codes lie apart (the driver never learnt to drive there). "
        "The ceiling rows "
        "give the scale: a comparison person driven again at other seeds, against itself; *x ceiling* is "
        "the row's d' over their median (near 1: as near the person as a person is to itself).",
        "",
        "| row | trust | nearest | d' own (x ceiling) | next (d') | own nearest, share of resamples "
        "| two-sample acc. "
        "| omega peak Hz | peak 2-5 Hz | reach-and-stop | nearest trained code (distance; spacing) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row, r in res["rows"].items():
        v = res["verdicts"][row]
        code = r.get("code", {})
        where = (
            f"{code.get('nearest')} ({_f(code.get('distance'), 1)}; {_f(code.get('spacing_median'), 1)}-"
            f"{_f(code.get('spacing_max'), 1)}){', **outside**' if code.get('outside') else ''}"
        )
        lines.append(
            f"| {row} | **{v['trust']}** | {v['nearest']} | {_f(v['own'], 1)} ({_f(v['vs_ceiling'], 1)}) "
            f"| {v['next']} "
            f"({_f(v['next_d'], 1)}) "
            f"| {_f(v['own_share'])} | {_f(r.get('two_sample'))} | {_f(r['spectrum']['peak_hz'], 3)} "
            f"| {_f(r['spectrum']['tremor_band_peak_hz'])} | {_f(r['outcomes']['reach_and_stop'])} "
            f"| {where} |"
        )
    lines.append(
        f"| {label}, recorded (held out) | | | | | | | {_f(rec['peak_hz'], 3)} | "
        f"{_f(rec['tremor_band_peak_hz'])} "
        f"| {_f(rec['outcomes']['reach_and_stop'])} | |"
    )
    lines += [
        "",
        "Ceiling (each comparison person driven again, other seeds):",
        "",
        "| row | nearest | d' own | next (d') | two-sample acc. |",
        "|---|---|---|---|---|",
    ]
    for row, r in res["ceiling"].items():
        d = r["distance"]
        others = {p: v for p, v in d["to"].items() if p != r["imitates"]}
        nxt = min(others, key=others.get) if others else None
        lines.append(
            f"| {row} | {d['nearest']} | {_f(d['own'], 1)} | {nxt} ({_f(others.get(nxt), 1)}) "
            f"| {_f(r['two_sample'])} |"
        )
    t = res.get("timings", {})
    lines += [
        "",
        f"Timings: reference and ceiling {_f(t.get('reference_s'), 0)} s, in the loop "
        f"{_f(t.get('in_loop_s'), 0)} s, total {_f(t.get('total_s'), 0)} s.",
        "",
    ]
    return "\n".join(lines)


def _plots(
    res: dict[str, Any], reference: Demonstrations, gen: Demonstrations, scenes: list[Any], out: Path
) -> list[Path | None]:
    """``trajectories.png`` (each held-out scene: the recording and the twins) and ``spectra.png``."""
    from harness.scenario import load_scenario
    from style_models.fidelity.figures import turn_rate_spectrum
    from style_models.fidelity.plots import _plt, _save, _scene_background

    plt = _plt()
    label = res["command"]["label"]
    rows = list(res["rows"])
    colors = plt.get_cmap("tab10")
    n = len(scenes)
    fig, axes = plt.subplots(1, n, figsize=(4.0 * n, 3.8), squeeze=False)
    for ax, s in zip(axes[0], scenes, strict=True):
        _scene_background(ax, load_scenario(s.scenario, check=False))
        rec = reference.select((reference.label == label) & (reference.scene == s.id))
        for e in rec.episodes():
            ax.plot(e.pose[:, 0], e.pose[:, 1], color="black", lw=1.6, label=f"{label}, recorded")
        for i, row in enumerate(rows):
            g = gen.select((gen.label == row) & (gen.scene == s.id))
            for j, e in enumerate(g.episodes()):
                ax.plot(
                    e.pose[:, 0], e.pose[:, 1], color=colors(i % 10), lw=0.8, label=row if j == 0 else None
                )
        ax.plot(*s.start[:2], "o", color="black", ms=4)
        ax.plot(*s.goal[:2], "*", color="black", ms=8)
        ax.set_aspect("equal")
        ax.set_title(s.id, fontsize=9)
    axes[0][0].legend(fontsize=6, loc="best")
    first = _save(plt, fig, out / "trajectories.png")

    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    f, p = turn_rate_spectrum(reference.select((reference.label == label) & (reference.split == "test")))
    m = f > 0
    ax.semilogy(f[m], p[m], color="black", lw=1.6, label=f"{label}, recorded")
    for i, row in enumerate(rows):
        ff, s = turn_rate_spectrum(gen.select(gen.label == row))
        ax.semilogy(ff[m], s[m], color=colors(i % 10), lw=0.8, label=row)
    greys = plt.get_cmap("Greys")
    others = res["compared_with"]
    for j, other in enumerate(others):  # the comparison persons, each named, in shades of grey
        ff, s = turn_rate_spectrum(reference.select((reference.label == other) & (reference.split == "test")))
        ax.semilogy(ff[m], s[m], color=greys(0.3 + 0.5 * j / max(1, len(others) - 1)), lw=0.6, ls="--",
                    label=f"{other} (comparison)")
    ax.set_xlabel("Hz")
    ax.set_ylabel("turn-rate power [(rad/s)^2/Hz]")
    ax.legend(fontsize=6)
    return [first, _save(plt, fig, out / "spectra.png")]
