"""The baselines LORD is compared with: conditional behaviour cloning and a conditional VAE.

Both use a driver of the same capacity as the LORD model they are compared
with (its card's ``history``, ``driver_hidden``, ``driver_layers`` and
``components``), the same inputs (the history in the last-known-pose frame,
the plan, the preview and the goal: ``style_models.lord.features``) and the
same sampled output head (``style_models.lord.head``: per stick axis, hold,
release or a censored Gaussian mixture); only the conditioning differs:

``bc``
    a one-hot person label instead of a style code. A new person gets the
    trained label under which the driver's likelihood of their K
    demonstrations' commands is highest (nearest label by likelihood): it
    cannot represent anyone new.
``cvae``
    an encoder over windows of a demonstration (the canonical window of
    ``style_models.windows`` with the stick and the executed speeds) gives a
    Gaussian latent (size = the style code's; the LORD style encoder's shape
    and width, the card's ``gen_hidden``); the driver is conditioned on a
    sample of it, trained with the likelihood plus ``beta`` x the KL term
    and *no* person label (the Play-LMP-like alternative the paper argues
    against). Each driver sample is paired with a random window of the same
    demonstration, so the latent has to carry what stays constant over a
    demonstration rather than the next command. A person (trained or new)
    is the encoder's mean over the windows of their demonstrations.

In the loop a baseline is a user (``BaselineUser``, registered by import
string ``style_models.fidelity.baselines:BaselineUser``) with the same
guarantees as ``LordUser``: history at rest at the start pose before step
0, commands clamped to the chair's limits, and a non-finite observation or
output stops the chair with ``Command.info = {"baseline_fault": 1, ...}``.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path
from typing import IO, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harness.errors import ConfigError, DataError
from harness.scenario import Scenario
from harness.types import Command, Observation
from style_models.base import clearance as seen_clearance
from style_models.demos import Demonstrations
from style_models.lord import head
from style_models.lord.features import ROW, driver_width
from style_models.lord.features import driver_features as driver_inputs
from style_models.lord.features import driver_samples as lord_driver_samples
from style_models.lord.user import (
    FewShotLord,  # noqa: F401 (FEW_SHOT_TARGET names it here)
    _History,
    first_k,
    speed_floor,
)

SCHEMA = "sctest.fidelity-baseline/1"
WEIGHTS, CARD = "model.pt", "model.json"
#: Numbers per frame of a CVAE encoder window: canonical pose and plan (24), stick (2), speeds (2).
ENC_FEATURES = 28


# --------------------------------------------------------------------------- inputs


def driver_samples(
    demos: Demonstrations, history: int, persons: list[str] | None = None, split: str | None = None,
    clearance: bool = False,
) -> dict[str, np.ndarray]:
    """Inputs ``x``, previous and target deflections, person index ``y`` and episode of every step.

    The LORD driver's samples (``style_models.lord.features.driver_samples``)
    with the person and episode of each; ``clearance``: with the lidar input too.
    """
    w = demos.windows(history + 1, 1, form="paper", pad=history, split=split, labels=persons)
    if len(w) == 0:
        return {
            "x": np.zeros((0, driver_width(history, clearance)), np.float32),
            "prev": np.zeros((0, 2), np.float32),
            "target": np.zeros((0, 2), np.float32),
            "y": np.zeros(0, int),
            "episode": np.zeros(0, int),
        }
    x, prev, target = lord_driver_samples(w, clearance=clearance)
    return {"x": x, "prev": prev, "target": target, "y": w.y, "episode": w.episode}


def encoder_windows(
    demos: Demonstrations, length: int, stride: int, split: str | None = None, labels: list[str] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """CVAE encoder inputs (n, length, 28) and their episodes (n,)."""
    w = demos.windows(length, stride, form="canonical", pad=length - 1, split=split, labels=labels)
    if len(w) == 0:
        return np.zeros((0, length, ENC_FEATURES), np.float32), np.zeros(0, int)
    out = []
    for a in range(0, len(w), 2048):
        b = w.batch(np.arange(a, min(a + 2048, len(w))), extras=True)
        out.append(np.concatenate([b["frames"], b["joystick"], b["velocity"]], axis=-1).astype(np.float32))
    return np.concatenate(out), w.episode


# --------------------------------------------------------------------------- networks


def _nets() -> Any:
    import torch
    from torch import nn

    class Driver(nn.Module):
        """Inputs + a conditioning vector -> per axis the ``style_models.lord.head`` outputs."""

        def __init__(self, width: int, cond: int, hidden: int, layers: int, components: int) -> None:
            super().__init__()
            self.inp = nn.Linear(width + cond, hidden)
            self.blocks = nn.ModuleList(
                [
                    nn.Sequential(nn.LayerNorm(hidden), nn.Linear(hidden, hidden), nn.SiLU())
                    for _ in range(layers)
                ]
            )
            self.nc = head.width(components)
            self.head = nn.Linear(hidden, 2 * self.nc)

        def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
            h = torch.nn.functional.silu(self.inp(torch.cat([x, c], dim=-1)))
            for b in self.blocks:
                h = h + b(h)
            return self.head(h).view(-1, 2, self.nc)

    class Encoder(nn.Module):
        """A window (B, X, 28) -> Gaussian mean and log-variance (B, z) each."""

        def __init__(self, length: int, hidden: int, z: int) -> None:
            super().__init__()
            self.net = nn.Sequential(
                nn.Flatten(),
                nn.Linear(length * ENC_FEATURES, hidden),
                nn.SiLU(),
                nn.Linear(hidden, hidden),
                nn.SiLU(),
                nn.Linear(hidden, 2 * z),
            )

        def forward(self, w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            mu, logvar = self.net(w).chunk(2, dim=-1)
            return mu, logvar.clamp(-8.0, 4.0)

    class Baseline(nn.Module):
        """The driver, standardisation buffers and (CVAE) the encoder."""

        def __init__(self, kind: str, cfg: dict[str, Any], n_persons: int) -> None:
            super().__init__()
            width = driver_width(cfg["history"], cfg.get("clearance", False))
            cond = n_persons if kind == "bc" else cfg["latent"]
            self.driver = Driver(width, cond, cfg["hidden"], cfg["layers"], cfg["components"])
            self.register_buffer("x_mu", torch.zeros(width))
            self.register_buffer("x_sd", torch.ones(width))
            if kind == "cvae":
                self.encoder = Encoder(cfg["window"], cfg.get("enc_hidden", cfg["hidden"]), cfg["latent"])
                self.register_buffer("w_mu", torch.zeros(ENC_FEATURES))
                self.register_buffer("w_sd", torch.ones(ENC_FEATURES))

    return Baseline


# --------------------------------------------------------------------------- training


def baseline_config(lord_config: dict[str, Any], **kw: Any) -> dict[str, Any]:
    """The baseline's settings from a LORD model card's ``config`` (same driver capacity)."""
    g = lord_config.get
    cfg = {
        "history": int(g("history", 20)),
        "hidden": int(g("driver_hidden", 256)),
        "layers": int(g("driver_layers", 3)),
        "components": int(g("components", 8)),
        "sigma_min": float(g("sigma_min", 2e-3)),
        "epochs": int(g("driver_epochs", 30)),
        "batch": int(g("batch", 256)),
        "lr": float(g("lr", 1e-3)),
        "seed": int(g("seed", 0)),
        "history_noise": float(g("history_noise", 0.02)),
        "window": int(g("window", 64)),
        "stride": int(g("stride", 2)),
        "latent": int(g("style_dim", 16)),
        "enc_hidden": int(g("gen_hidden", 256)),
        "beta": 0.05,
    }
    if g("clearance", False):  # only then: a baseline trained before the field existed is reused as it was
        cfg["clearance"] = True
    cfg.update(kw)
    if not cfg.get("clearance", True):  # ``clearance=False`` (demonstrations without the field)
        del cfg["clearance"]
    return cfg


def train_baseline(
    kind: Literal["bc", "cvae"],
    demos: Demonstrations,
    persons: list[str],
    cfg: dict[str, Any],
    out: str | Path,
    stream: IO[str] | None = sys.stderr,
) -> Path:
    """Train a baseline on the train episodes of ``persons`` into ``out`` (``model.pt`` + ``model.json``).

    A directory already holding a model of the same kind, configuration and
    dataset is reused as it is; else one trained before by any evaluation
    (the cache, :func:`cached_dir`) is copied there; else it is trained, and
    a copy kept in the cache.
    """
    import torch

    out = Path(out)
    digest = demos.content_hash()
    cache = cached_dir(kind, cfg, digest, persons)
    found = ready(kind, digest, persons, cfg, out)  # a broken cache entry: trained below, and mended
    if found in ("cache", "shipped") and stream is not None:
        src = cache if found == "cache" else shipped_dir(kind, cfg, digest, persons)
        what = "cache" if found == "cache" else "shipped baselines"
        stream.write(f"  {kind}: trained before, taken from the {what} ({src})\n")
    if found:
        return out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    torch.manual_seed(cfg["seed"])
    gen = torch.Generator().manual_seed(cfg["seed"])
    s = driver_samples(demos, cfg["history"], persons, "train", cfg.get("clearance", False))
    if len(s["x"]) == 0:
        raise DataError(f"no train samples for persons {persons} in the dataset")
    model = _nets()(kind, cfg, len(persons))
    x = torch.from_numpy(s["x"])
    model.x_mu.copy_(x.mean(0))
    model.x_sd.copy_(x.std(0).clamp_min(1e-3))
    xn = (x - model.x_mu) / model.x_sd
    prev, target = torch.from_numpy(s["prev"]), torch.from_numpy(s["target"])
    y = torch.from_numpy(s["y"]).long()
    H = cfg["history"]
    noise_cols = torch.from_numpy(np.array([j * ROW + k for j in range(H) for k in (0, 1, 4, 5)]))
    if kind == "cvae":
        wins, wep = encoder_windows(demos, cfg["window"], cfg["stride"], "train", persons)
        wt = torch.from_numpy(wins)
        model.w_mu.copy_(wt.reshape(-1, ENC_FEATURES).mean(0))
        model.w_sd.copy_(wt.reshape(-1, ENC_FEATURES).std(0).clamp_min(1e-3))
        wn = (wt - model.w_mu) / model.w_sd
        # for each driver sample, the windows of its episode
        by_ep = {int(e): np.flatnonzero(wep == e) for e in np.unique(wep)}
        first = np.array([by_ep[int(e)][0] for e in s["episode"]])
        count = np.array([len(by_ep[int(e)]) for e in s["episode"]])
        first_t, count_t = torch.from_numpy(first), torch.from_numpy(count)
    opt = torch.optim.Adam(model.parameters(), lr=cfg["lr"], fused=True)  # one kernel per step: ~10% faster here
    losses = []
    model.train()
    for epoch in range(cfg["epochs"]):
        for g in opt.param_groups:
            g["lr"] = cfg["lr"] * (
                0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * epoch / max(1, cfg["epochs"])))
            )
        perm = torch.randperm(len(xn), generator=gen)
        tot = kl_tot = 0.0
        for a in range(0, len(perm), cfg["batch"]):
            idx = perm[a : a + cfg["batch"]]
            xb = xn[idx].clone()
            xb[:, noise_cols] += (
                cfg["history_noise"]
                / model.x_sd[noise_cols]
                * torch.randn((len(idx), len(noise_cols)), generator=gen)
            )
            if kind == "bc":
                c = torch.nn.functional.one_hot(y[idx], len(persons)).float()
                kl = torch.zeros(())
            else:
                pick = first_t[idx] + (torch.rand(len(idx), generator=gen) * count_t[idx]).long().clamp_max(
                    count_t[idx] - 1
                )
                mu, logvar = model.encoder(wn[pick])
                c = mu + torch.exp(0.5 * logvar) * torch.randn(mu.shape, generator=gen)
                kl = (0.5 * (mu**2 + logvar.exp() - 1.0 - logvar).sum(1)).mean()
            nll = head.nll(model.driver(xb, c), target[idx], prev[idx], cfg["components"],
                           cfg.get("sigma_min", head.SIGMA_MIN)).sum(1).mean()
            loss = nll + cfg["beta"] * kl
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += nll.item() * len(idx)
            kl_tot += float(kl.detach()) * len(idx)
        losses.append({"nll": tot / len(xn), "kl": kl_tot / len(xn)})
        if stream is not None:
            stream.write(
                f"  {kind} epoch {epoch + 1}/{cfg['epochs']}  nll {losses[-1]['nll']:.4g}"
                + (f"  kl {losses[-1]['kl']:.4g}" if kind == "cvae" else "")
                + "\n"
            )
            stream.flush()
    model.eval()
    state = {k: v.detach().clone().contiguous() for k, v in model.state_dict().items()}
    tmp = out / (WEIGHTS + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, out / WEIGHTS)
    card = {
        "schema": SCHEMA,
        "kind": kind,
        "persons": persons,
        "config": cfg,
        "dataset_hash": digest,
        "losses": losses,
        "training_time_s": time.perf_counter() - t0,
    }
    tmp = out / (CARD + ".tmp")
    tmp.write_text(json.dumps(card, indent=2) + "\n")
    os.replace(tmp, out / CARD)
    if cache is not None:
        try:
            _copy_model(out, cache)
        except OSError as e:
            from style_models.lord.codecache import _warn_once

            _warn_once(f"{cache.parent}: cannot cache baselines there ({e.strerror}); set SCTEST_CACHE to a "
                       "writable directory, or SCTEST_CACHE=off")
    return out


def ready(kind: str, digest: str, persons: list[str], cfg: dict[str, Any], out: str | Path) -> str | None:
    """Where this baseline was found, needing no training: ``"out"``, ``"cache"`` or ``"shipped"``.

    Looked for in ``out``, then the cache (:func:`cached_dir`), then the
    baselines shipped beside the default model (:func:`shipped_dir`); one
    found in the cache or shipped is copied into ``out``, one found in
    ``out`` into the cache when missing there (trained before the cache held
    baselines: kept for other evaluations too). None: it must be trained.
    """
    out = Path(out)
    cache = cached_dir(kind, cfg, digest, persons)
    in_cache = cache is not None and _matches(cache, kind, cfg, digest, persons)
    if _matches(out, kind, cfg, digest, persons):
        if cache is not None and not in_cache:
            try:
                _copy_model(out, cache)
            except OSError:
                pass
        return "out"
    src, where = cache, "cache"
    if not in_cache:
        src, where = shipped_dir(kind, cfg, digest, persons), "shipped"
        if src is None or not _matches(src, kind, cfg, digest, persons):
            return None
    import torch

    try:
        _copy_model(src, out)
        torch.load(out / WEIGHTS, map_location="cpu", weights_only=True)  # its weights read back too
    except Exception:  # unreadable: not ready (trained again, which replaces the entry)
        for name in (WEIGHTS, CARD):
            (out / name).unlink(missing_ok=True)
        return None
    return where


def _matches(d: Path, kind: str, cfg: dict[str, Any], digest: str, persons: list[str]) -> bool:
    """``d`` holds a baseline of this kind, configuration, dataset and persons (its card says so)."""
    if not (d / CARD).exists() or not (d / WEIGHTS).exists():
        return False
    try:
        old = json.loads((d / CARD).read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return (old.get("kind") == kind and old.get("config") == cfg and old.get("dataset_hash") == digest
            and old.get("persons") == persons)


def baseline_key(kind: str, cfg: dict[str, Any], digest: str, persons: list[str]) -> str:
    """The name of a baseline's directory in the cache and among the shipped ones.

    A hash of the kind, configuration, dataset hash and persons: what decides its weights, bit for bit.
    """
    import hashlib

    text = json.dumps({"schema": SCHEMA, "kind": kind, "config": cfg, "dataset_hash": digest,
                       "persons": persons}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def cached_dir(kind: str, cfg: dict[str, Any], digest: str, persons: list[str]) -> Path | None:
    """Where the cache keeps the baseline of these settings: ``$SCTEST_CACHE/baselines/<key>``.

    ``<key>`` is :func:`baseline_key`'s. None when ``SCTEST_CACHE=off``
    (``style_models.lord.codecache.cache_root``).
    """
    from style_models.lord.codecache import cache_root

    root = cache_root()
    if root is None:
        return None
    return root / "baselines" / baseline_key(kind, cfg, digest, persons)


#: The baselines of the shipped model's evaluation (``style_models/pretrained/baselines/<key>``): the
#: two seeds' BC and CVAE of docs/fidelity.md's command, trained on its data, so that the evaluation
#: of a model of those settings on that data needs no baseline training (``ship`` below puts them there).
SHIPPED = Path(__file__).resolve().parents[1] / "pretrained" / "baselines"


def shipped_dir(kind: str, cfg: dict[str, Any], digest: str, persons: list[str]) -> Path | None:
    """Where a shipped baseline of these settings lies (:data:`SHIPPED`); None with ``SCTEST_CACHE=off``.

    ``SCTEST_CACHE=off`` trains every baseline, the shipped ones too (to make them again).
    """
    from style_models.lord.codecache import cache_root

    if cache_root() is None:
        return None
    return SHIPPED / baseline_key(kind, cfg, digest, persons)


def ship(sources: list[str | Path], dest: str | Path | None = None,
         stream: IO[str] | None = sys.stdout) -> list[Path]:
    """Copy trained baselines (the directories holding a ``model.json`` below each source) to ``dest/<key>``.

    ``dest`` defaults to :data:`SHIPPED`. Each is read back first
    (:func:`load_baseline`); the key comes from its own card.

    Raises:
        DataError: a source with no baseline below it, or one that does not load.
    """
    done = []
    for src in map(Path, sources):
        cards = sorted(src.rglob(CARD)) if src.is_dir() else []
        if not cards:
            raise DataError(f"{src}: no baseline ({CARD} with {WEIGHTS}) in or below it")
        for c in cards:
            _, card = load_baseline(c.parent)
            key = baseline_key(card["kind"], card["config"], card["dataset_hash"], card["persons"])
            dst = Path(SHIPPED if dest is None else dest) / key
            _copy_model(c.parent, dst)
            done.append(dst)
            if stream is not None:
                stream.write(f"{c.parent} -> {dst} ({card['kind']}, seed {card['config'].get('seed')})\n")
    return done


def main(argv: list[str] | None = None) -> int:
    """``python -m style_models.fidelity.baselines RUN/baselines``: ship the baselines of an evaluation."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m style_models.fidelity.baselines", description=main.__doc__)
    ap.add_argument("sources", nargs="+", help="directories with trained baselines below them "
                    "(an evaluate-style OUT/baselines)")
    ap.add_argument("--dest", default=None, help=f"where they go (default: {SHIPPED})")
    args = ap.parse_args(argv)
    try:
        ship(args.sources, args.dest)
    except DataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


def _copy_model(src: Path, dst: Path) -> None:
    """``model.pt`` then ``model.json`` from ``src`` into ``dst``, each written whole.

    A reader sees the old or the new file, and the card (checked first) only once the weights are in place.
    """
    import shutil

    dst.mkdir(parents=True, exist_ok=True)
    for name in (WEIGHTS, CARD):
        tmp = dst / f"{name}.{os.getpid()}.tmp"
        shutil.copyfile(src / name, tmp)
        os.replace(tmp, dst / name)


_LOADED: dict[tuple[str, float], tuple[Any, dict[str, Any]]] = {}
_CONDS: dict[tuple[Any, ...], np.ndarray] = {}


def load_baseline(path: str | Path) -> tuple[Any, dict[str, Any]]:
    """``(model in eval mode, card)`` of a baseline directory (cached per file version).

    Raises:
        DataError: a missing or malformed ``model.json`` / ``model.pt``, naming the file.
    """
    import torch

    d = Path(path)
    cp, wp = d / CARD, d / WEIGHTS
    if not cp.exists():
        raise DataError(f"{cp}: no baseline model card (expected a directory made by train_baseline)")
    key = (str(wp.resolve()), wp.stat().st_mtime if wp.exists() else 0.0)
    if key in _LOADED:
        return _LOADED[key]
    try:
        card = json.loads(cp.read_text())
    except json.JSONDecodeError as e:
        raise DataError(f"{cp}:{e.lineno}: malformed baseline card JSON ({e.msg})") from None
    if card.get("schema") != SCHEMA or card.get("kind") not in ("bc", "cvae"):
        raise DataError(f"{cp}: not a {SCHEMA} card")
    if not wp.exists():
        raise DataError(f"{wp}: no weights file next to the baseline card")
    try:
        state = torch.load(wp, map_location="cpu", weights_only=True)
        model = _nets()(card["kind"], card["config"], len(card["persons"]))
        model.load_state_dict(state)
    except Exception as e:  # unreadable or incompatible file
        raise DataError(f"{wp}: not a readable baseline weights file ({type(e).__name__}: {e})") from None
    model.eval()
    _LOADED[key] = (model, card)
    return model, card


def conditioning(
    model: Any, card: dict[str, Any], demos: Demonstrations | None = None, person: str | None = None
) -> np.ndarray:
    """The conditioning vector of a trained ``person``, or of the person of ``demos`` (a new one).

    BC: the one-hot label of ``person``; for ``demos``, the label under which
    the driver's likelihood of their commands is highest. CVAE: the encoder's
    mean over the windows of ``demos`` (for a trained ``person`` pass their
    demonstrations).
    """
    import torch

    cfg = card["config"]
    persons = card["persons"]
    if card["kind"] == "bc":
        eye = np.eye(len(persons), dtype=np.float32)
        if demos is None:
            if person not in persons:
                raise ConfigError(
                    f"unknown person {person!r}; this baseline knows {', '.join(persons)}",
                    path="person",
                    value=person,
                )
            return eye[persons.index(person)]
        s = driver_samples(demos, cfg["history"], clearance=cfg.get("clearance", False))
        if len(s["x"]) == 0:
            raise DataError("no driver samples in the demonstrations")
        with torch.no_grad():
            xn = (torch.from_numpy(s["x"]) - model.x_mu) / model.x_sd
            t, p = torch.from_numpy(s["target"]), torch.from_numpy(s["prev"])
            nll = [
                float(
                    head.nll(
                        model.driver(xn, torch.from_numpy(eye[i]).expand(len(xn), -1)),
                        t,
                        p,
                        cfg["components"],
                        cfg.get("sigma_min", head.SIGMA_MIN),
                    ).mean()
                )
                for i in range(len(persons))
            ]
        return eye[int(np.argmin(nll))]
    if demos is None:
        raise ConfigError("a CVAE person needs demonstrations", path="demos")
    wins, _ = encoder_windows(demos, cfg["window"], cfg["stride"])
    if len(wins) == 0:
        raise DataError(f"no window of {cfg['window']} frames in the demonstrations")
    with torch.no_grad():
        mu, _ = model.encoder((torch.from_numpy(wins) - model.w_mu) / model.w_sd)
    return mu.mean(0).numpy().astype(np.float32)


# --------------------------------------------------------------------------- the user


class BaselineConfig(BaseModel):
    """Parameters of a baseline user."""

    model_config = ConfigDict(extra="forbid")

    model: str = Field(description="baseline directory (train_baseline)")
    person: str | None = Field(None, description="a trained person")
    demos: str | None = Field(None, description="demonstrations of a new person (directory)")
    k: int = Field(3, ge=1, description="demonstrations of the new person used")
    label: str | None = Field(None, description="which person of a multi-person demonstrations directory")
    temperature: float = Field(1.0, gt=0, description="sampling temperature of the head")
    joint_hold: bool = Field(False, description="the two stick axes hold, let go and move together "
                             "(head.sample; the evaluation sets it as the LORD model it compares "
                             "with has it)")
    speed_floor: bool | float = Field(
        False, description="never push the speed axis below the person's lowest: true for demos= (the "
        "lowest in them), or the floor itself (the evaluation gives a person= user the LORD model's card's); "
        "as the LORD model it compares with (LordConfig.speed_floor)")


class BaselineUser:
    """A BC or CVAE baseline in the loop (see the module docstring).

    Attributes:
        kind: ``bc`` or ``cvae``.
        cond: the conditioning vector (one-hot label or latent).
        faults: ``(step, reason)`` of every step where it stopped the chair.
    """

    Config = BaselineConfig

    def __init__(self, config: BaselineConfig) -> None:
        model, card = load_baseline(config.model)
        self.model, self.card = model, card
        self.kind = card["kind"]
        self.cfg = card["config"]
        self.temperature = config.temperature
        self.joint_hold = config.joint_hold
        if config.demos is not None:
            demos = Demonstrations.load(config.demos)
            label = config.label or (demos.labels[0] if len(demos.labels) == 1 else None)
            if label is None or label not in demos.labels:
                raise ConfigError(
                    f"{config.demos} holds {', '.join(demos.labels)}; say which with label=",
                    path="label",
                    value=config.label,
                )
            demos = first_k(demos.select(demos.label == label), config.k)
            key = (config.model, demos.content_hash())
            if key not in _CONDS:
                _CONDS[key] = conditioning(model, card, demos)
            self.cond = _CONDS[key]
            self.label = f"demos={config.demos}"
        elif config.person is not None:
            if self.kind == "cvae":
                raise ConfigError(
                    "a CVAE user takes demos=PATH (its person is the encoder's mean over them)",
                    path="person",
                    value=config.person,
                )
            self.cond = conditioning(model, card, person=config.person)
            self.label = config.person
        else:
            raise ConfigError("a baseline user needs person= or demos=", path="person")
        if config.speed_floor is True:
            if config.demos is None:
                raise ConfigError("speed_floor: true takes the lowest speed deflection of demos=; give a "
                                  "person= user its floor as a number in [-1, 1]", path="speed_floor",
                                  value=True)
            self.speed_floor: float | None = speed_floor(demos)
        elif config.speed_floor is False:
            self.speed_floor = None
        else:
            if not -1.0 <= float(config.speed_floor) <= 1.0:
                raise ConfigError("expected a speed deflection in [-1, 1] (or true / false)",
                                  path="speed_floor", value=config.speed_floor)
            self.speed_floor = float(config.speed_floor)
        import torch

        self._cond = torch.from_numpy(np.asarray(self.cond, dtype=np.float32))[None]
        self.rng = np.random.default_rng(0)
        self.faults: list[tuple[int, str]] = []
        self._hist = _History(self.cfg["history"])

    def __repr__(self) -> str:
        return f"BaselineUser({self.kind}:{self.label})"

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:
        """Forget the history; draws come from ``rng``."""
        self.rng = rng
        self.faults = []
        self._hist = _History(self.cfg["history"])

    def act(self, obs: Observation) -> Command:
        """Sample this step's deflection and return the command (``info``: ``jx, jy``)."""
        import torch

        arrays = (obs.pose, obs.velocity, obs.plan, obs.preview, obs.goal)
        if not all(np.all(np.isfinite(a)) for a in arrays):
            return self._fault(obs, "non-finite observation")
        h = self._hist
        h.push(obs)
        x = driver_inputs(
            *h.batch(),
            np.asarray(obs.preview, float)[None],
            np.asarray(obs.goal, float)[None],
            seen_clearance(obs)[None] if self.cfg.get("clearance", False) else None,
        )
        with torch.inference_mode():
            xn = (torch.from_numpy(x) - self.model.x_mu) / self.model.x_sd
            out = self.model.driver(xn, self._cond).double().numpy()[0]
        if not np.all(np.isfinite(out)):
            return self._fault(obs, "non-finite network output")
        j = head.sample(out, h.last_joy, self.rng, self.cfg["components"], self.temperature,
                        self.cfg.get("sigma_min", head.SIGMA_MIN), self.joint_hold, self.speed_floor)
        if not np.all(np.isfinite(j)):
            return self._fault(obs, "non-finite command")
        h.last_joy = j.copy()
        cmd = obs.profile.clamp(obs.profile.from_joystick(float(j[0]), float(j[1])))
        return Command(cmd.v, cmd.omega, {"jx": float(j[0]), "jy": float(j[1])})

    def _fault(self, obs: Observation, reason: str) -> Command:
        self.faults.append((int(obs.step), reason))
        self._hist.last_joy = np.zeros(2)
        return Command(0.0, 0.0, {"jx": 0.0, "jy": 0.0, "baseline_fault": 1.0, "baseline_reason": reason})


TARGET = "style_models.fidelity.baselines:BaselineUser"


#: The name the evaluation gives its few-shot LORD users (kept since session 10: it is mixed into
#: the episode seeds, so another would move every few-shot figure of ``evaluate-style``).
FEW_SHOT_TARGET = "style_models.fidelity.baselines:FewShotLord"


if __name__ == "__main__":
    sys.exit(main())
