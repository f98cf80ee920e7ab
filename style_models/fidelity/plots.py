"""The plots (matplotlib, PNG): Fig. 6 and Fig. 5 equivalents, spectra, confusion, style codes, K."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from style_models.fidelity.figures import turn_rate_spectrum

COLORS = {
    "synthetic": "black",
    "lord": "tab:red",
    "lord-opt": "tab:pink",
    "lord-paper": "tab:purple",
    "bc": "tab:blue",
    "cvae": "tab:green",
    "const-velocity": "tab:gray",
    "ceiling": "tab:orange",
}


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt: Any, fig: Any, path: Path) -> Path:
    """Lay out, write ``path`` (PNG, 110 dpi) and close ``fig``."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _system(row: str) -> str:
    return row.split(":", 1)[0].split("@")[0]


def _scene_background(ax: Any, sc: Any) -> None:
    """The room's bounds and static obstacles."""
    from matplotlib.patches import Circle, Polygon

    b = sc.map.bounds
    ax.plot(
        [b.xmin, b.xmax, b.xmax, b.xmin, b.xmin],
        [b.ymin, b.ymin, b.ymax, b.ymax, b.ymin],
        color="0.6",
        lw=0.8,
    )
    for _, box in sc.static_boxes():
        cx, cy, hx, hy, yaw = box
        c, s = math.cos(yaw), math.sin(yaw)
        pts = [
            (cx + c * dx - s * dy, cy + s * dx + c * dy)
            for dx, dy in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))
        ]
        ax.add_patch(Polygon(pts, closed=True, color="0.85"))
    for _, cyl in sc.static_circles():
        ax.add_patch(Circle((cyl[0], cyl[1]), cyl[2], color="0.85"))


def fig6(result: dict[str, Any], synthetic: Any, gen: Any, scenes: Any, out: Path) -> Path | None:
    """Each trained person: the synthetic recording and the generated users in the same held-out scene."""
    if gen is None:
        return None
    plt = _plt()
    persons = result["persons"]["trained"]
    sid = result["held_out_scenes"][0]
    fig, axes = plt.subplots(1, len(persons), figsize=(4 * len(persons), 4), squeeze=False)
    sc = scenes(sid)[0]
    for ax, p in zip(axes[0], persons, strict=True):
        _scene_background(ax, sc)
        m = np.flatnonzero((synthetic.label == p) & (synthetic.scene == sid))
        if len(m):
            e = synthetic.episode(int(m[0]))
            ax.plot(e.pose[:, 0], e.pose[:, 1], color=COLORS["synthetic"], lw=1.5, label=f"synthetic {p}")
        for row in (f"lord:{p}", f"lord-paper:{p}", f"bc:{p}", f"cvae:{p}"):
            m = np.flatnonzero((gen.label == row) & (gen.scene == sid))
            if len(m):
                e = gen.episode(int(m[0]))
                ax.plot(
                    e.pose[:, 0],
                    e.pose[:, 1],
                    color=COLORS[_system(row)],
                    lw=1.0,
                    label=row,
                    alpha=1.0 if row.startswith("lord:") else 0.6,
                )
        s = scenes.detail[sid]
        ax.plot(*s.start[:2], "o", color="k")
        ax.plot(*s.goal[:2], "*", color="k", ms=10)
        ax.set_title(f"{p} @ {sid}")
        ax.set_aspect("equal")
        ax.legend(fontsize=6, loc="best")
    return _save(plt, fig, out / "fig6_trajectories.png")


def spectra(result: dict[str, Any], ref: Any, gen: Any, ceiling: Any, out: Path) -> Path | None:
    """Turn-rate spectra per person: synthetic held-out, the ceiling, LORD and the baselines."""
    if gen is None:
        return None
    plt = _plt()
    persons = ref.persons
    ks = result["command"]["ks"]
    fig, axes = plt.subplots(1, len(persons), figsize=(3.6 * len(persons), 3.2), squeeze=False)
    for ax, p in zip(axes[0], persons, strict=True):
        f = ref.freq
        m = f > 0
        ax.semilogy(f[m], ref.spectra[p][m], color=COLORS["synthetic"], lw=1.5, label="synthetic")
        if ceiling is not None and np.any(ceiling.label == f"synthetic:{p}"):
            ff, s = turn_rate_spectrum(ceiling.select(ceiling.label == f"synthetic:{p}"))
            ax.semilogy(ff[m], s[m], color=COLORS["ceiling"], lw=0.8, label="synthetic, other seeds")
        tail = f"@k{max(ks)}:{p}" if p in result["persons"]["unseen"] else f":{p}"
        for system in ("lord", "lord-opt", "lord-paper", "bc", "cvae"):
            row = system + tail
            if np.any(gen.label == row):
                ff, s = turn_rate_spectrum(gen.select(gen.label == row))
                ax.semilogy(ff[m], s[m], color=COLORS[system], lw=0.8, label=row)
        ax.set_title(p)
        ax.set_xlabel("Hz")
        ax.legend(fontsize=6)
    axes[0][0].set_ylabel("turn-rate power [(rad/s)^2/Hz]")
    return _save(plt, fig, out / "spectra.png")


def confusion(result: dict[str, Any], out: Path) -> Path | None:
    """Confusion of the synthetic-only classifier on the first model's rows (share of each row's windows)."""
    plt = _plt()
    rows_d = result["models"][0]["rows"] if result["models"] else {}
    persons = result["persons"]["classifier_classes"]
    rows = [r for r in rows_d if rows_d[r]["windows"]]
    if not rows:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(2 + 1.1 * len(persons) * 2, 1.5 + 0.3 * len(rows)))
    for ax, kind in zip(axes, ("trajectory", "command"), strict=True):
        mat = np.array(
            [[rows_d[r][f"classifier_{kind}"]["confusion"][p] for p in persons] for r in rows], float
        )
        mat /= np.maximum(1, mat.sum(1, keepdims=True))
        ax.imshow(mat, vmin=0, vmax=1, cmap="Blues", aspect="auto")
        ax.set_xticks(range(len(persons)), persons, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(len(rows)), rows, fontsize=7)
        for i in range(len(rows)):
            for j in range(len(persons)):
                if mat[i, j] >= 0.05:
                    ax.text(
                        j,
                        i,
                        f"{mat[i, j]:.2f}",
                        ha="center",
                        va="center",
                        fontsize=6,
                        color="white" if mat[i, j] > 0.6 else "black",
                    )
        ax.set_title(f"classifier on the {kind}")
    return _save(plt, fig, out / "confusion.png")


def codes_pca(result: dict[str, Any], out: Path) -> Path | None:
    """2-D PCA of the first model's style codes: trained persons and few-shot persons at each K."""
    if not result["models"]:
        return None
    codes = result["models"][0].get("codes", {})
    if len(codes) < 2:
        return None
    plt = _plt()
    names = list(codes)
    x = np.array([codes[n] for n in names], float)
    trained = [i for i, n in enumerate(names) if "@k" not in n]
    mu = x[trained].mean(0)
    _, _, vt = np.linalg.svd(x - mu, full_matrices=False)
    z = (x - mu) @ vt[:2].T if vt.shape[0] >= 2 else np.c_[(x - mu) @ vt[:1].T, np.zeros(len(x))]
    fig, ax = plt.subplots(figsize=(5, 4.5))
    for i, n in enumerate(names):
        few = "@k" in n
        ax.plot(z[i, 0], z[i, 1], "^" if few else "o", color="tab:orange" if few else "tab:red", ms=7)
        ax.annotate(
            n.split(":", 1)[1] + (f" K={n.split('@k')[1].split(':')[0]}" if few else ""),
            z[i],
            fontsize=7,
            xytext=(3, 3),
            textcoords="offset points",
        )
    ax.set_title("style codes, PCA (o trained, ^ few-shot)")
    return _save(plt, fig, out / "codes_pca.png")


def fig5(examples: dict[str, Any], scenes: Any, out: Path) -> Path | None:
    """Pre-recorded test: recorded vs rolled-forward trajectory, one per row."""
    if not examples:
        return None
    plt = _plt()
    persons = list(dict.fromkeys(r.split(":", 1)[1] for r in examples))
    fig, axes = plt.subplots(1, len(persons), figsize=(4 * len(persons), 4), squeeze=False)
    for ax, p in zip(axes[0], persons, strict=True):
        drawn = False
        pts = []
        for row, (rec, rolled, sid, split, prefix) in examples.items():
            if row.split(":", 1)[1] != p:
                continue
            if not drawn:
                _scene_background(ax, scenes(sid)[0])
                ax.plot(
                    rec[:prefix, 0],
                    rec[:prefix, 1],
                    color="0.5",
                    lw=1.5,
                    ls="--",
                    label=f"first {prefix} frames (given)",
                )
                ax.plot(
                    rec[prefix - 1 :, 0],
                    rec[prefix - 1 :, 1],
                    color="black",
                    lw=1.5,
                    label=f"recorded ({split})",
                )
                ax.plot(rec[prefix - 1, 0], rec[prefix - 1, 1], "o", color="black")
                pts.append(rec[:, :2])
                drawn = True
            ax.plot(rolled[:, 0], rolled[:, 1], color=COLORS.get(_system(row), "tab:gray"), lw=1.0, label=row)
            pts.append(rolled[:, :2])
        if pts:
            allp = np.concatenate(pts)
            lo, hi = allp.min(0) - 0.5, allp.max(0) + 0.5
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title(p)
        ax.legend(fontsize=6)
    return _save(plt, fig, out / "fig5_prerecorded.png")


def few_shot(result: dict[str, Any], out: Path) -> Path | None:
    """Recall, d' own and two-sample accuracy against K, per system and unseen person (mean ± std)."""
    s = result["summary"]
    rows = [r for r in s if "@k" in r]
    if not rows:
        return None
    plt = _plt()
    metrics = (
        ("recall_trajectory", "classifier recall"),
        ("d_own", "d' own"),
        ("two_sample_acc", "two-sample acc."),
    )
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.5))
    groups: dict[tuple[str, str], list[tuple[int, str]]] = {}
    for r in rows:
        system = r.split("@")[0]
        k = int(r.split("@k")[1].split(":")[0])
        groups.setdefault((system, r.split(":", 1)[1]), []).append((k, r))
    styles = ["-", "--", ":", "-."]
    persons = sorted({p for _, p in groups})
    for ax, (m, title) in zip(axes, metrics, strict=True):
        for (system, p), lst in groups.items():
            lst.sort()
            k = [a for a, _ in lst]
            mean = [s[r][m]["mean"] if s[r][m]["mean"] is not None else np.nan for _, r in lst]
            std = [s[r][m]["std"] or 0.0 for _, r in lst]
            ax.errorbar(
                k,
                mean,
                yerr=std,
                color=COLORS.get(system, "k"),
                ls=styles[persons.index(p) % 4],
                marker="o",
                ms=3,
                capsize=2,
                label=f"{system} {p}",
            )
        ax.set_xscale("log")
        ax.set_xlabel("K demonstrations")
        ax.set_title(title)
    axes[0].legend(fontsize=6)
    return _save(plt, fig, out / "few_shot.png")


def draw_all(
    result: dict[str, Any],
    ref: Any,
    synthetic: Any,
    gen: Any,
    ceiling: Any,
    examples: dict[str, Any],
    scenes: Any,
    out: Path,
) -> list[str]:
    """Every plot; returns the file names written."""
    paths = [
        fig6(result, synthetic, gen, scenes, out),
        spectra(result, ref, gen, ceiling, out),
        confusion(result, out),
        codes_pca(result, out),
        fig5(examples, scenes, out),
        few_shot(result, out),
    ]
    return [p.name for p in paths if p is not None]
