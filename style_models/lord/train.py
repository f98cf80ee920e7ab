"""Training: Stage 1 (latent optimisation, Eq. 1), Stage 2 (Eq. 2-3), the driver, closed-loop rounds.

    from style_models.lord.train import train
    card = train("data/persons", "models/lord", LordConfig())

Every random draw comes from one ``torch.Generator`` seeded from the
configuration, and its state is saved with the model after each epoch in
``OUT/train_state.pt`` (tensors only) and ``OUT/train_state.json``: an
interrupted run started again with the same command resumes from its last
finished epoch and ends with the same numbers as an uninterrupted one. The
state files are removed when training ends.

With ``dagger_rounds > 0`` the driver then goes through closed-loop rounds
(``style_models.lord.dagger``): each round the LORD users drive the
training scenes in pybullet, their synthetic demonstrators are asked what
they would have done at every state reached, and the driver trains
``dagger_epochs`` more epochs on the demonstrations plus the answers near
the goal. The answers are kept in ``OUT/dagger_data.npz`` until training
ends, so a resumed run does not drive again.

With ``jobs`` > 1 Stage 2 runs in a thread beside the driver's epochs
(``Beside``): the two share nothing they change (Stage 2 trains the
generator and the encoders against the Stage-1 codes, kept aside; the
driver trains itself and the codes), so the model is the same, bit for
bit, as one trained stage after stage, and the training ~100 s shorter
on two cores. An interruption during that time runs Stage 2 again from
the start when resumed.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np
from pydantic import ValidationError

from harness.errors import ConfigError, DataError
from style_models.demos import Demonstrations
from style_models.lord.checkpoint import save_card, save_model, write_json
from style_models.lord.config import LordConfig
from style_models.lord.features import (
    CLEARANCE,
    GOAL_DISTANCE_COL,
    JOY_COLS,
    POSE_COLS,
    ROW,
    SEEN_COL,
    SPEED_COLS,
    driver_samples,
    no_clearance_error,
    style_windows,
)
from style_models.lord.head import nll as head_nll
from style_models.lord.user import speed_floors

STATE_PT = "train_state.pt"
STATE_JSON = "train_state.json"
STAGES = ("stage1", "stage2", "driver", "dagger", "recode")
DAGGER_NPZ = "dagger_data.npz"
#: Where a closed-loop round saves the driver for the LORD users to load (removed after the round).
DAGGER_MODEL = "dagger_model"


class Data:
    """The tensors training needs, built once from a dataset.

    Attributes:
        persons: training labels, in code order.
        windows: (n, X, 26) style-space windows (raw); ``wy`` (n,) person index.
        x: (m, width) driver inputs (raw); ``prev``, ``target`` (m, 2) the deflections of the step
            before and of the step; ``xy`` (m,) person.
    """

    def __init__(self, demos: Demonstrations, cfg: LordConfig, split: str | None = "train") -> None:
        import torch

        labels = demos.labels
        persons = (list(cfg.persons) if cfg.persons else
                   [x for x in labels if x not in cfg.population and x not in cfg.eval_few_shot])
        persons += [x for x in cfg.population if x not in persons]
        unknown = [p for p in persons if p not in labels]
        if unknown:
            raise DataError(f"persons {unknown} are not in the dataset (labels: {', '.join(labels)})")
        self.persons = persons
        if cfg.rest_pad > 0:
            demos = pad_rest(demos, cfg.rest_pad)
        w = demos.windows(cfg.window, cfg.stride, form="canonical", pad=cfg.window - 1, split=split,
                          labels=persons)
        if len(w) == 0:
            raise DataError(f"no {split} windows of {cfg.window} frames for persons {persons}")
        self.windows = torch.from_numpy(np.concatenate(
            [style_windows(w, np.arange(a, min(a + 2048, len(w)))) for a in range(0, len(w), 2048)]
        ))
        self.wy = torch.from_numpy(w.y)
        self.w_episode = w.episode
        if cfg.clearance and "clearance" not in demos.arrays:  # with the dropout too: it would not see it
            raise no_clearance_error("to train", "or train with clearance: false")
        dw = demos.windows(cfg.history + 1, 1, form="paper", pad=cfg.history, split=split, labels=persons)
        x, prev, target = driver_samples(dw, clearance=cfg.clearance, optional=cfg.clearance_optional)
        self.x = torch.from_numpy(x)
        self.prev = torch.from_numpy(prev)
        self.target = torch.from_numpy(target)
        self.xy = torch.from_numpy(dw.y)
        self.x_episode = dw.episode


def pad_rest(demos: Demonstrations, seconds: float) -> Demonstrations:
    """``demos`` with ``seconds`` of rest after each train episode that ends at the goal (a new dataset).

    The last frame is repeated with zero speeds, stick and command (the chair and the hand stay still,
    as a synthetic person's do once at rest); the time goes on. Held-out episodes and the others are
    kept as they are, so the figures on held-out scenes compare with unpadded recordings.
    """
    n = int(round(seconds / demos.dt))
    if n <= 0:
        return demos
    still = ("joystick", "command", "velocity")
    eps = []
    for e in demos.episodes():
        if e.split == "train" and e.end_reason == "goal":
            for name in e.frame_fields():
                a = getattr(e, name)
                if name == "t":
                    a = np.concatenate([a, a[-1] + demos.dt * np.arange(1, n + 1)])
                elif name in still:
                    a = np.concatenate([a, np.zeros((n,) + a.shape[1:])])
                else:
                    a = np.concatenate([a, np.repeat(a[-1:], n, axis=0)])
                setattr(e, name, a)
        eps.append(e)
    return Demonstrations.from_episodes(eps, dt=demos.dt, info=demos.info)


def hide_clearance(x: Any, p: float, gen: Any) -> Any:
    """Hide the clearance of a fraction ``p`` of driver inputs ``x`` (n, width), in place, drawn from ``gen``.

    Hidden as a dataset without the field gives it (``features.clearance_input``): the two numbers and the
    seen flag 0. Returns the (n,) mask of the hidden rows.
    """
    import torch

    hide = torch.rand(len(x), generator=gen) < p
    x[hide, SEEN_COL - CLEARANCE : SEEN_COL + 1] = 0.0
    return hide


def _lr_factor(epoch: int, total: int) -> float:
    """Cosine schedule over a stage, floored at 5 %."""
    return 0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * epoch / max(1, total)))


class Trainer:
    """One training run (see the module docstring)."""

    def __init__(self, demos: Demonstrations, cfg: LordConfig, out: Path, stream: IO[str] | None,
                 jobs: int = 1) -> None:
        import torch

        from style_models.lord.nets import LordModel

        self.cfg = cfg
        self.out = out
        self.stream = stream
        self.demos = demos
        self.hash = demos.content_hash()
        self.data = Data(demos, cfg)
        self.jobs = jobs
        self.labels = {p: sorted(set(demos.user[demos.label == p].tolist())) for p in self.data.persons}
        self.speed_floor = speed_floors(demos, self.data.persons)  # the card's: who backs up, how far
        self.base_data = (self.data.x, self.data.prev, self.data.target, self.data.xy)
        self.weights: Any = None  # (m, 2) per-axis loss weights once closed-loop samples are in
        self.dagger: list[dict[str, Any]] = []  # per round: samples kept, reached, seconds
        self._dagger_arrays: list[tuple[np.ndarray, ...]] = []
        if cfg.dagger_rounds:
            from style_models.lord.dagger import expert_specs
            from style_models.lord.evaluate import scenes_of

            self.experts = expert_specs(self.labels, self.data.persons)  # fails before any epoch
            self.dagger_scenes = scenes_of(demos, "train")[: cfg.dagger_scenes]
            if not self.dagger_scenes:
                raise DataError("the dataset's manifest lists no training scenes to drive (dagger_rounds > 0 "
                                "needs a dataset from `sctest demos generate`)")
        torch.manual_seed(cfg.seed)
        self.model = LordModel(cfg, len(self.data.persons))
        self.gen = torch.Generator().manual_seed(cfg.seed)
        d = self.data
        m = self.model
        m.win_mu.copy_(d.windows.reshape(-1, d.windows.shape[-1]).mean(0))
        m.win_sd.copy_(d.windows.reshape(-1, d.windows.shape[-1]).std(0).clamp_min(1e-3))
        m.drv_mu.copy_(d.x.mean(0))
        m.drv_sd.copy_(d.x.std(0).clamp_min(1e-3))
        if cfg.clearance_optional:  # the seen flag (1 in every sample before the dropout): seen +1, hidden -1
            m.drv_mu[SEEN_COL], m.drv_sd[SEEN_COL] = 0.5, 0.5
        self.content = torch.nn.Parameter(0.05 * torch.randn(len(d.windows), cfg.content_dim, generator=self.gen))
        self.epochs = {"stage1": cfg.stage1_epochs, "stage2": cfg.stage2_epochs, "driver": cfg.driver_epochs,
                       "dagger": cfg.dagger_rounds * cfg.dagger_epochs, "recode": cfg.code_encoder_epochs}
        self.losses: dict[str, list[dict[str, float]]] = {s: [] for s in STAGES}
        self.done = 0
        self.elapsed = 0.0
        self.opt: Any = None
        self.opt_stage = ""
        self.beside: Beside | None = None  # Stage 2 in a thread beside the driver (jobs > 1)

    # ------------------------------------------------------------------ bookkeeping

    def stage_of(self, epoch: int) -> tuple[str, int]:
        """Stage and epoch-in-stage of a global epoch index."""
        for s in STAGES:
            if epoch < self.epochs[s]:
                return s, epoch
            epoch -= self.epochs[s]
        raise IndexError(epoch)

    @property
    def total(self) -> int:
        """Epochs over all stages."""
        return sum(self.epochs.values())

    def make_opt(self, stage: str) -> Any:
        """The optimiser of a stage (Adam (0.5, 0.999) as the official LORD code)."""
        import torch

        m, c = self.model, self.cfg
        betas = (0.5, 0.999)
        if stage == "stage1":
            groups = [
                {"params": list(m.generator.parameters()), "lr": c.lr},
                {"params": [m.styles], "lr": c.lr * c.style_lr_factor},
                {"params": [self.content], "lr": c.lr * c.content_lr_factor},
            ]
        elif stage == "stage2":
            groups = [{"params": [*m.generator.parameters(), *m.style_encoder.parameters(),
                                  *m.content_encoder.parameters()], "lr": c.lr}]
        elif stage == "recode":
            groups = [{"params": list(m.code_encoder.parameters()), "lr": c.lr}]
        else:
            lr = c.lr * (c.dagger_lr if stage == "dagger" else 1.0)
            groups = [{"params": list(m.driver.parameters()), "lr": lr}]
            if c.driver_code_lr > 0:
                groups.append({"params": [m.styles], "lr": lr * c.driver_code_lr})
            betas = (0.9, 0.999)
        for g in groups:
            g["base_lr"] = g["lr"]
        return torch.optim.Adam(groups, betas=betas)

    def save_state(self) -> None:
        """The model, content codes, optimiser and generator state after an epoch."""
        import os

        import torch

        state = {f"model.{k}": v for k, v in self.model.state_dict().items()}
        state["content"] = self.content.detach().clone()
        state["generator_state"] = self.gen.get_state()
        beside = self.beside
        running = beside is not None and not beside.finished  # read once: the thread may end meanwhile
        if running:  # Stage 2 runs again from its start if resumed
            state.update({f"beside.{k}": v for k, v in beside.start.items()})
        tmp = self.out / (STATE_PT + ".tmp")
        torch.save({"tensors": state, "optimizer": self.opt.state_dict(), "done": self.done}, tmp)
        os.replace(tmp, self.out / STATE_PT)
        write_json(self.out / STATE_JSON, {
            "done": self.done, "optimizer_stage": self.opt_stage, "config": self.cfg.model_dump(),
            "dataset_hash": self.hash, "losses": self.losses, "elapsed_s": self.elapsed,
            "dagger": self.dagger, "stage2_beside": running,
        })

    def load_state(self) -> bool:
        """Resume from the saved state, if any; True when one was loaded."""
        import json

        import torch

        pj, pp = self.out / STATE_JSON, self.out / STATE_PT
        if not pj.exists() or not pp.exists():
            return False
        try:
            meta = json.loads(pj.read_text())
            blob = torch.load(pp, map_location="cpu", weights_only=True)
        except Exception as e:
            raise DataError(f"{pp}: the saved training state is unreadable ({type(e).__name__}: {e}); "
                            "remove train_state.* to start over") from None
        if meta.get("dataset_hash") != self.hash or meta.get("config") != self.cfg.model_dump():
            raise DataError(f"{pj}: the saved training state was made with another dataset or configuration; "
                            "remove train_state.* or train into another --out")
        if int(blob.get("done", -1)) != int(meta["done"]):
            raise DataError(f"{pp}: does not match {pj} (epoch {blob.get('done')} vs {meta['done']})")
        t = blob["tensors"]
        self.model.load_state_dict({k[6:]: v for k, v in t.items() if k.startswith("model.")})
        with torch.no_grad():
            self.content.copy_(t["content"])
        self.gen.set_state(t["generator_state"])
        self.done = int(meta["done"])
        self.losses = {s: list(meta["losses"].get(s, [])) for s in STAGES}
        self.elapsed = float(meta.get("elapsed_s", 0.0))
        self.dagger = list(meta.get("dagger", []))
        if self.dagger:
            self._load_dagger_arrays()
        self.opt_stage = meta["optimizer_stage"]
        self.opt = self.make_opt(self.opt_stage)
        self.opt.load_state_dict(blob["optimizer"])
        if meta.get("stage2_beside"):  # interrupted while Stage 2 ran beside the driver: again from its start
            start = {k[7:]: v for k, v in t.items() if k.startswith("beside.")}
            self.losses["stage2"] = []
            self.beside = Beside(self, start)
        return True

    def log(self, text: str) -> None:
        """A line on the progress stream."""
        if self.stream is not None:
            self.stream.write(text + "\n")
            self.stream.flush()

    # ------------------------------------------------------------------ epochs

    def run(self, max_epochs: int | None = None) -> bool:
        """Train until done (or ``max_epochs`` more epochs); True when every stage is done."""
        if self.load_state():
            self.log(f"resuming after epoch {self.done}/{self.total} ({self.out / STATE_PT})")
        ran = 0
        while self.done < self.total:
            if max_epochs is not None and ran >= max_epochs:
                if self.beside is not None:
                    self.beside.stop()
                return False
            stage, e = self.stage_of(self.done)
            n = self.epochs[stage]
            if stage == "stage2" and e == 0 and self.jobs > 1:  # the whole stage beside the driver's epochs
                self.beside = Beside(self, Beside.snapshot(self))
                self.done += n
                continue
            if stage not in ("stage2", "driver"):
                self._join_beside()
            if stage == "dagger":  # rounds of dagger_epochs, each after driving the scenes once
                n = self.cfg.dagger_epochs
                r, e = divmod(e, n)
                if e == 0 and len(self.dagger) == r:
                    self.dagger_round(r)
                    self.opt_stage = ""  # a fresh optimiser each round
            if stage == "recode" and e == 0:  # the code encoder starts as the style encoder
                self.model.code_encoder.load_state_dict(self.model.style_encoder.state_dict())
            if self.opt_stage != stage:
                self.opt = self.make_opt(stage)
                self.opt_stage = stage
            f = _lr_factor(e, n)
            for g in self.opt.param_groups:
                g["lr"] = g["base_lr"] * f
            t0 = time.perf_counter()
            self.model.train()
            loss = getattr(self, f"epoch_{stage}")()
            dt = time.perf_counter() - t0
            self.elapsed += dt
            loss["seconds"] = dt
            self.losses[stage].append(loss)
            self.done += 1
            ran += 1
            self.save_state()
            bar = int(24 * self.done / self.total)
            terms = "  ".join(f"{k} {v:.4g}" for k, v in loss.items() if k != "seconds")
            self.log(f"[{'#' * bar}{'.' * (24 - bar)}] {stage} {e + 1}/{n}  {terms}  ({dt:.1f}s)")
        self._join_beside()
        self.model.eval()
        return True

    def _join_beside(self) -> None:
        """Wait for Stage 2 beside the driver (the wait counts in the training time), take its results."""
        if self.beside is None:
            return
        t0 = time.perf_counter()
        self.beside.join()
        self.elapsed += time.perf_counter() - t0
        self.beside = None
        self.save_state()

    # ------------------------------------------------------------------ closed-loop rounds

    def dagger_round(self, r: int) -> None:
        """Drive the training scenes with the current driver; add the demonstrators' answers near the goal."""
        import shutil

        from style_models.lord.dagger import collect

        c = self.cfg
        t0 = time.perf_counter()
        tmp = self.out / DAGGER_MODEL
        self.model.eval()
        card = {"config": c.model_dump(), "persons": self.data.persons, "labels": self.labels,
                "speed_floor": self.speed_floor}
        save_model(self.model, card, tmp)
        self.log(f"closed-loop round {r + 1}/{c.dagger_rounds}: {len(self.experts)} persons x "
                 f"{len(self.dagger_scenes)} training scenes")
        try:
            x, prev, target, who, ends = collect(tmp, self.experts, self.dagger_scenes,
                                                 seed=c.seed * 1000 + r, jobs=self.jobs, stream=self.stream)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        keep = x[:, GOAL_DISTANCE_COL] < c.dagger_near
        self._dagger_arrays.append((x[keep], prev[keep], target[keep], who[keep]))
        self._save_dagger_arrays()
        secs = time.perf_counter() - t0
        self.elapsed += secs
        self.dagger.append({"round": r + 1, "samples": int(keep.sum()), "driven_steps": int(len(x)),
                            "seconds": secs,
                            "reached": {p: sum(e == "goal" for e in v) / max(1, len(v))
                                        for p, v in ends.items()}})
        self.log(f"closed-loop round {r + 1}: {int(keep.sum())} of {len(x)} steps within {c.dagger_near} m "
                 f"of the goal kept ({secs:.0f}s)")
        self._aggregate()

    def _aggregate(self) -> None:
        import torch

        parts = [self.base_data] + [tuple(torch.from_numpy(a) for a in arr) for arr in self._dagger_arrays]
        d = self.data
        d.x, d.prev, d.target, d.xy = (torch.cat([p[i] for p in parts]) for i in range(4))
        w = torch.ones(len(d.x), 2)
        if self.cfg.dagger_axes == "jx":
            w[len(self.base_data[0]):, 1] = 0.0
        self.weights = w

    def _save_dagger_arrays(self) -> None:
        import os

        flat = {f"{k}{r}": a for r, arr in enumerate(self._dagger_arrays)
                for k, a in zip(("x", "prev", "target", "who"), arr, strict=True)}
        tmp = self.out / (DAGGER_NPZ + ".tmp.npz")
        np.savez(tmp, **flat)
        os.replace(tmp, self.out / DAGGER_NPZ)

    def _load_dagger_arrays(self) -> None:
        p = self.out / DAGGER_NPZ
        try:
            with np.load(p) as z:
                self._dagger_arrays = [tuple(z[f"{k}{r}"] for k in ("x", "prev", "target", "who"))
                                       for r in range(len(self.dagger))]
        except (OSError, KeyError, ValueError) as e:
            raise DataError(f"{p}: the closed-loop rounds' data is missing or unreadable ({e}); "
                            "remove train_state.* to start over") from None
        self._aggregate()

    def epoch_dagger(self) -> dict[str, float]:
        """A driver epoch on the demonstrations plus the closed-loop answers (their turn axis unweighted)."""
        return self.epoch_driver(self.weights)

    def _batches(self, n: int, gen: Any = None) -> list[Any]:
        """Shuffled index batches of ``n`` items, drawn from ``gen`` (default: the run's generator)."""
        import torch

        perm = torch.randperm(n, generator=self.gen if gen is None else gen)
        b = self.cfg.batch
        return [perm[a : a + b] for a in range(0, n, b)]

    def epoch_stage1(self) -> dict[str, float]:
        """Eq. 1: reconstruct each window from its person's code and its own noisy content code."""
        import torch

        m, c, d = self.model, self.cfg, self.data
        tot = pen = 0.0
        for idx in self._batches(len(d.windows)):
            w = m.norm_window(d.windows[idx])
            code = self.content[idx]
            noisy = code + c.content_noise * torch.randn(code.shape, generator=self.gen)
            rec = torch.nn.functional.mse_loss(m.generator(m.styles[d.wy[idx]], noisy), w)
            act = (code**2).sum(1).mean()
            loss = rec + c.content_l2 * act
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
            tot += rec.item() * len(idx)
            pen += act.item() * len(idx)
        n = len(d.windows)
        with torch.no_grad():
            code_std = float(self.content.std(0).mean())
        return {"recon": tot / n, "content_sq": pen / n, "content_std": code_std}

    def epoch_stage2(self, opt: Any = None, gen: Any = None, styles: Any = None) -> dict[str, float]:
        """Eq. 2: encoders regress the Stage-1 codes; G reconstructs all X frames from them.

        ``opt``, ``gen``, ``styles``: the optimiser, generator and Stage-1 codes to use (default the run's;
        ``Beside`` passes its own).
        """
        import torch

        m, c, d = self.model, self.cfg, self.data
        opt = self.opt if opt is None else opt
        styles = m.styles.detach() if styles is None else styles
        sums = np.zeros(3)
        for idx in self._batches(len(d.windows), gen):
            w = m.norm_window(d.windows[idx])
            x = m.masked(w)
            s = m.style_encoder(x)
            k = m.content_encoder(x)
            rec = torch.nn.functional.mse_loss(m.generator(s, k), w)
            ls = torch.nn.functional.mse_loss(s, styles[d.wy[idx]])
            lc = torch.nn.functional.mse_loss(k, self.content[idx].detach())
            loss = rec + c.stage2_weight * (ls + lc)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sums += np.array([rec.item(), ls.item(), lc.item()]) * len(idx)
        sums /= len(d.windows)
        return {"recon": sums[0], "style": sums[1], "content": sums[2]}

    def epoch_recode(self) -> dict[str, float]:
        """The code encoder regresses the codes as the driver left them (``code_encoder_epochs``)."""
        import torch

        m, d = self.model, self.data
        codes = m.styles.detach()
        tot = 0.0
        # its own generator per epoch: the stage gives the same encoder whether it runs at the end of a
        # training or on a model trained without it (the weights before it being the same)
        g = torch.Generator().manual_seed(self.cfg.seed + 7919 * (1 + len(self.losses["recode"])))
        for idx in self._batches(len(d.windows), g):
            s = m.code_encoder(m.masked(m.norm_window(d.windows[idx])))
            loss = torch.nn.functional.mse_loss(s, codes[d.wy[idx]])
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
            tot += loss.item() * len(idx)
        return {"style": tot / len(d.windows)}

    def epoch_driver(self, weights: Any = None) -> dict[str, float]:
        """Negative log-likelihood of each stick axis's observed deflection, with noise on the history.

        ``weights`` (m, 2): per-sample, per-axis weights of the loss (default: all 1, a plain mean).
        """
        import torch

        m, c, d = self.model, self.cfg, self.data
        H = c.history
        cols = np.array([j * ROW + k for j in range(H) for k in (*POSE_COLS, *SPEED_COLS)])
        cols_t = torch.from_numpy(cols)
        jcols = torch.from_numpy(np.array([j * ROW + k for j in range(H) for k in JOY_COLS]))
        hcols = torch.tensor(m.driver.hand_cols) if c.hand_rows else None
        styles = m.styles if c.driver_code_lr > 0 else m.styles.detach()
        spread = float(styles.detach().std()) if len(styles) > 1 else 1.0
        m.style_sd.fill_(max(spread, 1e-6))
        tot = 0.0
        for idx in self._batches(len(d.x)):
            x = d.x[idx].clone()
            x[:, cols_t] += c.history_noise * torch.randn((len(idx), len(cols)), generator=self.gen)
            x[:, jcols] += c.joystick_noise * torch.randn((len(idx), len(jcols)), generator=self.gen)
            if c.clearance_optional:
                hide_clearance(x, c.clearance_dropout, self.gen)
            s = styles[d.xy[idx]]
            s = s + c.code_noise * spread * torch.randn(s.shape, generator=self.gen)
            hand = {}
            if c.hand_noise:  # the hand's own view of its rows, noised apart from the path's
                xh = x.clone()
                xh[:, hcols] += c.hand_noise * torch.randn((len(idx), len(hcols)), generator=self.gen)
                hand["hand_x"] = m.norm_driver(xh)
            target = d.target[idx]
            if c.hand_dropout:
                keep = (torch.rand(len(idx), generator=self.gen) >= c.hand_dropout).float()
                hand["hand_keep"] = keep
                if c.hand_path_target == "smoothed":  # the path alone: the mean of the last deflections
                    target = torch.where(keep[:, None] > 0, target, smoothed_targets(d.x[idx], target, H,
                                                                                      c.hand_smoothing))
            out = m.drive(m.norm_driver(x), s, **hand)
            nll = head_nll(out, target, d.prev[idx], c.components, c.sigma_min)
            if weights is None:
                loss = nll.mean()
            else:
                w = weights[idx]
                loss = (nll * w).sum() / w.sum().clamp_min(1.0)
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
            tot += loss.item() * len(idx)
        return {"nll": tot / len(d.x)}


def smoothed_targets(x: Any, target: Any, history: int, rows: int) -> Any:
    """(B, 2): the mean of each sample's target deflection and its last ``rows`` - 1 history deflections.

    ``x`` (B, width) raw driver inputs (the history's last row is the step before the target).
    """
    cols = [(history - r) * ROW + k for r in range(1, rows) for k in JOY_COLS]
    return (target + x[:, cols].reshape(len(x), -1, 2).sum(1)) / rows


class Beside:
    """Stage 2 in a thread while the main loop trains the driver (``Trainer.run`` with ``jobs`` > 1).

    It starts from ``start`` (:meth:`snapshot`: the Stage-1 codes, the
    generator's weights after Stage 1, the encoders' and the run's random
    generator as Stage 2 finds them) and draws from its own copy of that
    generator, while the run's generator is moved on past Stage 2's draws:
    every number as in a run that does Stage 2 first. Torch runs each
    thread's operations on the thread itself (one intra-op thread), so the
    two use a core each.
    """

    MODULES = ("generator", "style_encoder", "content_encoder")

    def __init__(self, tr: Trainer, start: dict[str, Any]) -> None:
        import torch

        self.tr = tr
        self.start = start
        self.finished = False
        self.error: BaseException | None = None
        self._stop = threading.Event()
        m = tr.model
        with torch.no_grad():  # the stage's modules as Stage 1 left them (a resumed run: as saved then)
            for name in self.MODULES:
                mod = getattr(m, name)
                pre = name + "."
                mod.load_state_dict({k[len(pre) :]: v for k, v in start.items() if k.startswith(pre)})
        self.gen = torch.Generator()
        self.gen.set_state(start["gen"])
        self.thread = threading.Thread(target=self._run, name="lord-stage2", daemon=True)
        self.thread.start()

    @classmethod
    def snapshot(cls, tr: Trainer) -> dict[str, Any]:
        """What Stage 2 starts from; moves the run's generator past the stage's draws (a shuffle an epoch)."""
        import torch

        m = tr.model
        start = {"styles": m.styles.detach().clone(), "gen": tr.gen.get_state()}
        for name in cls.MODULES:
            weights = getattr(m, name).state_dict()
            start.update({f"{name}.{k}": v.detach().clone() for k, v in weights.items()})
        for _ in range(tr.epochs["stage2"]):
            torch.randperm(len(tr.data.windows), generator=tr.gen)
        return start

    def _run(self) -> None:
        tr = self.tr
        try:
            opt = tr.make_opt("stage2")
            n = tr.epochs["stage2"]
            losses = []
            for e in range(n):
                if self._stop.is_set():
                    return
                f = _lr_factor(e, n)
                for g in opt.param_groups:
                    g["lr"] = g["base_lr"] * f
                t0 = time.perf_counter()
                loss = tr.epoch_stage2(opt, self.gen, self.start["styles"])
                loss["seconds"] = time.perf_counter() - t0
                losses.append(loss)
                terms = "  ".join(f"{k} {v:.4g}" for k, v in loss.items() if k != "seconds")
                tr.log(f"  stage2 {e + 1}/{n} (beside the driver)  {terms}  ({loss['seconds']:.1f}s)")
            tr.losses["stage2"] = losses
            self.finished = True
        except BaseException as e:  # re-raised in the main thread by join()
            self.error = e

    def stop(self) -> None:
        """Stop after the epoch in progress (an interrupted run: Stage 2 runs again when resumed)."""
        self._stop.set()
        self.thread.join()

    def join(self) -> None:
        """Wait for the stage; its error, if any, raised here."""
        self.thread.join()
        if self.error is not None:
            raise self.error


def train(
    demos: str | Path | Demonstrations,
    out: str | Path,
    cfg: LordConfig | None = None,
    *,
    stream: IO[str] | None = sys.stderr,
    max_epochs: int | None = None,
    evaluate: bool = True,
    keep_state: bool = False,
    on_done: Callable[[Any], None] | None = None,
    jobs: int = 1,
) -> dict[str, Any] | None:
    """Train a model from a dataset (directory or object) into ``out``; returns its model card.

    Args:
        demos: the demonstrations (``style_models.demos``).
        out: model directory; ``model.pt`` and ``model.json`` are written there.
        cfg: the configuration (default :class:`LordConfig`).
        stream: where the progress lines go (``None``: nowhere).
        max_epochs: stop after this many epochs (simulates an interruption);
            returns ``None`` when training is not finished.
        evaluate: compute the figures of the model card (in-loop ones only
            with ``cfg.eval_seeds > 0``).
        keep_state: keep ``train_state.*`` after training.
        on_done: called with the trainer at the end (tests, benchmarks).
        jobs: worker processes of the closed-loop rounds; more than 1 also runs Stage 2 in a thread beside
            the driver's epochs (``Beside``). The numbers do not depend on it.
    """
    cfg = cfg or LordConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    source = str(demos) if not isinstance(demos, Demonstrations) else demos.info.get("source", "(in memory)")
    if not isinstance(demos, Demonstrations):
        demos = Demonstrations.load(demos)
    tr = Trainer(demos, cfg, out, stream, jobs=jobs)
    if not tr.run(max_epochs):
        return None
    card: dict[str, Any] = {
        "config": cfg.model_dump(),
        "persons": tr.data.persons,
        "labels": tr.labels,
        "speed_floor": tr.speed_floor,
        "dataset": {
            "path": source,
            "content_hash": tr.hash,
            "episodes": int(len(demos)),
            "train_windows": int(len(tr.data.windows)),
            "driver_samples": int(len(tr.base_data[0])),  # the demonstrations' (closed-loop ones: "dagger")
            "dt": demos.dt,
        },
        "losses": tr.losses,
        "training_time_s": tr.elapsed,
        "training_jobs": jobs,
        "seconds_per_epoch": {s: float(np.mean([r["seconds"] for r in tr.losses[s]])) for s in STAGES
                              if tr.losses[s]},
    }
    if tr.dagger:
        card["dagger"] = tr.dagger
    save_model(tr.model, card, out)
    if evaluate:
        from style_models.lord.evaluate import evaluate_model

        t0 = time.perf_counter()
        card["evaluation"] = evaluate_model(tr.model, card, demos, out, content=tr.content.detach(),
                                            data=tr.data, stream=stream)
        card["evaluation_time_s"] = time.perf_counter() - t0
        save_model(tr.model, card, out)
    if not keep_state:
        for f in (STATE_PT, STATE_JSON, DAGGER_NPZ):
            (out / f).unlink(missing_ok=True)
    if on_done:
        on_done(tr)
    return card


def reevaluate(demos: str | Path | Demonstrations, out: str | Path, *, use: dict[str, Any] | None = None,
               stream: IO[str] | None = sys.stderr) -> dict[str, Any]:
    """Compute the model card's figures of the trained model in ``out`` again, with the current code.

    The weights are not touched; the card's ``evaluation`` is replaced (the
    content codes' spread, which needs the training state, is kept from the
    old card) and ``evaluation_time_s`` updated, and its ``speed_floor``
    measured again on the dataset. For a model card made before a change of
    the evaluation, of the few-shot embedding or of the users' draws:
    ``use`` sets how the users draw (``USE_FIELDS`` of the configuration,
    e.g. ``{"joint_hold": True}``), and the figures are of users drawing so.
    """
    from style_models.lord.checkpoint import CARD, load_model
    from style_models.lord.evaluate import evaluate_model

    out = Path(out)
    model, card = load_model(out)
    data = demos if isinstance(demos, Demonstrations) else Demonstrations.load(demos)
    digest = data.content_hash()
    want = (card.get("dataset") or {}).get("content_hash")
    if want and want != digest:
        given = demos if not isinstance(demos, Demonstrations) else "the given dataset"
        raise DataError(f"{out / CARD}: the model was trained on dataset {want[:12]}..., not on {given} "
                        f"({digest[:12]}...): evaluate it on the dataset it was trained on (the same "
                        "recording command on another kind of processor gives other last bits, and the "
                        "closed loop grows them: docs/style-model.md, 'Reproducing')")
    if use:
        from style_models.lord.config import USE_FIELDS

        bad = sorted(set(use) - set(USE_FIELDS))
        if bad:
            raise ConfigError(f"{', '.join(bad)}: a trained model's card changes only how its users draw "
                              f"({', '.join(USE_FIELDS)}); the other settings need training again",
                              file=str(out / CARD), path="config." + bad[0], value=use[bad[0]])
        try:
            cfg = model.cfg.model_validate({**model.cfg.model_dump(), **use})
        except ValidationError as e:
            err = e.errors(include_url=False)[0]
            raise ConfigError(f"{err['msg']} (value {err.get('input')!r})", file=str(out / CARD),
                              path="config." + ".".join(map(str, err["loc"])),
                              value=err.get("input")) from None
        model.cfg = cfg
        card["config"] = cfg.model_dump()
    card["speed_floor"] = speed_floors(data, card["persons"])
    save_card(card, out)  # the users of the evaluation load the card from disk
    t0 = time.perf_counter()
    ev = evaluate_model(model, card, data, out, stream=stream)
    old = card.get("evaluation") or {}
    kept = {k: old[k] for k in ("content_code_std", "content_noise") if k in old}
    card["evaluation"] = {**kept, **ev}
    card["evaluation_time_s"] = time.perf_counter() - t0
    save_card(card, out)
    return card
