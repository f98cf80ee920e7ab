"""Figures of a report, drawn with matplotlib (Agg) and returned as inline SVG text.

Every figure is a :class:`matplotlib.figure.Figure` (no pyplot state); SVG
text is kept as text (``svg.fonttype: none``, so names stay searchable and
escaped), and each figure gets its own id salt so that several SVGs in one
page never share an element id.
"""

from __future__ import annotations

import functools
import io
import itertools
import math
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402

#: Intervention bins of the trajectory colours: upper edges and colours.
INTERVENTION_BINS = (0.05, 0.25, 0.5, math.inf)
INTERVENTION_COLOURS = ("#2b6cb0", "#38a169", "#dd6b20", "#c53030")
INTERVENTION_LABELS = ("< 0.05", "0.05-0.25", "0.25-0.5", ">= 0.5")
#: Most points drawn per time series or trajectory (longer logs are decimated).
MAX_POINTS = 300

_salt = itertools.count()
_RC = {
    "svg.fonttype": "none",
    "font.size": 8,
    "axes.titlesize": 9,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.fontsize": 7,
    "legend.frameon": False,
    "lines.linewidth": 1.2,
}
_HEADER = re.compile(r"^.*?(?=<svg)", re.S)


def new_figure(width: float, height: float, *, layout: str | None = None) -> Figure:
    """A detached figure of ``width`` x ``height`` inches (draw inside ``styled()``).

    Per-episode figures use fixed margins: a constrained layout costs half
    the time of drawing one.
    """
    return Figure(figsize=(width, height), layout=layout)


def styled(fn: Callable[..., str]) -> Callable[..., str]:
    """Run a figure function under the report's matplotlib style."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> str:
        with matplotlib.rc_context(_RC):
            return fn(*args, **kwargs)

    return wrapper


def to_svg(fig: Figure) -> str:
    """The figure as an ``<svg>`` element (no XML header), with ids unique in the page."""
    buf = io.StringIO()
    with matplotlib.rc_context({**_RC, "svg.hashsalt": f"sctest-{next(_salt)}"}):
        fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None})
    return _HEADER.sub("", buf.getvalue(), count=1).strip()


def _decimate(n: int) -> np.ndarray:
    """Indices of at most :data:`MAX_POINTS` rows of ``n``, first and last kept."""
    if n <= MAX_POINTS:
        return np.arange(n)
    idx = np.linspace(0, n - 1, MAX_POINTS).round().astype(int)
    return np.unique(idx)


def step_intervention(log: Any, profile: Any) -> np.ndarray:
    """Per-step intervention, shape (n,).

    The arbiter's reported authority where given, else the normalised command
    difference ``max(|c - clip(u)| / limits)`` of ``docs/metrics.md``.
    """
    n = len(log)
    if n == 0:
        return np.zeros(0)
    user = np.asarray(log.user_cmd, dtype=float).reshape(n, 2)
    cmd = np.asarray(log.cmd, dtype=float).reshape(n, 2)
    scale = np.array([profile.v_max, profile.omega_max])
    lo = np.array([profile.v_min, -profile.omega_max])
    hi = np.array([profile.v_max, profile.omega_max])
    diff = np.max(np.abs(cmd - np.clip(user, lo, hi)) / scale, axis=1)
    auth = np.asarray(log.authority, dtype=float)
    return np.where(np.isfinite(auth), auth, diff)


def _draw_map(ax: Any, scenario: Any) -> None:
    for _, (cx, cy, hx, hy, yaw) in scenario.static_boxes():
        c, s = math.cos(yaw), math.sin(yaw)
        corners = [
            (cx + c * dx - s * dy, cy + s * dx + c * dy)
            for dx, dy in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))
        ]
        ax.add_patch(Polygon(corners, closed=True, fc="#4a5568", ec="none"))
    for _, (x, y, r) in scenario.static_circles():
        ax.add_patch(Circle((x, y), r, fc="#718096", ec="none"))
    for m in scenario.map.moving:
        p = np.asarray(m.path, dtype=float)
        ax.plot(p[:, 0], p[:, 1], ls="--", lw=0.8, color="#a0aec0")
        ax.add_patch(Circle(tuple(p[0]), m.radius, fc="none", ec="#a0aec0", lw=0.8))
    b = scenario.map.bounds
    ax.set_xlim(b.xmin - 0.2, b.xmax + 0.2)
    ax.set_ylim(b.ymin - 0.2, b.ymax + 0.2)
    g = scenario.goal
    ax.add_patch(Circle((g.x, g.y), g.tolerance, fc="#c6f6d5", ec="#2f855a", lw=0.8))


@styled
def episode_figure(
    log: Any, scenario: Any | None, profile: Any, *, min_clearance: float | None = None
) -> str:
    """Map with the trajectory coloured by intervention; commands and clearance over time.

    Args:
        log: the episode's :class:`harness.steplog.StepLog` (may be empty or partial).
        scenario: the realised :class:`harness.scenario.Scenario` for the map, or ``None``.
        profile: the chair's limits (:class:`harness.chair.ChairProfile`).
        min_clearance: a clearance bound of the criteria to draw [m].
    """
    fig = new_figure(9.0, 3.6)
    gs = fig.add_gridspec(
        3,
        2,
        width_ratios=[1.15, 1.0],
        left=0.065,
        right=0.985,
        bottom=0.12,
        top=0.84,
        wspace=0.22,
        hspace=0.12,
    )
    ax_map = fig.add_subplot(gs[:, 0])
    ax_v = fig.add_subplot(gs[0, 1])
    ax_w = fig.add_subplot(gs[1, 1], sharex=ax_v)
    ax_c = fig.add_subplot(gs[2, 1], sharex=ax_v)
    n = len(log)
    if scenario is not None:
        _draw_map(ax_map, scenario)
    ax_map.set_aspect("equal", adjustable="box")

    ax_map.set_xlabel("x [m]")
    ax_map.set_ylabel("y [m]")
    if n:
        idx = _decimate(n)
        xy = np.asarray(log.pose, dtype=float)[:, :2]
        xy = np.vstack([xy, np.asarray(log.final_pose, dtype=float)[None, :2]])
        level = np.digitize(step_intervention(log, profile), INTERVENTION_BINS[:-1])
        pts = np.append(idx, n)  # the final pose closes the last segment
        seg_level = level[pts[:-1]]
        start = 0
        for k in range(1, len(seg_level) + 1):  # one polyline per run of equal colour
            if k == len(seg_level) or seg_level[k] != seg_level[start]:
                run = pts[start : k + 1]
                ax_map.plot(
                    xy[run, 0],
                    xy[run, 1],
                    color=INTERVENTION_COLOURS[seg_level[start]],
                    lw=1.6,
                    solid_capstyle="round",
                )
                start = k
        ax_map.plot(*xy[0], marker="o", color="black", ms=4)
        hits = np.flatnonzero(np.asarray(log.contact, dtype=bool))
        if hits.size:
            ax_map.plot(xy[hits, 0], xy[hits, 1], ls="none", marker="x", color="#e53e3e", ms=6, mew=1.5)
        handles = [Line2D([], [], color=c, lw=2) for c in INTERVENTION_COLOURS]
        fig.legend(
            handles,
            INTERVENTION_LABELS,
            loc="lower left",
            bbox_to_anchor=(0.065, 0.86),
            ncol=4,
            title="trajectory, coloured by intervention",
            title_fontsize=8,
            columnspacing=1.0,
            handlelength=1.5,
        )
        t = np.asarray(log.t, dtype=float)[idx]
        u = np.asarray(log.user_cmd, dtype=float)[idx]
        c = np.asarray(log.cmd, dtype=float)[idx]
        for ax, j, name in ((ax_v, 0, "v [m/s]"), (ax_w, 1, "omega [rad/s]")):
            ax.plot(t, u[:, j], color="#a0aec0", lw=1.0, label="user")
            ax.plot(t, c[:, j], color="#2b6cb0", lw=1.2, label="executed")
            ax.set_ylabel(name)
        ax_v.legend(loc="upper right", ncol=2)
        clear = np.asarray(log.clearance, dtype=float)[idx]
        ax_c.plot(t, np.where(np.isfinite(clear), clear, np.nan), color="#2d3748")
        ax_c.axhline(0.0, color="#e53e3e", lw=0.8)
        if min_clearance is not None:
            ax_c.axhline(min_clearance, color="#dd6b20", lw=0.8, ls="--")
        ax_c.set_ylabel("clearance [m]")
    else:
        for ax in (ax_v, ax_w, ax_c):
            ax.text(0.5, 0.5, "no steps recorded", ha="center", va="center", transform=ax.transAxes)
    ax_c.set_xlabel("t [s]")
    ax_v.set_title("user's versus executed command; clearance", loc="left")
    for ax in (ax_v, ax_w):
        ax.tick_params(labelbottom=False)
    out = to_svg(fig)
    fig.clear()
    return out


def _metric_values(records: Sequence[Mapping[str, Any]], metric: str, scale: float = 1.0) -> list[float]:
    out = []
    for r in records:
        v = (r.get("metrics") or {}).get(metric)
        if v is not None and not isinstance(v, bool) and math.isfinite(float(v)):
            out.append(float(v) * scale)
    return out


@styled
def comparison_figure(
    arbiters: Sequence[str],
    records_by_arbiter: Mapping[str, Sequence[Mapping[str, Any]]],
    rates_by_arbiter: Mapping[str, Mapping[str, Any]],
    cell_points: Sequence[tuple[str, float | None, float | None]],
) -> str:
    """Arbiters side by side: clearance, rates, intervention versus safety, solve time.

    Args:
        arbiters: the arbiter labels, in display order.
        records_by_arbiter: each arbiter's ok episodes.
        rates_by_arbiter: each arbiter's pooled ``collision`` and ``success``
            :class:`harness.stats.Rate`.
        cell_points: per cell ``(arbiter, mean intervention, collision rate)``.
    """
    fig = new_figure(9.0, 5.6, layout="constrained")
    axs = fig.subplots(2, 2)
    pos = np.arange(len(arbiters))
    names = [a if len(a) <= 18 else a[:17] + "~" for a in arbiters]
    colours = matplotlib.colormaps["tab10"]

    def boxes(ax: Any, metric: str, scale: float, title: str, ylabel: str, log: bool = False) -> None:
        data = [_metric_values(records_by_arbiter.get(a, []), metric, scale) for a in arbiters]
        has = [i for i, d in enumerate(data) if d]
        if has:
            ax.boxplot(
                [data[i] for i in has],
                positions=pos[has],
                widths=0.5,
                showfliers=False,
                medianprops={"color": "#2b6cb0"},
            )
        else:
            ax.text(0.5, 0.5, f"no {metric} recorded", ha="center", va="center", transform=ax.transAxes)
        if log and has and all(min(data[i]) > 0 for i in has):
            ax.set_yscale("log")
        ax.set_xticks(pos, names, rotation=20, ha="right")
        ax.set_title(title)
        ax.set_ylabel(ylabel)

    boxes(axs[0, 0], "min_clearance", 1.0, "minimum clearance per episode", "[m]")
    ax = axs[0, 1]
    for off, key, colour in ((-0.17, "collision", "#c53030"), (0.17, "success", "#2f855a")):
        est, lo, hi = [], [], []
        for a in arbiters:
            r = rates_by_arbiter[a][key]
            e = r.estimate if r.estimate is not None else math.nan
            est.append(e)
            lo.append(max(0.0, e - r.lower) if r.n else 0.0)
            hi.append(max(0.0, r.upper - e) if r.n else 0.0)
        ax.bar(pos + off, est, width=0.32, color=colour, alpha=0.75, label=f"{key} rate")
        ax.errorbar(pos + off, est, yerr=[lo, hi], fmt="none", ecolor="black", elinewidth=0.8, capsize=2)
    ax.set_ylim(0, 1.25)
    ax.set_yticks([0, 0.25, 0.5, 0.75, 1.0])
    ax.set_xticks(pos, names, rotation=20, ha="right")
    ax.set_title("collision and success rates (95% Clopper-Pearson)")
    ax.legend(loc="upper center", ncol=2)
    ax = axs[1, 0]
    for i, a in enumerate(arbiters):
        pts = [(x, y) for arb, x, y in cell_points if arb == a and x is not None and y is not None]
        if pts:
            xs, ys = zip(*pts, strict=True)
            ax.scatter(xs, ys, s=14, color=colours(i % 10), label=names[i])
    ax.set_xlabel("mean intervention (per cell)")
    ax.set_ylabel("collision rate (per cell)")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title("intervention versus safety")
    if ax.get_legend_handles_labels()[0]:  # no point when every cell errored: no legend (nor its warning)
        ax.legend(loc="best")
    boxes(
        axs[1, 1], "solve_time_p99", 1e3, "arbiter solve time, 99th percentile per episode", "[ms]", log=True
    )
    out = to_svg(fig)
    fig.clear()
    return out


__all__ = [
    "INTERVENTION_BINS",
    "MAX_POINTS",
    "comparison_figure",
    "episode_figure",
    "new_figure",
    "step_intervention",
    "to_svg",
]
