"""Can the styles of a dataset be told apart? A window classifier on held-out scenes.

A dataset whose styles cannot be told apart cannot teach a style model. This
module measures it the simple way: hand-made features of each 64-frame
window, a small classifier trained
on the windows of the *train* scenes and scored on the windows of the
held-out *test* scenes (a one-hidden-layer network by default, the linear
model on request), once on the trajectory (poses and plans only, what a
style model sees) and once on the command stream (the stick deflections).

It also gives the paper's assumption (one person's demonstrations vary far
less than people differ) a number, :func:`person_spread`: the distance
between the two nearest people in units of one person's
demonstration-to-demonstration standard deviation (``d'``).

Trajectory features of a window (poses ``p_k``, plans ``P_k``), from the
per-step forward speed ``v``, turn rate ``w``, cross-track offset ``e`` and
heading error ``psi`` to the plan: means and spreads; mean absolute first and
second differences; log band powers of ``w`` and ``v`` (0-0.3, 0.3-0.8,
0.8-2, 2-3.5, 3.5-5 Hz at 10 Hz); share of steps at rest, reversing, and
with a constant turn rate; tail weight (kurtosis) and lag-1 correlation of
the differences. Command features: the same kind of statistics of ``jx, jy``
plus the share of exactly repeated commands and of jumps.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from style_models.demos import Demonstrations
from style_models.windows import Windows

BANDS = ((0.0, 0.3), (0.3, 0.8), (0.8, 2.0), (2.0, 3.5), (3.5, 5.01))


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _band_powers(x: np.ndarray, dt: float) -> np.ndarray:
    """Log power of ``x`` (B, n) in :data:`BANDS` (relative to Nyquist), shape (B, len(BANDS))."""
    n = x.shape[1]
    xc = x - x.mean(axis=1, keepdims=True)
    win = np.hanning(n)
    spec = np.abs(np.fft.rfft(xc * win, axis=1)) ** 2 / n
    f = np.fft.rfftfreq(n, dt)
    nyq = 0.5 / dt
    out = []
    for lo, hi in BANDS:
        lo, hi = lo * nyq / 5.0, hi * nyq / 5.0
        m = (f >= lo) & (f < hi)
        out.append(np.log(spec[:, m].sum(axis=1) + 1e-8) if m.any() else np.zeros(len(x)))
    return np.stack(out, axis=1)


def _stats(d: np.ndarray) -> list[np.ndarray]:
    """Kurtosis (log) and lag-1 and lag-2 correlations of differences ``d`` (B, n)."""
    dc = d - d.mean(axis=1, keepdims=True)
    var = (dc**2).mean(axis=1) + 1e-12
    kurt = np.log((dc**4).mean(axis=1) / var**2 + 1e-6)
    ac1 = (dc[:, 1:] * dc[:, :-1]).mean(axis=1) / var
    ac2 = (dc[:, 2:] * dc[:, :-2]).mean(axis=1) / var
    return [kurt, ac1, ac2]


def _quantiles(x: np.ndarray) -> list[np.ndarray]:
    """10th, 50th and 90th percentiles of each row of ``x`` (B, n)."""
    q = np.percentile(x, [10, 50, 90], axis=1)
    return [q[0], q[1], q[2]]


def _corr(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise correlation of ``a`` and ``b`` (B, n); 0 where either is constant."""
    ac = a - a.mean(1, keepdims=True)
    bc = b - b.mean(1, keepdims=True)
    den = np.sqrt((ac**2).sum(1) * (bc**2).sum(1))
    return np.where(den > 1e-12, (ac * bc).sum(1) / np.maximum(den, 1e-12), 0.0)


def _skew(x: np.ndarray) -> np.ndarray:
    xc = x - x.mean(axis=1, keepdims=True)
    return (xc**3).mean(1) / (xc.std(1) ** 3 + 1e-6)


def trajectory_features(pose: np.ndarray, plan: np.ndarray, dt: float) -> np.ndarray:
    """Features of windows from poses (B, X, 3) and plans (B, X, 10, 2); shape (B, n_features)."""
    d = np.diff(pose, axis=1)
    th = pose[:, :-1, 2]
    v = (np.cos(th) * d[..., 0] + np.sin(th) * d[..., 1]) / dt
    w = _wrap(d[..., 2]) / dt
    seg = plan[:, :, -1] - plan[:, :, 0]
    slen = np.linalg.norm(seg, axis=-1)
    ok = slen > 1e-6
    ang = np.arctan2(seg[..., 1], seg[..., 0])
    rel = pose[..., :2] - plan[:, :, 0]
    e = np.where(ok, (-np.sin(ang) * rel[..., 0] + np.cos(ang) * rel[..., 1]), 0.0)
    psi = np.where(ok, _wrap(pose[..., 2] - ang), 0.0)
    dv, dw = np.diff(v, axis=1), np.diff(w, axis=1)
    ddw = np.diff(dw, axis=1)
    feats = [
        v.mean(1),
        v.std(1),
        v.max(1),
        w.mean(1),
        w.std(1),
        np.abs(w).mean(1),
        e.mean(1),
        e.std(1),
        psi.mean(1),
        psi.std(1),
        np.abs(psi).mean(1),
        np.log(np.abs(dv).mean(1) + 1e-6),
        np.log(np.abs(dw).mean(1) + 1e-6),
        np.log(np.abs(ddw).mean(1) + 1e-6),
        np.log(np.abs(dw).max(1) + 1e-6),
        (np.abs(v) < 0.02).mean(1),
        (v < -0.02).mean(1),
        (np.abs(dw) < 1e-3).mean(1),
        (np.abs(dv) < 1e-3).mean(1),
        (np.abs(dv) > 0.05).mean(1),
        (np.abs(dw) > 0.15).mean(1),
        *_stats(dw),
        *_stats(dv),
        _skew(w),
        _skew(v),
        _skew(psi),
        *_quantiles(w),
        *_quantiles(psi),
        *_quantiles(v),
        _corr(np.abs(w), v),
        _corr(w, v),
        _corr(np.abs(dw), np.abs(dv)),
    ]
    return np.concatenate([np.stack(feats, 1), _band_powers(w, dt), _band_powers(v, dt)], axis=1)


def command_features(joy: np.ndarray, dt: float) -> np.ndarray:
    """Features of windows of stick deflections (B, X, 2); shape (B, n_features)."""
    jx, jy = joy[..., 0], joy[..., 1]
    d = np.diff(joy, axis=1)
    d2 = np.diff(d, axis=1)
    dn = np.abs(d).max(axis=-1)
    feats = [
        jx.mean(1),
        jx.std(1),
        jy.mean(1),
        jy.std(1),
        np.abs(jy).mean(1),
        np.log(np.abs(d[..., 0]).mean(1) + 1e-6),
        np.log(np.abs(d[..., 1]).mean(1) + 1e-6),
        (dn < 1e-12).mean(1),
        (dn > 0.4).mean(1),
        (np.abs(joy).max(-1) < 1e-12).mean(1),
        (jx < -1e-6).mean(1),
        (dn > 0.1).mean(1),
        *_stats(d[..., 0]),
        *_stats(d[..., 1]),
        _skew(jx),
        _skew(jy),
        *_quantiles(jx),
        *_quantiles(jy),
        _corr(np.abs(jy), jx),
        _corr(jy, jx),
        _corr(np.abs(d[..., 1]), np.abs(d[..., 0])),
        np.log(np.abs(d2[..., 0]).mean(1) + 1e-6),
        np.log(np.abs(d2[..., 1]).mean(1) + 1e-6),
        np.log(np.abs(d[..., 0]).max(1) + 1e-6),
        np.log(np.abs(d[..., 1]).max(1) + 1e-6),
    ]
    return np.concatenate([np.stack(feats, 1), _band_powers(jy, dt), _band_powers(jx, dt)], axis=1)


def window_features(w: Windows, idx: np.ndarray, kind: str, chunk: int = 4096) -> np.ndarray:
    """Features of windows ``idx`` of ``w`` (which must be in the paper form)."""
    out = []
    dt = w.demos.dt
    for a in range(0, len(idx), chunk):
        ix = w._index(idx[a : a + chunk])
        f = w.frames
        if kind == "trajectory":
            out.append(trajectory_features(f["pose"][ix], f["plan"][ix], dt))
        else:
            out.append(command_features(f["joystick"][ix], dt))
    return np.concatenate(out) if out else np.zeros((0, 1))


class Softmax:
    """Multinomial logistic regression on standardised features (full-batch gradient descent, L2)."""

    def __init__(self, l2: float = 1e-3, steps: int = 3000, lr: float = 0.5) -> None:
        self.l2, self.steps, self.lr = l2, steps, lr

    def fit(self, x: np.ndarray, y: np.ndarray, n_classes: int) -> Softmax:
        """Fit on (n, d) features and (n,) labels."""
        self.mu = x.mean(0)
        self.sd = x.std(0) + 1e-9
        z = (x - self.mu) / self.sd
        n, d = z.shape
        W = np.zeros((d, n_classes))
        b = np.zeros(n_classes)
        Y = np.eye(n_classes)[y]
        # class-balanced weights
        cw = n / (n_classes * np.maximum(1, np.bincount(y, minlength=n_classes)))
        sw = cw[y][:, None]
        mW, vW, mb, vb = (np.zeros_like(W), np.zeros_like(W), np.zeros_like(b), np.zeros_like(b))
        for t in range(1, self.steps + 1):  # Adam
            logits = z @ W + b
            logits -= logits.max(1, keepdims=True)
            p = np.exp(logits)
            p /= p.sum(1, keepdims=True)
            g = sw * (p - Y) / n
            gW = z.T @ g + self.l2 * W
            gb = g.sum(0)
            for m, v, gr, par in ((mW, vW, gW, W), (mb, vb, gb, b)):
                m *= 0.9
                m += 0.1 * gr
                v *= 0.999
                v += 0.001 * gr**2
                par -= self.lr * 0.1 * (m / (1 - 0.9**t)) / (np.sqrt(v / (1 - 0.999**t)) + 1e-8)
        self.W, self.b = W, b
        return self

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Class index per row of (n, d) features."""
        return np.argmax(((x - self.mu) / self.sd) @ self.W + self.b, axis=1)


class MLP:
    """One hidden layer (64 ReLU units) on standardised features; full-batch Adam, seeded (torch, CPU)."""

    def __init__(
        self, hidden: int = 64, steps: int = 600, lr: float = 1e-2, weight_decay: float = 1e-4, seed: int = 0
    ) -> None:
        self.hidden, self.steps, self.lr, self.wd, self.seed = hidden, steps, lr, weight_decay, seed

    def fit(self, x: np.ndarray, y: np.ndarray, n_classes: int) -> MLP:
        """Fit on (n, d) features and (n,) labels (class-balanced loss)."""
        import torch

        torch.manual_seed(self.seed)
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            self.mu = x.mean(0)
            self.sd = x.std(0) + 1e-9
            z = torch.tensor((x - self.mu) / self.sd, dtype=torch.float32)
            t = torch.tensor(y, dtype=torch.long)
            counts = np.maximum(1, np.bincount(y, minlength=n_classes))
            w = torch.tensor(len(y) / (n_classes * counts), dtype=torch.float32)
            self.net = torch.nn.Sequential(
                torch.nn.Linear(z.shape[1], self.hidden),
                torch.nn.ReLU(),
                torch.nn.Linear(self.hidden, n_classes),
            )
            opt = torch.optim.Adam(self.net.parameters(), lr=self.lr, weight_decay=self.wd)
            for _ in range(self.steps):
                opt.zero_grad()
                loss = torch.nn.functional.cross_entropy(self.net(z), t, weight=w)
                loss.backward()
                opt.step()
        finally:
            torch.set_num_threads(threads)
        return self

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Class index per row of (n, d) features."""
        import torch

        with torch.no_grad():
            z = torch.tensor((x - self.mu) / self.sd, dtype=torch.float32)
            return self.net(z).argmax(1).numpy()


CLASSIFIERS = {"mlp": MLP, "linear": Softmax}


@dataclass
class SeparabilityReport:
    """Per-label recall on held-out scenes, for trajectory and command windows."""

    labels: list[str]
    trajectory: dict[str, float]
    command: dict[str, float]
    trajectory_accuracy: float
    command_accuracy: float
    confusion: dict[str, list[list[int]]]
    windows: dict[str, int]
    spread: dict[str, Any]
    classifier: str = "mlp"

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return dict(self.__dict__)

    def format(self) -> str:
        """A table for the terminal."""
        lines = [f"{'label':16s} {'trajectory':>10s} {'command':>8s}"]
        for lab in self.labels:
            lines.append(f"{lab:16s} {100 * self.trajectory[lab]:9.1f}% {100 * self.command[lab]:7.1f}%")
        lines.append(
            f"{'overall':16s} {100 * self.trajectory_accuracy:9.1f}% {100 * self.command_accuracy:7.1f}%"
        )
        lines.append(
            f"{'minimum':16s} {100 * min(self.trajectory.values()):9.1f}% "
            f"{100 * min(self.command.values()):7.1f}%"
        )
        w = self.windows
        lines.append(
            f"windows: {w['train']} train, {w['test']} test (held-out scenes), length {w['length']}, "
            f"classifier {self.classifier}"
        )
        s = self.spread
        if s.get("pairs"):
            a, b = s["nearest_pair"]
            lines.append(
                f"people apart: nearest pair {a} vs {b} at d' = {s['d_prime_min']:.1f} within-person SDs "
                f"(median pair {s['d_prime_median']:.1f}); Euclidean: within-person RMS "
                f"{s['within_rms']:.2f}, nearest means {s['between_min']:.2f}"
            )
        return "\n".join(lines)


def person_spread(
    demos: Demonstrations, length: int = 64, stride: int = 4, shrink: float = 0.2
) -> dict[str, Any]:
    """How far apart people are, in units of one person's demonstration-to-demonstration spread.

    Each episode is summarised by the mean of its windows' (standardised)
    trajectory features. With ``S`` the pooled within-person covariance of
    those summaries (shrunk toward its diagonal by ``shrink``), the distance
    of two people is the Mahalanobis distance of their means,
    ``d' = sqrt((m_a - m_b)^T S^-1 (m_a - m_b))``: the number of
    within-person standard deviations between them along the direction that
    separates them best (the sensitivity index of a linear discriminant).
    ``d_prime_min`` over all pairs is the figure; ``within_rms`` and
    ``between_min`` give the plain Euclidean view.
    """
    w = Windows(demos, length=length, stride=stride, form="paper", pad=0)
    x = window_features(w, np.arange(len(w)), "trajectory")
    z = (x - x.mean(0)) / (x.std(0) + 1e-9)
    eps = np.unique(w.episode)
    ep_feat = np.stack([z[w.episode == e].mean(0) for e in eps])
    ep_lab = demos.label[eps]
    labels = list(dict.fromkeys(ep_lab.tolist()))
    cents = {lab: ep_feat[ep_lab == lab].mean(0) for lab in labels}
    resid = np.concatenate([ep_feat[ep_lab == lab] - cents[lab] for lab in labels])
    dof = max(1, len(resid) - len(labels))
    cov = resid.T @ resid / dof
    cov = (1 - shrink) * cov + shrink * np.diag(np.diag(cov)) + 1e-9 * np.eye(len(cov))
    inv = np.linalg.inv(cov)
    within = {
        lab: float(np.sqrt(((ep_feat[ep_lab == lab] - cents[lab]) ** 2).sum(1).mean())) for lab in labels
    }
    within_rms = float(np.sqrt(np.mean([v**2 for v in within.values()])))
    pairs: dict[str, dict[str, float]] = {}
    for i, a in enumerate(labels):
        for b in labels[i + 1 :]:
            dm = cents[a] - cents[b]
            pairs[f"{a}|{b}"] = {
                "euclidean": float(np.linalg.norm(dm)),
                "d_prime": float(np.sqrt(dm @ inv @ dm)),
            }
    if not pairs:
        return {
            "labels": labels,
            "within_rms": within_rms,
            "d_prime_min": math.nan,
            "nearest_pair": [],
            "between_min": math.nan,
            "pairs": {},
        }
    nearest = min(pairs, key=lambda k: pairs[k]["d_prime"])
    return {
        "labels": labels,
        "episodes": int(len(eps)),
        "features": int(z.shape[1]),
        "within": within,
        "within_rms": within_rms,
        "between_min": min(p["euclidean"] for p in pairs.values()),
        "d_prime_min": pairs[nearest]["d_prime"],
        "d_prime_median": float(np.median([p["d_prime"] for p in pairs.values()])),
        "nearest_pair": nearest.split("|"),
        "pairs": pairs,
    }


#: Bootstrap resamples behind :func:`nearest_shares`.
SHARE_DRAWS = 1000


def nearest_shares(sample: np.ndarray, references: dict[str, np.ndarray], inv: np.ndarray, *,
                   seed: int, draws: int = SHARE_DRAWS) -> dict[str, float]:
    """How sure "the nearest person" is: the share of bootstrap resamples in which each person is nearest.

    ``sample`` (n, F) are a row's episode summaries, ``references`` each
    person's (m, F), ``inv`` the inverse covariance of the distance (the
    ``d'`` of :func:`person_spread`). Each draw resamples the episodes of
    both sides with replacement and takes the person whose mean is nearest
    the row's mean; with 8 episodes a row, a verdict won by 0.01 ``d'``
    gets a share near one half, one won by several ``d'`` a share near 1.
    Draws come from ``np.random.default_rng(seed)``; the shares sum to 1.
    """
    names = [n for n, r in references.items() if len(r)]
    if not len(sample) or not names:
        return {}
    rng = np.random.default_rng(seed)

    def means(x: np.ndarray) -> np.ndarray:
        return x[rng.integers(0, len(x), size=(draws, len(x)))].mean(1)

    s = means(np.asarray(sample, float))
    d2 = np.stack([np.einsum("df,fg,dg->d", s - c, inv, s - c)
                   for c in (means(np.asarray(references[n], float)) for n in names)], axis=1)
    counts = np.bincount(np.argmin(d2, axis=1), minlength=len(names))
    return {n: float(counts[i] / draws) for i, n in enumerate(names)}


def row_seed(name: str) -> int:
    """A seed of its own for a figure's row (its name's CRC-32): adding a row moves no other row's draws."""
    return zlib.crc32(name.encode())


def separability(
    demos: Demonstrations,
    *,
    length: int = 64,
    train_stride: int = 2,
    test_stride: int = 1,
    classifier: str = "mlp",
) -> SeparabilityReport:
    """Train on the train scenes' windows, score on the test scenes' (see the module docstring).

    Args:
        demos: the dataset (with a ``test`` split of held-out scenes).
        length: window length [frames].
        train_stride: stride of the training windows.
        test_stride: stride of the scored windows (1: every window).
        classifier: ``mlp`` (one hidden layer, the default) or ``linear``
            (multinomial logistic regression).
    """
    if classifier not in CLASSIFIERS:
        from harness.errors import ConfigError

        raise ConfigError(
            f"unknown classifier {classifier!r}",
            path="classifier",
            value=classifier,
            expected=" or ".join(CLASSIFIERS),
        )
    labels = demos.labels
    tr = Windows(demos, length=length, stride=train_stride, form="paper", pad=0, split="train", labels=labels)
    te = Windows(demos, length=length, stride=test_stride, form="paper", pad=0, split="test", labels=labels)
    if len(tr) == 0 or len(te) == 0:
        from harness.errors import DataError

        raise DataError(
            f"need windows of {length} frames in both splits; got {len(tr)} train and {len(te)} test "
            "(generate with held-out scenes and episodes longer than the window)"
        )
    res: dict[str, dict[str, float]] = {}
    acc: dict[str, float] = {}
    conf: dict[str, list[list[int]]] = {}
    for kind in ("trajectory", "command"):
        xtr = window_features(tr, np.arange(len(tr)), kind)
        xte = window_features(te, np.arange(len(te)), kind)
        model = CLASSIFIERS[classifier]().fit(xtr, tr.y, len(labels))
        pred = model.predict(xte)
        cm = np.zeros((len(labels), len(labels)), dtype=int)
        np.add.at(cm, (te.y, pred), 1)
        res[kind] = {lab: float(cm[i, i] / max(1, cm[i].sum())) for i, lab in enumerate(labels)}
        acc[kind] = float(np.trace(cm) / max(1, cm.sum()))
        conf[kind] = cm.tolist()
    return SeparabilityReport(
        labels=labels,
        trajectory=res["trajectory"],
        command=res["command"],
        trajectory_accuracy=acc["trajectory"],
        command_accuracy=acc["command"],
        confusion=conf,
        windows={"train": len(tr), "test": len(te), "length": length},
        spread=person_spread(demos, length=length),
        classifier=classifier,
    )
