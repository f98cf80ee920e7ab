"""The model card's figures: teacher-forced ones, and in the pybullet loop on held-out scenes.

Teacher-forced (on the held-out scenes' windows): the style encoder's
recovery of each person, the driver's one-step error against holding the
previous deflection, and the style-swap effect (how much worse the
driver's likelihood of a person's commands gets under another person's code).

In the loop (``in_loop_figures``): every LORD user (each trained person;
each unseen person from K demonstrations, by the default ``adapt`` (the
optimised code and its own head), by the code alone and by the style
encoder; optionally the paper's form) drives every held-out scene with the
same recorder as the demonstrations (``style_models.recording``), for
``eval_seeds`` seeds. Its windows are then compared with the synthetic
persons' own recordings of the same scenes:

(a) a window classifier (``style_models.separability``) trained on the
    synthetic train scenes, scored on the synthetic held-out recordings (the
    ceiling) and on the LORD users' windows, per person;
(b) the distance of each LORD user's per-episode feature mean to each
    synthetic person's, in pooled within-person standard deviations (the
    ``d'`` of ``separability.person_spread``), with the nearest of each row
    and how sure that is (``nearest_share``: the share of bootstrap
    resamples of both sides' episodes in which each person is nearest,
    ``separability.nearest_shares``; ``own_share`` the imitated person's);
(c) the turn-rate spectral peak of the sinusoid person, LORD against synthetic;
(d) reach-and-stop: the share of episodes that come to rest at the goal;
(f) few-shot: the rows of (a) and (b) for unseen persons.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from style_models.demos import Demonstrations
from style_models.lord import features as F
from style_models.lord import head
from style_models.lord.user import FEW_SHOT_TARGET

SINUSOID_PERSON = "weaver"


def teacher_forced(model: Any, card: dict[str, Any], demos: Demonstrations, split: str = "test") -> dict[str, Any]:
    """Style-encoder recovery, one-step error and style-swap effect on ``split`` windows."""
    import torch

    cfg = model.cfg
    persons = card["persons"]
    have = [p for p in persons if np.any((demos.label == p) & (demos.split == split))]
    if not have:
        return {}
    out: dict[str, Any] = {"split": split}
    # windows wholly inside an episode (padded ones at rest look alike for everyone)
    w = demos.windows(cfg.window, cfg.stride, form="canonical", pad=0, split=split, labels=persons)
    with torch.no_grad():
        codes = model.styles.detach()
        enc = []
        for a in range(0, len(w), 2048):
            idx = np.arange(a, min(a + 2048, len(w)))
            wn = model.norm_window(torch.from_numpy(F.style_windows(w, idx)))
            enc.append(model.encode_style(model.masked(wn)))
        s = torch.cat(enc) if enc else torch.zeros(0, codes.shape[1])
        pred = torch.cdist(s, codes).argmin(1).numpy() if len(s) else np.zeros(0, int)
        eps = np.unique(w.episode)
        pooled = {int(e): int(torch.cdist(s[torch.from_numpy(w.episode == e)].mean(0, keepdim=True), codes).argmin())
                  for e in eps}
    ep_y = {int(e): int(w.y[w.episode == e][0]) for e in eps}
    out["style_encoder_recovery"] = {p: float(np.mean(pred[w.y == i] == i)) for i, p in enumerate(persons)
                                     if np.any(w.y == i)}
    out["style_encoder_recovery_pooled"] = {
        p: float(np.mean([pooled[e] == i for e in pooled if ep_y[e] == i])) for i, p in enumerate(persons)
        if any(ep_y[e] == i for e in pooled)}
    dw = demos.windows(cfg.history + 1, 1, form="paper", pad=cfg.history, split=split, labels=persons)
    x, prev, target = F.driver_samples(dw, clearance=cfg.clearance, optional=cfg.clearance_optional)
    xs = model.norm_driver(torch.from_numpy(x))
    tt, pt = torch.from_numpy(target).double(), torch.from_numpy(prev).double()
    one, swap = {}, {}
    with torch.no_grad():
        for i, p in enumerate(persons):
            m = dw.y == i
            if not m.any():
                continue
            xi, ti, pi = xs[m], tt[m], pt[m]

            def nll(code: torch.Tensor, xi: torch.Tensor = xi, ti: torch.Tensor = ti,
                    pi: torch.Tensor = pi) -> tuple[float, np.ndarray]:
                out = model.drive(xi, code.expand(len(xi), -1)).double()
                v = head.nll(out, ti, pi, cfg.components, cfg.sigma_min).mean()
                return float(v), head.mean(out.numpy(), pi.numpy(), cfg.components, cfg.sigma_min)

            own, mean = nll(codes[i : i + 1])
            err = np.abs(mean - target[m]).mean(0)
            hold = np.abs(prev[m] - target[m]).mean(0)
            one[p] = {"nll": own, "mae_jx": float(err[0]), "mae_jy": float(err[1]),
                      "hold_mae_jx": float(hold[0]), "hold_mae_jy": float(hold[1])}
            others = [nll(codes[j : j + 1])[0] for j in range(len(persons)) if j != i]
            swap[p] = {"nll_own": own, "nll_swapped_mean": float(np.mean(others)),
                       "swapped_worse_share": float(np.mean([o > own for o in others]))}
    out["one_step"] = one
    out["style_swap"] = swap
    return out


# --------------------------------------------------------------------------- in the loop


def scenes_of(demos: Demonstrations, split: str = "test") -> list[Any]:
    """The dataset's scenes of ``split`` (``train`` or ``test``), from its manifest."""
    from style_models.recording import ROOT, Scene

    out = []
    for d in demos.info.get("scenes_detail", []):
        if d.get("split") != split:
            continue
        d = dict(d)
        p = Path(d["scenario"])
        d["scenario"] = str(p if p.is_absolute() else ROOT / p)
        d["start"], d["goal"] = tuple(d["start"]), tuple(d["goal"])
        out.append(Scene(**d))
    return out


def test_scenes(demos: Demonstrations) -> list[Any]:
    """The dataset's held-out scenes, from its manifest."""
    return scenes_of(demos, "test")


def record_users(users: list[tuple[str, dict[str, Any], str]], scenes: list[Any], seeds: int,
                 stream: IO[str] | None = None) -> Demonstrations | None:
    """Record each ``(spec, params, label)`` on every scene for ``seeds`` seeds, labelled ``label``."""
    from style_models.recording import generate

    eps = []
    for seed in range(seeds):
        for spec, params, label in users:
            d = generate([(spec, params)], scenes, seed=1000 + seed)
            for e in d.episodes():
                e.label = label
                eps.append(e)
            if stream is not None:
                ends = [e.end_reason for e in d.episodes()]
                stream.write(f"  in-loop {label} seed {seed}: {ends}\n")
                stream.flush()
    if not eps:
        return None
    return Demonstrations.from_episodes(eps, dt=eps[0].t[1] - eps[0].t[0])


def _episode_means(w: Any, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    eps = np.unique(w.episode)
    return eps, np.stack([x[w.episode == e].mean(0) for e in eps])


def turn_rate_peak(demos: Demonstrations, band: tuple[float, float] = (0.05, 1.0), nfft: int = 1024) -> float:
    """Frequency [Hz] of the largest mean periodogram value of the turn rate within ``band``."""
    dt = demos.dt
    acc = np.zeros(nfft // 2 + 1)
    for e in demos.episodes():
        w = np.diff(e.pose[:, 2]) / dt
        if len(w) < 32:
            continue
        w = w[:nfft] - np.polyval(np.polyfit(np.arange(len(w[:nfft])), w[:nfft], 1), np.arange(len(w[:nfft])))
        acc += np.abs(np.fft.rfft(w * np.hanning(len(w)), n=nfft)) ** 2 / len(w)
    f = np.fft.rfftfreq(nfft, dt)
    m = (f >= band[0]) & (f <= band[1])
    return float(f[m][np.argmax(acc[m])]) if acc.any() else math.nan


def compare(synthetic: Demonstrations, lord: Demonstrations, length: int = 64,
            labels: Sequence[str] | None = None, trained: Sequence[str] | None = None) -> dict[str, Any]:
    """Figures (a)-(d) of the module docstring for the LORD users' recordings in ``lord``.

    ``labels``: the synthetic persons compared against (default: every label
    of ``synthetic``). The distance rows reach the others too (``to_others``,
    ``nearest_any``), with the same covariance. ``trained``: the trained
    persons; (a) again with a classifier whose classes are them alone
    (``classifier_trained``, ``classifier_trained_ceiling``), for the users
    that imitate one of them.
    """
    from style_models.separability import Softmax, nearest_shares, row_seed, window_features

    others = [x for x in synthetic.labels if labels is not None and x not in labels]
    labels = list(labels) if labels is not None else synthetic.labels
    tr = synthetic.windows(length, 2, form="paper", pad=0, split="train", labels=labels)
    te = synthetic.windows(length, 2, form="paper", pad=0, split="test", labels=labels)
    xtr = window_features(tr, np.arange(len(tr)), "trajectory")
    xte = window_features(te, np.arange(len(te)), "trajectory")
    lw = lord.windows(length, 2, form="paper", pad=0)
    lx = window_features(lw, np.arange(len(lw)), "trajectory") if len(lw) else np.zeros((0, xtr.shape[1]))
    users = lord.labels
    target = {u: u.split(":", 1)[1].split("@")[0] if ":" in u else u for u in users}
    wuser = lord.label[lw.episode] if len(lw) else np.zeros(0, str)

    def classify(classes: list[str]) -> tuple[dict[str, float], dict[str, Any]]:
        """A classifier whose classes are ``classes`` (of ``labels``): its ceiling and each user's row."""
        idx = np.array([labels.index(c) for c in classes])
        ktr, kte = np.isin(tr.y, idx), np.isin(te.y, idx)
        relabel = np.full(len(labels), -1)
        relabel[idx] = np.arange(len(classes))
        clf = Softmax().fit(xtr[ktr], relabel[tr.y[ktr]], len(classes))
        pte, yte = clf.predict(xte[kte]), relabel[te.y[kte]]
        ceil = {c: float(np.mean(pte[yte == i] == i)) if np.any(yte == i) else math.nan
                for i, c in enumerate(classes)}
        lpred = clf.predict(lx) if len(lx) else np.zeros(0, int)
        rows = {}
        for u in users:
            m, want = wuser == u, target[u]
            hist = np.bincount(lpred[m], minlength=len(classes))
            rows[u] = {
                "imitates": want,
                "recall": float(hist[classes.index(want)] / hist.sum()) if m.any() and want in classes
                else math.nan,
                "predicted": classes[int(np.argmax(hist))] if m.any() else None,
                "windows": int(m.sum()),
            }
        return ceil, rows

    ceiling, classifier = classify(labels)
    among = [x for x in labels if trained is not None and x in trained]
    classifier_trained: dict[str, Any] = {}
    ceiling_trained: dict[str, float] = {}
    if 2 <= len(among) < len(labels):
        ceiling_trained, rows = classify(among)
        classifier_trained = {u: r for u, r in rows.items() if r["imitates"] in among and r["windows"]}
    # (b) distances in pooled within-person SDs, features standardised on the synthetic train windows
    mu, sd = xtr.mean(0), xtr.std(0) + 1e-9
    seps, smeans = _episode_means(te, (xte - mu) / sd)
    slab = synthetic.label[seps]
    held = {lab: smeans[slab == lab] for lab in labels if np.any(slab == lab)}  # each person's episodes
    cents = {lab: e.mean(0) for lab, e in held.items()}
    resid = np.concatenate([e - cents[lab] for lab, e in held.items()])
    cov = resid.T @ resid / max(1, len(resid) - len(cents))
    cov = 0.8 * cov + 0.2 * np.diag(np.diag(cov)) + 1e-6 * np.eye(len(cov))
    inv = np.linalg.inv(cov)
    ocents = {}
    if others:
        ow = synthetic.windows(length, 2, form="paper", pad=0, split="test", labels=others)
        oeps, omeans = _episode_means(ow, (window_features(ow, np.arange(len(ow)), "trajectory") - mu) / sd)
        olab = synthetic.label[oeps]
        ocents = {lab: omeans[olab == lab].mean(0) for lab in others if np.any(olab == lab)}
    distance: dict[str, Any] = {}
    if len(lx):
        leps, lmeans = _episode_means(lw, (lx - mu) / sd)
        llab = lord.label[leps]
        for u in users:
            if not np.any(llab == u):
                continue
            c = lmeans[llab == u].mean(0)
            row = {lab: float(np.sqrt((c - cents[lab]) @ inv @ (c - cents[lab]))) for lab in cents}
            share = nearest_shares(lmeans[llab == u], held, inv, seed=row_seed(u))
            distance[u] = {"to": row, "nearest": min(row, key=row.get), "imitates": target[u],
                           "nearest_share": share, "own_share": share.get(target[u], math.nan)}
            if ocents:
                orow = {lab: float(np.sqrt((c - o) @ inv @ (c - o))) for lab, o in ocents.items()}
                both = {**row, **orow}
                distance[u].update(to_others=orow, nearest_any=min(both, key=both.get))
    # (c) spectral peak of the sinusoid person, (d) reach-and-stop
    spectral = {}
    sin_users = [u for u in users if target[u] == SINUSOID_PERSON]
    if SINUSOID_PERSON in labels:
        spectral["synthetic_hz"] = turn_rate_peak(synthetic.select((synthetic.label == SINUSOID_PERSON)
                                                                   & (synthetic.split == "test")))
        for u in sin_users:
            spectral[u + "_hz"] = turn_rate_peak(lord.select(lord.label == u))
    reach = {u: float(np.mean(lord.end_reason[lord.label == u] == "goal")) for u in users}
    reach_syn = {lab: float(np.mean(synthetic.end_reason[(synthetic.label == lab) & (synthetic.split == "test")]
                                    == "goal")) for lab in labels}
    # target (d) is about obstacle-free scenes
    free = np.isin(lord.scene, obstacle_free_scenes(synthetic))
    reach_free = {u: {"episodes": int(np.sum(free & (lord.label == u))),
                      "rate": float(np.mean(lord.end_reason[free & (lord.label == u)] == "goal"))
                      if np.any(free & (lord.label == u)) else math.nan} for u in users}
    return {"classifier_ceiling": ceiling, "classifier": classifier, "distance": distance,
            "classifier_trained": classifier_trained, "classifier_trained_ceiling": ceiling_trained,
            "spectral_peak": spectral, "reach_and_stop": reach, "reach_and_stop_synthetic": reach_syn,
            "reach_and_stop_obstacle_free": reach_free, "window": length}


def obstacle_free_scenes(demos: Demonstrations) -> list[str]:
    """Ids of the scenes whose scenario has no obstacle (walls, boxes, cylinders, doorways, movers).

    A scene whose scenario file does not load here does not count as free.
    """
    from harness.errors import HarnessError
    from harness.scenario import load_scenario

    out, seen = [], {}
    for sc in scenes_of(demos, "train") + scenes_of(demos, "test"):
        if sc.scenario not in seen:
            try:
                m = load_scenario(sc.scenario, check=False).map
            except (HarnessError, OSError):  # a dataset recorded elsewhere: the scene does not count as free
                seen[sc.scenario] = False
            else:
                seen[sc.scenario] = not any(getattr(m, k) for k in ("walls", "boxes", "cylinders", "doorways",
                                                                       "moving"))
        if seen[sc.scenario]:
            out.append(sc.id)
    return out


def evaluate_model(model: Any, card: dict[str, Any], demos: Demonstrations, out: Path, *,
                   content: Any = None, data: Any = None, stream: IO[str] | None = sys.stderr) -> dict[str, Any]:
    """Every figure of the model card (in-loop ones when ``eval_seeds > 0``)."""
    cfg = model.cfg
    ev: dict[str, Any] = {}
    if content is not None:
        ev["content_code_std"] = float(content.std(0).mean())
        ev["content_noise"] = cfg.content_noise
    ev["teacher_forced"] = teacher_forced(model, card, demos)
    tf = teacher_forced(model, card, demos, "train")
    ev["teacher_forced_train"] = {k: tf.get(k) for k in ("style_encoder_recovery", "style_encoder_recovery_pooled")}
    if cfg.eval_seeds <= 0:
        return ev
    scenes = test_scenes(demos)[: cfg.eval_scenes]
    if not scenes:
        ev["in_loop"] = "no held-out scenes in the dataset's manifest"
        return ev
    mparams = {"model": str(out)}
    driven = [p for p in card["persons"] if p not in cfg.population]
    users: list[tuple[str, dict[str, Any], str]] = [(f"lord:{p}", mparams, f"lord:{p}") for p in driven]
    for p in cfg.eval_few_shot:
        sub = demos.select((demos.label == p) & (demos.split == "train"))
        d = out / "few_shot" / p
        sub.select(np.arange(len(sub)) < cfg.eval_k).save(d)
        # under a fixed name: a user's name is mixed into its episode seeds, and d lies in the model's
        # directory (named by it, the figures would depend on where the model lies)
        few = {**mparams, "demos": str(d), "k": cfg.eval_k}
        if not cfg.hand_rows:  # a path and a hand has no single head to refit
            users.append((FEW_SHOT_TARGET, {**few, "method": "adapt"}, f"fewshot-adapt:{p}"))
        users.append((FEW_SHOT_TARGET, {**few, "method": "optimise"}, f"fewshot-opt:{p}"))
        users.append((FEW_SHOT_TARGET, {**few, "method": "encoder"}, f"fewshot-enc:{p}"))
    if stream is not None:
        stream.write(f"in-loop evaluation: {len(users)} users x {len(scenes)} held-out scenes x "
                     f"{cfg.eval_seeds} seeds\n")
    lord = record_users(users, scenes, cfg.eval_seeds, stream)
    if lord is not None:
        lord.save(out / "in_loop")
        # the population is training data: every other person of the dataset is compared with
        ev["in_loop"] = compare(demos, lord, labels=[x for x in demos.labels if x not in cfg.population],
                                trained=driven)
        ev["in_loop"]["scenes"] = [s.id for s in scenes]
        ev["in_loop"]["seeds"] = cfg.eval_seeds
    return ev


def _free(il: dict[str, Any], user: str) -> str:
    f = il.get("reach_and_stop_obstacle_free", {}).get(user)
    return f"{f['rate']:.2f} of {f['episodes']}" if f and f["episodes"] else "-"


def format_figures(card: dict[str, Any]) -> str:
    """The model card's figures as Markdown (for docs/style-model.md)."""
    ev = card.get("evaluation", {})
    jobs = int(card.get("training_jobs", 1))
    how = (f"with {jobs} jobs (the closed-loop round in {jobs} processes, Stage 2 beside the driver)" if jobs > 1
           else "on one core")
    lines = [f"Training: {card['training_time_s']:.0f} s {how} "
             f"({card['dataset']['train_windows']} windows, {card['dataset']['driver_samples']} driver samples); "
             f"per epoch: " + ", ".join(f"{k} {v:.1f} s" for k, v in card["seconds_per_epoch"].items()) + "."]
    if "content_code_std" in ev:
        lines.append(f"Content codes' std {ev['content_code_std']:.2f} against noise sigma {ev['content_noise']}.")
    tf = ev.get("teacher_forced", {})
    if tf:
        lines += ["", "| person | style encoder (window / episode) | one-step MAE jx, jy | hold-previous MAE | "
                  "NLL own code | NLL swapped (mean) |", "|---|---|---|---|---|---|"]
        for p, o in tf["one_step"].items():
            sw = tf["style_swap"][p]
            lines.append(f"| {p} | {tf['style_encoder_recovery'].get(p, math.nan):.2f} / "
                         f"{tf['style_encoder_recovery_pooled'].get(p, math.nan):.2f} | {o['mae_jx']:.3f}, "
                         f"{o['mae_jy']:.3f} | {o['hold_mae_jx']:.3f}, {o['hold_mae_jy']:.3f} | {sw['nll_own']:.2f} | "
                         f"{sw['nll_swapped_mean']:.2f} |")
    il = ev.get("in_loop")
    if isinstance(il, dict):
        anyc = any("nearest_any" in d for d in il["distance"].values())
        shares = any("own_share" in d for d in il["distance"].values())  # cards since session 18
        ct, cct = il.get("classifier_trained") or {}, il.get("classifier_trained_ceiling") or {}
        lines += ["", f"In the loop: {len(il['scenes'])} held-out scenes x {il['seeds']} seeds.", "",
                  "| LORD user | imitates | classifier recall (ceiling) | classifier majority | nearest synthetic "
                  "(d') | own (d') |" + (" own nearest, share of resamples |" if shares else "")
                  + " reach-and-stop (synthetic) | reach-and-stop, obstacle-free scenes |"
                  + (" nearest, population included (d') |" if anyc else "")
                  + (" recall among the trained persons (ceiling) |" if ct else ""),
                  "|---|---|---|---|---|---|---|---|" + ("---|" if shares else "") + ("---|" if anyc else "")
                  + ("---|" if ct else "")]
        for u, c in il["classifier"].items():
            d = il["distance"].get(u, {})
            want = c["imitates"]
            near = d.get("nearest")
            ceil = il["classifier_ceiling"].get(want, math.nan)
            line = (f"| {u} | {want} | {c['recall']:.2f} ({ceil:.2f}) | "
                    f"{c['predicted']} | {near} ({d.get('to', {}).get(near, math.nan):.1f}) | "
                    f"{d.get('to', {}).get(want, math.nan):.1f} |"
                    + (f" {100 * d.get('own_share', math.nan):.0f}% |" if shares else "")
                    + f" {il['reach_and_stop'][u]:.2f} "
                    f"({il['reach_and_stop_synthetic'].get(want, math.nan):.2f}) | {_free(il, u)} |")
            if anyc:
                na = d.get("nearest_any")
                both = {**d.get("to", {}), **d.get("to_others", {})}
                line += f" {na} ({both.get(na, math.nan):.1f}) |"
            if ct:
                line += (f" {ct[u]['recall']:.2f} ({cct.get(want, math.nan):.2f}) |" if u in ct else " - |")
            lines.append(line)
        sp = il.get("spectral_peak", {})
        if sp:
            lines += ["", "Sinusoid person's turn-rate spectral peak: " + ", ".join(
                f"{k.removesuffix('_hz')} {v:.3f} Hz" for k, v in sp.items()) + " (Eq. 4: 0.159 Hz)."]
        labels = list(next(iter(il["distance"].values()))["to"]) if il["distance"] else []
        if labels:
            lines += ["", "Distance matrix (d', pooled within-person SDs), LORD user x synthetic person:", "",
                      "| | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|"]
            for u, d in il["distance"].items():
                lines.append(f"| {u} | " + " | ".join(
                    (f"**{d['to'][lab]:.1f}**" if lab == d["nearest"] else f"{d['to'][lab]:.1f}") for lab in labels)
                    + " |")
    return "\n".join(lines)
