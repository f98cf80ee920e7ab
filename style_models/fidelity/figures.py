"""The figures: how close a generated user's driving is to the synthetic person it imitates.

A :class:`Reference` holds what every comparison needs from the synthetic
recordings (the dataset's, plus any new persons recorded for the
evaluation): a style classifier per stream trained on the *train* scenes
only, the held-out scenes' recordings of each person, the within-person
spread for the distance matrix and each person's turn-rate spectrum.
:func:`row_figures` then scores generated recordings, one *row* per
generated user (``lord:weaver``, ``bc@k3:spastic``, ``synthetic:weaver``
for the ceiling), each with the person it ``imitates``:

classifier
    The window classifier of ``style_models.separability`` (hand-made
    features, one hidden layer) trained on synthetic train-scene windows,
    once on the trajectory (poses and plans) and once on the joystick-command
    stream; per row the *recall* (share of its windows given the imitated
    person's label) and its confusion row (how many windows went to each
    person). Ceiling: the synthetic persons' own held-out windows.
    With ``among`` (the trained persons), a second classifier per stream
    whose classes are those persons alone (``classifier_<kind>_trained``):
    is a trained person's user taken for itself among the persons the model
    learnt? The first one also has the unseen persons as classes, three
    weavers among them, which no synthetic weaver's own recordings tell
    apart reliably (its ceiling there is well below 0.9).
distance
    Each episode is summarised by the mean of its windows' standardised
    trajectory features; the distance of a row to a synthetic person is the
    Mahalanobis distance of their mean summaries under the pooled
    within-person covariance of the synthetic *train* episodes (the ``d'``
    of ``separability.person_spread``, in within-person standard
    deviations), to that person's held-out episodes. Features are
    standardised on the synthetic train windows; features constant there
    are dropped, standardised values are clipped at +-10 and the
    within-person variances floored at 0.01 (shrunk 20 % toward the
    diagonal), so that one feature no synthetic person ever shows (a
    reversing share, say) cannot make every distance astronomical. *Diagonal dominance*:
    the row is nearer its own person than every other (``margin`` = nearest
    other / own, > 1 when dominant), and how sure that verdict is
    (``own_share``: the share of 1000 bootstrap resamples of the row's and
    every person's held-out episodes in which the imitated person is the
    nearest, ``separability.nearest_shares``; a verdict won by a hair
    is near one half).
two_sample
    A classifier two-sample test: a linear classifier (a shrunk linear
    discriminant on the standardised trajectory features) learns to tell the
    row's windows from the imitated person's held-out synthetic windows on
    one half of the episodes and is scored (balanced accuracy) on the other,
    and the other way round (two folds, averaged; alternate episodes, or when
    either sample has a single episode, the first and second half of every
    episode, leaving out the windows that share frames across the cut);
    0.5 means indistinguishable, 1.0 trivially told apart.
spectrum
    The mean periodogram of the executed turn rate (omega from the poses),
    its peak frequency in 0.05 Hz .. Nyquist and in the tremor band 2-5 Hz,
    and the log-spectral distance
    to the imitated person's (RMS of ``log10`` power ratios over 20
    log-spaced bands).
outcomes
    reach-and-stop (the chair came to rest within the goal tolerance), stop
    (it came to rest anywhere), collision (any contact in the episode).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from harness.errors import DataError
from style_models.demos import Demonstrations
from style_models.separability import nearest_shares, row_seed

REST_V, REST_W = 0.02, 0.05
SPECTRUM_NFFT = 1024
SPECTRUM_BAND = (0.05, 5.0)
#: The band where a tremor shows in the executed turn rate (the chair low-passes it) [Hz].
TREMOR_BAND = (2.0, 5.0)
#: Standardised window features are clipped at +-Z_CLIP (one feature a person never shows cannot dominate).
Z_CLIP = 10.0
#: Floor of the within-person variances of the episode summaries (in window-feature variance units).
VAR_FLOOR = 1e-2
#: Shrinkage of the two-sample test's pooled covariance toward a multiple of the identity.
LDA_SHRINK = 0.5


def _windows(
    demos: Demonstrations, length: int, stride: int, split: str | None = None, labels: list[str] | None = None
) -> Any:
    return demos.windows(length, stride, form="paper", pad=0, split=split, labels=labels)


def _features(w: Any, kind: str) -> np.ndarray:
    from style_models.separability import window_features

    if len(w) == 0:
        return np.zeros((0, 0))
    return window_features(w, np.arange(len(w)), kind)


def turn_rate_spectrum(
    demos: Demonstrations | None, nfft: int = SPECTRUM_NFFT
) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies [Hz] and the mean periodogram of the executed turn rate over the episodes of ``demos``.

    Each episode's turn rate (``diff(theta) / dt``, linearly detrended, Hann
    window) is zero-padded to ``nfft`` and normalised by its length, so long
    and short episodes weigh alike.
    """
    dt = demos.dt if demos is not None else 0.1
    f = np.fft.rfftfreq(nfft, dt)
    acc = np.zeros(len(f))
    n = 0
    for e in demos.episodes() if demos is not None else []:
        w = np.diff(e.pose[:, 2])[:nfft] / dt
        if len(w) < 16:
            continue
        k = np.arange(len(w))
        w = w - np.polyval(np.polyfit(k, w, 1), k)
        win = np.hanning(len(w))
        acc += np.abs(np.fft.rfft(w * win, n=nfft)) ** 2 / np.sum(win**2) * dt
        n += 1
    return f, (acc / n if n else np.full(len(f), math.nan))


def spectral_peak(f: np.ndarray, p: np.ndarray, band: tuple[float, float] = SPECTRUM_BAND) -> float:
    """Frequency [Hz] of the largest value of ``p`` within ``band``."""
    m = (f >= band[0]) & (f <= band[1])
    if not m.any() or not np.all(np.isfinite(p[m])) or not p[m].any():
        return math.nan
    return float(f[m][np.argmax(p[m])])


def log_spectral_distance(
    f: np.ndarray, a: np.ndarray, b: np.ndarray, bands: int = 20, band: tuple[float, float] = SPECTRUM_BAND
) -> float:
    """RMS of ``log10(a / b)`` over ``bands`` log-spaced frequency bands within ``band``."""
    edges = np.geomspace(band[0], min(band[1], f[-1]), bands + 1)
    out = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        m = (f >= lo) & (f < hi)
        if m.any():
            out.append(np.log10((a[m].mean() + 1e-12) / (b[m].mean() + 1e-12)))
    return float(np.sqrt(np.mean(np.square(out)))) if out else math.nan


def outcomes(demos: Demonstrations) -> dict[str, float]:
    """reach-and-stop, stop and collision rates and the mean contact steps over the episodes of ``demos``."""
    vel = np.stack([e.velocity[-1] for e in demos.episodes()])
    joy = np.stack([e.joystick[-1] for e in demos.episodes()])
    rest = (np.abs(vel[:, 0]) < REST_V) & (np.abs(vel[:, 1]) < REST_W) & np.all(np.abs(joy) < 1e-9, axis=1)
    contact = np.array([float(m.get("contact_steps", 0)) for m in demos.meta])
    return {
        "reach_and_stop": float(np.mean(demos.end_reason == "goal")),
        "stop": float(np.mean(rest | (demos.end_reason == "goal"))),
        "collision": float(np.mean(contact > 0)),
        "contact_steps": float(np.mean(contact)),
        "episodes": int(len(demos)),
    }


class Reference:
    """What the figures compare against, from synthetic recordings (see the module docstring).

    Args:
        synthetic: recordings of every person, with ``train`` and ``test`` (held-out scene) episodes.
        length: window length [frames].
        stride: window stride.
        seed: the classifiers' seed.
        among: the trained persons, for the classifier whose classes are them alone (none without it,
            or when fewer than two of them, or all the persons, have recordings).
    """

    def __init__(
        self, synthetic: Demonstrations, *, length: int = 64, stride: int = 2, seed: int = 0,
        among: Sequence[str] | None = None,
    ) -> None:
        from style_models.separability import MLP

        self.demos = synthetic
        self.length = int(length)
        self.stride = int(stride)
        labels = synthetic.labels
        self.persons: list[str] = []
        for lab in labels:
            m = synthetic.label == lab
            if np.any(m & (synthetic.split == "train")) and np.any(m & (synthetic.split == "test")):
                self.persons.append(lab)
        if len(self.persons) < 2:
            raise DataError(
                f"the synthetic recordings hold {len(self.persons)} person(s) with both train and "
                f"held-out episodes ({', '.join(self.persons) or 'none'}); the figures need two or more"
            )
        tr = _windows(synthetic, length, stride, "train", self.persons)
        te = _windows(synthetic, length, stride, "test", self.persons)
        if len(tr) == 0 or len(te) == 0:
            raise DataError(
                f"no windows of {length} frames in the synthetic {'train' if not len(tr) else 'test'} "
                "episodes (shorter than the window?)"
            )
        self.classifiers: dict[str, Any] = {}
        self.ceiling: dict[str, Any] = {}
        self.among = [p for p in self.persons if among is not None and p in among]
        if not 2 <= len(self.among) < len(self.persons):
            self.among = []
        self.among_classifiers: dict[str, Any] = {}
        feats = {kind: _features(tr, kind) for kind in ("trajectory", "command")}
        keep, y_among = self.among_labels(tr.y)
        for kind, x in feats.items():
            self.classifiers[kind] = MLP(seed=seed).fit(x, tr.y, len(self.persons))
            if self.among:
                self.among_classifiers[kind] = MLP(seed=seed).fit(x[keep], y_among, len(self.among))
        # distance matrix: standardisation and within-person covariance from the train episodes,
        # each person's held-out episodes as its centroid
        xtr = feats["trajectory"]
        sd = xtr.std(0)
        self.keep = sd > 1e-6  # features constant over every synthetic window say nothing about persons
        self.mu, self.sd = xtr.mean(0), sd + 1e-9
        eps, means = self._episode_means(tr, xtr)
        lab = synthetic.label[eps]
        cents = {p: means[lab == p].mean(0) for p in self.persons}
        resid = np.concatenate([means[lab == p] - cents[p] for p in self.persons])
        cov = resid.T @ resid / max(1, len(resid) - len(self.persons))
        cov = 0.8 * cov + 0.2 * np.diag(np.maximum(np.diag(cov), VAR_FLOOR))
        self.inv = np.linalg.inv(cov)
        xte = _features(te, "trajectory")
        eps_te, means_te = self._episode_means(te, xte)
        lab_te = synthetic.label[eps_te]
        self.centroid_episodes = {p: means_te[lab_te == p] for p in self.persons}
        self.centroids = {p: e.mean(0) for p, e in self.centroid_episodes.items()}
        self.test_windows = {p: self.standardise(xte[te.y == i]) for i, p in enumerate(self.persons)}
        self.test_window_episode = {p: te.episode[te.y == i] for i, p in enumerate(self.persons)}
        self.spectra: dict[str, np.ndarray] = {}
        for p in self.persons:
            self.freq, self.spectra[p] = turn_rate_spectrum(
                synthetic.select((synthetic.label == p) & (synthetic.split == "test"))
            )

    def among_labels(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The windows of the trained persons among labels ``y`` (indices into ``persons``), and theirs.

        Returns a mask over ``y`` and the kept labels as indices into ``among``.
        """
        index = np.full(len(self.persons), -1)
        index[[self.persons.index(p) for p in self.among]] = np.arange(len(self.among))
        keep = index[y] >= 0
        return keep, index[y][keep]

    def standardise(self, x: np.ndarray) -> np.ndarray:
        """Window features standardised on the synthetic train windows (informative ones, clipped at +-10)."""
        return np.clip((x - self.mu) / self.sd, -Z_CLIP, Z_CLIP)[:, self.keep]

    def _episode_means(self, w: Any, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = self.standardise(x)
        eps = np.unique(w.episode)
        return eps, np.stack([z[w.episode == e].mean(0) for e in eps])

    def distances(self, summary: np.ndarray) -> dict[str, float]:
        """``d'`` of a mean episode summary to every person's held-out centroid."""
        return {
            p: float(np.sqrt(max(0.0, (summary - c) @ self.inv @ (summary - c))))
            for p, c in self.centroids.items()
        }


def _two_sample(
    a: np.ndarray, a_ep: np.ndarray, b: np.ndarray, b_ep: np.ndarray, length: int, stride: int
) -> float:
    """Balanced held-out accuracy of a linear classifier telling windows ``a`` from ``b`` (see module doc).

    Two folds, each scored by a classifier trained on the other, averaged:
    alternate episodes when a sample has two or more; a single episode is
    cut in two halves with the windows sharing frames across the cut left out.
    """
    by_episode = min(len(np.unique(a_ep)), len(np.unique(b_ep))) >= 2

    def folds(ep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = np.unique(ep)
        if by_episode:
            return np.isin(ep, u[0::2]), np.isin(ep, u[1::2])
        # every episode cut in halves (both samples alike, so both folds hold the same phases of a drive)
        gap = int(math.ceil(length / stride))  # windows this far apart share no frame
        first, second = np.zeros(len(ep), bool), np.zeros(len(ep), bool)
        for e in u:
            idx = np.flatnonzero(ep == e)
            cut = len(idx) // 2
            first[idx[: max(0, cut - gap // 2)]] = True
            second[idx[cut + (gap - gap // 2) :]] = True
        return first, second

    if len(a) < 4 or len(b) < 4:
        return math.nan
    fa, fb = folds(a_ep), folds(b_ep)
    accs = []
    for tr, te in ((0, 1), (1, 0)):
        atr, ate, btr, bte = fa[tr], fa[te], fb[tr], fb[te]
        if not (atr.any() and ate.any() and btr.any() and bte.any()):
            continue
        ma, mb = a[atr].mean(0), b[btr].mean(0)
        r = np.concatenate([a[atr] - ma, b[btr] - mb])
        cov = r.T @ r / max(1, len(r) - 2)
        cov = (1 - LDA_SHRINK) * cov + LDA_SHRINK * np.eye(len(cov)) * max(float(np.mean(np.diag(cov))), 1e-3)
        w = np.linalg.solve(cov, mb - ma)
        mid = 0.5 * (ma + mb)
        sa, sb = (a[ate] - mid) @ w, (b[bte] - mid) @ w  # > 0: b
        accs.append(0.5 * (float(np.mean(sa <= 0)) + float(np.mean(sb > 0))))
    return float(np.mean(accs)) if accs else math.nan


def _recall(pred: np.ndarray, classes: list[str], i_want: int) -> dict[str, Any]:
    """Recall of class ``i_want`` (-1: none), the confusion row and the majority of predictions ``pred``."""
    counts = np.bincount(pred, minlength=len(classes)) if len(pred) else np.zeros(len(classes), int)
    return {
        "recall": float(counts[i_want] / counts.sum()) if counts.sum() and i_want >= 0 else math.nan,
        "confusion": {p: int(c) for p, c in zip(classes, counts, strict=True)},
        "majority": classes[int(np.argmax(counts))] if counts.sum() else None,
    }


def row_figures(ref: Reference, gen: Demonstrations, rows: Mapping[str, str]) -> dict[str, dict[str, Any]]:
    """Every figure for each row of ``gen`` (label = row name); ``rows``: row -> the person it imitates."""
    persons = ref.persons
    out: dict[str, dict[str, Any]] = {}
    w = _windows(gen, ref.length, ref.stride)
    feats = {k: _features(w, k) for k in ("trajectory", "command")}
    preds = {k: (ref.classifiers[k].predict(feats[k]) if len(w) else np.zeros(0, int)) for k in feats}
    among = {
        k: (c.predict(feats[k]) if len(w) else np.zeros(0, int)) for k, c in ref.among_classifiers.items()
    }
    wlab = gen.label[w.episode] if len(w) else np.zeros(0, str)
    for row, want in rows.items():
        m_ep = gen.label == row
        if not m_ep.any():
            continue
        sub = gen.select(m_ep)
        r: dict[str, Any] = {"imitates": want, "episodes": int(m_ep.sum())}
        m = wlab == row
        r["windows"] = int(m.sum())
        i_want = persons.index(want) if want in persons else -1
        for kind in ("trajectory", "command"):
            r[f"classifier_{kind}"] = _recall(preds[kind][m], persons, i_want)
            if kind in among:
                r[f"classifier_{kind}_trained"] = _recall(
                    among[kind][m], ref.among, ref.among.index(want) if want in ref.among else -1
                )
        if m.any():
            z = ref.standardise(feats["trajectory"][m])
            eps = w.episode[m]
            episodes = np.stack([z[eps == e].mean(0) for e in np.unique(eps)])
            d = ref.distances(episodes.mean(0))
            others = [v for p, v in d.items() if p != want]
            own = d.get(want, math.nan)
            share = nearest_shares(episodes, ref.centroid_episodes, ref.inv, seed=row_seed(row))
            r["distance"] = {
                "to": d,
                "nearest": min(d, key=d.get),
                "own": own,
                "dominant": bool(want in d and own < min(others)) if others else None,
                "margin": float(min(others) / own) if want in d and others and own > 0 else math.nan,
                "nearest_share": share,
                "own_share": share.get(want, math.nan),
            }
            r["two_sample"] = (
                _two_sample(
                    z, eps, ref.test_windows[want], ref.test_window_episode[want], ref.length, ref.stride
                )
                if want in ref.test_windows
                else math.nan
            )
        else:
            r["distance"] = {"to": {}, "nearest": None, "own": math.nan, "dominant": None, "margin": math.nan,
                             "nearest_share": {}, "own_share": math.nan}
            r["two_sample"] = math.nan
        f, p = turn_rate_spectrum(sub)
        r["spectrum"] = {
            "peak_hz": spectral_peak(f, p),
            "imitated_peak_hz": spectral_peak(ref.freq, ref.spectra[want])
            if want in ref.spectra
            else math.nan,
            "tremor_band_peak_hz": spectral_peak(f, p, TREMOR_BAND),
            "imitated_tremor_band_peak_hz": (
                spectral_peak(ref.freq, ref.spectra[want], TREMOR_BAND) if want in ref.spectra else math.nan
            ),
            "log_distance": (
                log_spectral_distance(f, p, ref.spectra[want]) if want in ref.spectra else math.nan
            ),
        }
        r["outcomes"] = outcomes(sub)
        out[row] = r
    return out


def ceiling_figures(ref: Reference) -> dict[str, Any]:
    """The classifier's recall and confusion on the synthetic held-out windows themselves."""
    te = _windows(ref.demos, ref.length, ref.stride, "test", ref.persons)
    out: dict[str, Any] = {}
    keep, y_among = ref.among_labels(te.y)
    for kind in ("trajectory", "command"):
        x = _features(te, kind)
        pred = ref.classifiers[kind].predict(x)
        cm = np.zeros((len(ref.persons), len(ref.persons)), int)
        np.add.at(cm, (te.y, pred), 1)
        out[kind] = {
            "recall": {p: float(cm[i, i] / max(1, cm[i].sum())) for i, p in enumerate(ref.persons)},
            "confusion": cm.tolist(),
        }
        if kind in ref.among_classifiers:
            pa = ref.among_classifiers[kind].predict(x[keep])
            out[f"{kind}_trained"] = {
                "recall": {p: float(np.mean(pa[y_among == i] == i)) if np.any(y_among == i) else math.nan
                           for i, p in enumerate(ref.among)},
                "classes": list(ref.among),
            }
    out["outcomes"] = {
        p: outcomes(ref.demos.select((ref.demos.label == p) & (ref.demos.split == "test")))
        for p in ref.persons
    }
    out["spectral_peak_hz"] = {p: spectral_peak(ref.freq, s) for p, s in ref.spectra.items()}
    return out


#: Scalar figures of a row, as (name, path in the row's dict, better when) for the table and the spread.
SCALARS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("recall_trajectory", ("classifier_trajectory", "recall"), "higher"),
    ("recall_command", ("classifier_command", "recall"), "higher"),
    ("recall_trajectory_trained", ("classifier_trajectory_trained", "recall"), "higher"),
    ("recall_command_trained", ("classifier_command_trained", "recall"), "higher"),
    ("d_own", ("distance", "own"), "lower"),
    ("dominance_margin", ("distance", "margin"), "higher"),
    ("own_nearest_share", ("distance", "own_share"), "higher"),
    ("two_sample_acc", ("two_sample",), "closer to 0.5"),
    ("peak_hz", ("spectrum", "peak_hz"), "closer to the imitated person's"),
    ("tremor_band_peak_hz", ("spectrum", "tremor_band_peak_hz"), "closer to the imitated person's"),
    ("log_spectral_distance", ("spectrum", "log_distance"), "lower"),
    ("reach_and_stop", ("outcomes", "reach_and_stop"), "higher"),
    ("stop", ("outcomes", "stop"), "higher"),
    ("collision", ("outcomes", "collision"), "lower"),
)


def scalar(row: Mapping[str, Any], path: tuple[str, ...]) -> float:
    """A scalar figure of a row (NaN when absent)."""
    v: Any = row
    for k in path:
        if not isinstance(v, Mapping) or k not in v:
            return math.nan
        v = v[k]
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan
