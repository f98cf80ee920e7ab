"""LORD users in the loop: ``lord:<person>``, ``lord:demos=PATH`` and ``lord-paper:<person>``.

    make_user("lord:weaver")                                  # a trained person, shipped model
    make_user("lord:weaver", {"model": "models/lord"})        # ... of another model
    make_user("lord:demos=data/p07", {"k": 3})                # a new person from 3 demonstrations
    make_user("lord:demos=data/p07", {"method": "optimise"})  # ... by their code alone
    make_user("lord:demos=data/p07", {"method": "encoder"})   # ... by the style encoder's mean
    make_user("lord-paper:weaver")                            # the paper's form (next pose -> command)

:class:`LordUser` is the driver: the person's style code plus what the user
sees (``style_models.lord.features``) give a distribution over the next deflection of
each stick axis, sampled with the episode's generator (both axes' class from
one uniform with ``joint_hold``; never below the person's lowest speed
deflection with ``speed_floor``: a trained person's from the card, a new
person's from its K demonstrations). A new person (``lord:demos``) has a
code fitted to their K demonstrations and, by default (``method: adapt``),
the driver's output layer refitted to them under that code
(:func:`adapt_head`): a code alone cannot ask the shared driver for a style
it never saw, such as a weave with a tremor. :class:`PaperUser`
keeps the paper's form: the Stage-2 encoders and the generator reconstruct
the window whose last pose is the prediction; the predicted next pose is
turned into ``(v, omega)``. Both keep the history they need (at rest at the
start pose before the first step), clamp to the chair's limits and never
emit a NaN: a non-finite input or output stops the chair, and
``Command.info`` says why (``lord_fault`` = 1 and ``lord_reason``).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from harness.errors import ConfigError, DataError
from harness.scenario import Scenario
from harness.types import Command, Observation
from style_models.base import clearance
from style_models.lord import features as F
from style_models.lord import head

DEFAULT_MODEL = Path(__file__).resolve().parent.parent / "pretrained"
#: Default weight of the few-shot code's pull toward the trained codes (``embed_demos``; docs/style-model.md).
PRIOR = 1.0
#: The number of demonstrations at which the pull has the weight ``prior``; with ``n`` it has
#: ``prior * PRIOR_K / n`` (:func:`prior_weight`).
PRIOR_K = 3
#: A new person's own head (:func:`adapt_head`): Adam's rate, the full-batch steps, and the weight of the pull
#: of the head's weights toward the model's (a sum of squares).
ADAPT_LR = 3e-4
ADAPT_STEPS = 600
ADAPT_L2 = 0.1

_MODELS: dict[tuple[Any, ...], tuple[Any, dict[str, Any]]] = {}
_CODES: dict[tuple[Any, ...], np.ndarray] = {}


def load_cached(path: str | Path | None) -> tuple[Any, dict[str, Any]]:
    """The model in ``path`` (default: the shipped one), loaded once per process and file version.

    The version is the weights' and the card's (``sctest train lord --evaluate-only --set
    joint_hold=true`` changes the card alone).
    """
    from style_models.lord.checkpoint import CARD, WEIGHTS, load_model

    p = Path(path) if path else DEFAULT_MODEL
    if not (p / WEIGHTS).exists() and p == DEFAULT_MODEL:
        raise DataError(f"{p}: the shipped LORD model is missing; train it with `make lord-model` "
                        "(see docs/style-model.md) or pass model=DIR")
    key = (str(p.resolve()), *((p / f).stat().st_mtime if (p / f).exists() else 0.0 for f in (WEIGHTS, CARD)))
    if key not in _MODELS:
        import torch

        torch.set_num_threads(1)  # a control step is tiny: threads only add overhead
        _MODELS[key] = load_model(p)
    return _MODELS[key]


class LordParams(BaseModel):
    """Parameters of a LORD user."""

    model_config = ConfigDict(extra="forbid")

    model: str | None = Field(None, description="model directory (default: style_models/pretrained)")
    k: int = Field(3, ge=1, description="demonstrations used for a new person (lord:demos=...)")
    method: Literal["adapt", "optimise", "encoder"] = Field(
        "adapt", description="new person: the code optimised against the demonstrations and the driver's "
        "output layer refitted to them (adapt), the code alone (optimise), or the style encoder's mean over "
        "their windows (encoder)")
    label: str | None = Field(None, description="which person of a multi-person demonstrations directory")
    steps: int = Field(300, ge=1, description="optimisation steps for a new person's code")
    adapt_steps: int = Field(ADAPT_STEPS, ge=1, description="full-batch steps of a new person's own output "
                             "layer (method adapt)")
    prior: float = Field(PRIOR, ge=0, description="weight of the pull of a new person's optimised code "
                         "toward the nearest trained persons' codes at K = 3 demonstrations (0: none); "
                         "with K it is prior x 3 / K, so more demonstrations pull less")
    temperature: float = Field(1.0, gt=0, description="sampling temperature of the driver's head")
    joint_hold: bool | None = Field(None, description="draw both stick axes' release / hold / move class "
                                    "from one uniform (LordConfig.joint_hold); default: as the model's card")
    speed_floor: bool | float | None = Field(
        None, ge=-1.0, le=1.0, description="never push the speed axis below the lowest the person's "
        "demonstrations show (true; LordConfig.speed_floor), below this deflection (a number in [-1, 1]: "
        "for recordings whose stick jitters around its centre), or anywhere (false); default: as the "
        "model's card")


def _params(params: Mapping[str, Any] | None, where: str) -> LordParams:
    try:
        return LordParams.model_validate(dict(params or {}))
    except ValidationError as e:
        err = e.errors(include_url=False)[0]
        loc = ".".join(str(p) for p in err["loc"])
        raise ConfigError(f"{err['msg']} (value {err.get('input')!r}); valid parameters: "
                          f"{', '.join(LordParams.model_fields)}", path=f"{where}.{loc}",
                          value=err.get("input")) from None


def first_k(demos: Any, k: int) -> Any:
    """The ``k`` demonstrations a new person's code is found from: the first ``k`` of its train split.

    Held-out (``test``) recordings are kept out, so that a check against them
    (``sctest check-person``) compares with recordings the code never saw.

    Raises:
        ConfigError: ``k`` larger than the train split.
    """
    train = np.flatnonzero(demos.split == "train")
    if len(train) < k:
        raise ConfigError(
            f"k = {k} demonstrations asked for, the person has {len(train)} train recording(s) (and "
            f"{len(demos) - len(train)} held out, which a new person's code is never fitted on)",
            path="k", value=k, expected=f"k <= {len(train)}, e.g. {{k: {len(train)}}}",
        )
    return demos.select(np.isin(np.arange(len(demos)), train[:k]))


def speed_floor(demos: Any) -> float:
    """The lowest speed deflection (stick axis 0) in ``demos``: 0 for a person who never backs up."""
    return float(np.min(demos.arrays["joystick"][:, 0]))


def speed_floors(demos: Any, persons: list[str]) -> dict[str, float]:
    """The card's ``speed_floor``: each of ``persons``' :func:`speed_floor` over its training split.

    Over all its episodes when none is in the split.
    """
    out = {}
    for p in persons:
        mine = demos.label == p
        train = mine & (demos.split == "train")
        out[p] = speed_floor(demos.select(train if train.any() else mine))
    return out


def card_floor(card: dict[str, Any], person: str, where: str) -> float:
    """A trained person's speed floor from the model card, a clear error when the card has none."""
    r = (card.get("speed_floor") or {}).get(person)
    if r is None:
        raise ConfigError(f"the model card has no speed floor of {person!r} (a card made before "
                          "speed_floor existed): add it with `sctest train lord --demos DIR --out MODEL "
                          "--evaluate-only` on the model's dataset, or set speed_floor: false",
                          path=f"{where}.speed_floor", value=True)
    return float(r)


def prior_weight(prior: float, n: int) -> float:
    """The weight of a new code's pull toward the trained codes, fitted on ``n`` demonstrations.

    ``prior`` at :data:`PRIOR_K` demonstrations (exactly: the documented K = 3 codes are those of
    before session 16), ``prior * PRIOR_K / n`` otherwise: the fit's reconstruction and likelihood
    are means over the demonstrations, so a fixed pull would count as much against ten of them as
    against one, where a posterior's prior counts less the more data there is.
    """
    return float(prior) if n == PRIOR_K else float(prior) * PRIOR_K / n


def person_code(model: Any, card: dict[str, Any], person: str, where: str) -> np.ndarray:
    """The Stage-1 code of a trained person, (style_dim,)."""
    persons = card["persons"]
    if person not in persons:
        close = difflib.get_close_matches(person, persons, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ConfigError(f"unknown person {person!r}; {hint}this model knows {', '.join(persons)}; "
                          "or demos=PATH for a new person", path=where, value=person)
    return model.styles[persons.index(person)].detach().numpy().copy()


class _History:
    """The last ``n`` steps as the features need them (at rest at the start before step 0).

    ``pose`` (n, 3), ``vel`` (n, 2), ``joy`` (n, 2) and ``plan`` (n, 10, 2),
    oldest first: arrays shifted in place at each step (stacking ``n`` rows
    anew at every step cost ~0.05 ms of a ~0.6 ms control step).
    """

    def __init__(self, n: int) -> None:
        self.n = n
        self.pose = np.zeros((n, 3))
        self.vel = np.zeros((n, 2))
        self.joy = np.zeros((n, 2))
        self.plan = np.zeros((n, 0, 2))
        self.started = False
        self.last_joy = np.zeros(2)

    def push(self, obs: Observation) -> None:
        pose = np.array(obs.pose, dtype=float)
        plan = np.asarray(obs.plan, dtype=float)
        if not self.started:
            self.pose[:] = pose
            self.vel[:] = 0.0
            self.joy[:] = 0.0
            self.plan = np.repeat(plan[None], self.n, axis=0)
            self.started = True
        else:  # keep theta continuous, as the recorder unwraps it
            prev = self.pose[-1, 2]
            pose[2] = prev + (pose[2] - prev + math.pi) % (2 * math.pi) - math.pi
            for a in (self.pose, self.vel, self.joy, self.plan):
                a[:-1] = a[1:]
        self.pose[-1] = pose
        self.vel[-1] = obs.velocity
        self.joy[-1] = self.last_joy
        self.plan[-1] = plan

    def batch(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``pose, vel, joy, plan`` with a leading batch axis of 1 (views, not copies)."""
        return self.pose[None], self.vel[None], self.joy[None], self.plan[None]


def _stop(reason: str) -> Command:
    return Command(0.0, 0.0, {"jx": 0.0, "jy": 0.0, "lord_fault": 1.0, "lord_reason": reason})


def _finite(*arrays: np.ndarray) -> bool:
    return all(np.isfinite(a).all() for a in arrays)


class _StepInput:
    """A control step's driver input, standardised and joined with the code in numpy, into one buffer.

    The bits of ``norm_driver`` and ``torch.cat`` (elementwise float32 ``-`` and ``/`` round alike in numpy
    and torch; tested), without three torch calls a step.
    """

    def __init__(self, model: Any, style: Any) -> None:
        import torch

        self.mu = model.drv_mu.numpy()
        self.sd = model.drv_sd.numpy()
        n = self.mu.shape[0]
        self.buf = np.empty((1, n + style.shape[-1]), np.float32)
        self.buf[:, n:] = style.numpy()
        self.x = self.buf[:, :n]
        self.tensor = torch.from_numpy(self.buf)

    def __call__(self, x: np.ndarray) -> Any:
        np.subtract(x, self.mu, out=self.x)
        np.divide(self.x, self.sd, out=self.x)
        return self.tensor


class LordUser:
    """The driver with a style code (see the module docstring).

    Attributes:
        code: (style_dim,) the style code.
        head: ``(weight, bias)`` of its own output layer (a new person's, :func:`adapt_head`), or None:
            the model's.
        label: what it imitates (``weaver``, ``demos=data/p07``).
        faults: ``(step, reason)`` of every step where it stopped the chair.
    """

    def __init__(self, model: Any, card: dict[str, Any], code: np.ndarray, *, label: str = "",
                 temperature: float = 1.0, joint_hold: bool | None = None,
                 speed_floor: float | None = None, head: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        import torch

        self.model = model
        self.card = card
        self.cfg = model.cfg
        self.code = np.asarray(code, dtype=np.float32)
        self.head = None if head is None else tuple(np.array(a, np.float32) for a in head)  # its own copy
        if head is not None:
            if self.cfg.hand_rows:
                raise ValueError("a user's own head needs a one-trunk driver (this model has hand_rows)")
            want = (tuple(model.driver.head.weight.shape), tuple(model.driver.head.bias.shape))
            if tuple(a.shape for a in self.head) != want:
                got = [a.shape for a in self.head]
                raise ValueError(f"a head of shapes {got} for a driver whose head is {list(want)}")
        self._head = None if head is None else tuple(torch.from_numpy(a) for a in self.head)
        self.label = label
        self.temperature = float(temperature)
        self.joint_hold = bool(self.cfg.joint_hold if joint_hold is None else joint_hold)
        #: the lowest speed deflection it draws (None: the stick's own -1)
        self.speed_floor = None if speed_floor is None else float(speed_floor)
        self._style = torch.from_numpy(self.code)[None]
        self._consts: Any = None  # Driver.constants of the code, made at the first step of an episode
        self._step_in: _StepInput | None = None
        self.faults: list[tuple[int, str]] = []
        self.rng = np.random.default_rng(0)
        self._hist = _History(self.cfg.history)

    def __repr__(self) -> str:
        return f"LordUser(lord:{self.label})"

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:
        """Forget the history; draws come from ``rng``."""
        self.rng = rng
        self.faults = []
        self._hist = _History(self.cfg.history)
        self._consts = None  # the weights may have changed between episodes (a closed-loop round)

    def features(self, obs: Observation) -> np.ndarray:
        """Push ``obs`` into the history and return the driver input (1, width)."""
        h = self._hist
        h.push(obs)
        c = self.cfg
        return F.driver_features(
            *h.batch(), np.asarray(obs.preview, dtype=float)[None], np.asarray(obs.goal, dtype=float)[None],
            F.clearance_input(clearance(obs)[None], 1, c.clearance_optional) if c.clearance else None,
        )

    def constants(self, style: Any, frozen: bool = False) -> Any:
        """``model.drive_constants`` of ``style`` (B or 1, style_dim), with this user's own head if any."""
        consts = self.model.drive_constants(style, frozen=frozen)
        if self._head is None:
            return consts
        code, mods, weights = consts
        return code, mods, [*weights[:-1], self._head]

    def outputs(self, x: np.ndarray, style: Any = None) -> np.ndarray:
        """The head's raw outputs (B, 2, 2 + 3 M) for driver inputs (B, width) (``style_models.lord.head``)."""
        import torch

        if style is None and len(x) == 1:  # a control step: the code's constants once per episode
            with torch.inference_mode():
                if self._consts is None:
                    self._consts = self.constants(self._style, frozen=True)
                    self._step_in = _StepInput(self.model, self._consts[0])
                return self.model.driver.step(self._step_in(x), self._consts).numpy().astype(np.float64)
        with torch.no_grad():
            s = self._style if style is None else style
            xn = self.model.norm_driver(torch.from_numpy(x))  # model.drive's path, with this user's head
            return self.model.driver.run(xn, self.constants(s.expand(len(x), -1))).double().numpy()

    def act(self, obs: Observation) -> Command:
        """Sample this step's deflection and return the command (``info``: ``jx, jy``)."""
        return self.step(obs)[0]

    def step(self, obs: Observation) -> tuple[Command, np.ndarray | None]:
        """:meth:`act`, and the driver input it used (1, width); ``None`` for a non-finite observation."""
        if not _finite(obs.pose, obs.velocity, obs.plan, obs.preview, obs.goal):
            return self._fault(obs, "non-finite observation"), None
        x = self.features(obs)
        out = self.outputs(x)[0]
        if not _finite(out):
            return self._fault(obs, "non-finite network output"), x
        j = head.sample(out, self._hist.last_joy, self.rng, self.cfg.components, self.temperature,
                        self.cfg.sigma_min, self.joint_hold, self.speed_floor)
        return self._command(obs, j), x

    def _command(self, obs: Observation, j: np.ndarray) -> Command:
        if not _finite(j):
            return self._fault(obs, "non-finite command")
        self._hist.last_joy = j.copy()
        cmd = obs.profile.clamp(obs.profile.from_joystick(float(j[0]), float(j[1])))
        return Command(cmd.v, cmd.omega, {"jx": float(j[0]), "jy": float(j[1])})

    def _fault(self, obs: Observation, reason: str) -> Command:
        self.faults.append((int(obs.step), reason))
        self._hist.last_joy = np.zeros(2)
        return _stop(reason)


class PaperUser(LordUser):
    """The paper's form: reconstruct the window, take its last pose, turn it into ``(v, omega)``."""

    def __init__(self, model: Any, card: dict[str, Any], code: np.ndarray, *, label: str = "") -> None:
        super().__init__(model, card, code, label=label)
        self._hist = _History(self.cfg.window)

    def __repr__(self) -> str:
        return f"PaperUser(lord-paper:{self.label})"

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:
        """Forget the history."""
        super().reset(scenario, rng)
        self._hist = _History(self.cfg.window)

    def predict_pose(self, obs: Observation) -> np.ndarray:
        """The predicted next pose in the current pose's frame: ``dx, dy, dtheta``."""
        import torch

        h = self._hist
        h.push(obs)
        # dataset layout over frames k-X+2 .. k+1: frame j holds pose j, the plan seen at pose j-1
        # and the deflection of step j-1; the last frame's pose and deflection are masked
        pose = np.concatenate([h.pose[1:], h.pose[-1:]])
        plan = h.plan
        joy = np.concatenate([h.joy[1:], np.zeros((1, 2))])
        w = F.paper_window(pose[None], plan[None], joy[None])
        m = self.model
        with torch.no_grad():
            wn = m.masked(m.norm_window(torch.from_numpy(w)))
            content = m.content_encoder(wn)
            rec = m.generator(self._style, content) * m.win_sd + m.win_mu
        last = rec[0, -1, :4].numpy().astype(float)
        return np.array([last[0], last[1], math.atan2(last[3], last[2])])

    def act(self, obs: Observation) -> Command:
        """Predict the next pose and command what reaches it in one control period."""
        if not _finite(obs.pose, obs.velocity, obs.plan, obs.preview, obs.goal):
            return self._fault(obs, "non-finite observation")
        dx, dy, dth = self.predict_pose(obs)
        if not _finite(np.array([dx, dy, dth])):
            return self._fault(obs, "non-finite network output")
        dt = float(obs.dt)
        # the arc through the predicted point: chord length and heading change
        chord = math.hypot(dx, dy)
        arc = chord if abs(dth) < 1e-6 else chord * (dth / 2) / math.sin(dth / 2)
        v = math.copysign(arc, dx) / dt if chord > 1e-9 else 0.0
        prof = obs.profile
        j = np.array(_joystick(v, dth / dt, prof))
        return self._command(obs, j)


def _joystick(v: float, omega: float, prof: Any) -> tuple[float, float]:
    from style_models.recording import command_to_joystick

    return command_to_joystick(v, omega, prof.v_max, prof.v_min, prof.omega_max)


# --------------------------------------------------------------------------- new persons


def code_pull(code: Any, styles: Any, scale: float, halves: Any = None) -> Any:
    """How near a code (style_dim,) lies to the trained codes (P, style_dim): ``logsumexp(-d2)`` (a tensor).

    ``d2`` the squared distance to each trained code over ``scale``. With
    ``halves`` (a path and a hand: two 0/1 masks) the sum of that over
    each half on its own, so that one person's path with another's hand is
    as near as either person (``embed_demos``' pull).
    """
    import torch

    sq = (code[None] - styles) ** 2
    parts = (sq,) if halves is None else tuple(sq * m for m in halves)
    return sum(torch.logsumexp(-p.sum(1) / scale, 0) for p in parts)


def embed_demos(model: Any, card: dict[str, Any], demos: Any, *, k: int = 3, method: str = "optimise",
                steps: int = 300, seed: int = 0, prior: float = PRIOR) -> np.ndarray:
    """A style code (style_dim,) for the person of ``demos`` from ``k`` of their demonstrations.

    ``encoder``: the mean of the style encoder over their windows (the code
    encoder's, when the model has one: ``code_encoder_epochs``).
    ``optimise``: starting there, the code that best explains the
    demonstrations with every network frozen: the generator's reconstruction
    of their windows (Eq. 1, with content codes fitted alongside, started at
    the content encoder's) plus the driver's likelihood of their commands,
    plus :func:`prior_weight` (``prior`` at 3 demonstrations) times a soft
    distance to the trained persons' codes (``-logsumexp(-d2)``, ``d2`` the
    squared distance to each code in units of the codes' spread per
    dimension): it keeps a style the model cannot compose from wandering out
    of the region its driver was trained on, and weighs less the more
    demonstrations there are (the fit's terms are means over them). With a
    path and a hand (``hand_rows``, ``nets.ComposedDriver``) each half of the
    code is pulled toward the trained codes' halves on its own, so that the
    path of one person and the hand of another is no farther than either.
    """
    import torch

    from style_models.lord.features import driver_samples, style_windows

    cfg = model.cfg
    sub = first_k(demos, k)
    pull = prior_weight(prior, len(sub))
    w = sub.windows(cfg.window, cfg.stride, form="canonical", pad=cfg.window - 1)
    if len(w) == 0:
        raise DataError(f"no window of {cfg.window} frames in the {k} demonstrations")
    with torch.no_grad():
        wins = model.norm_window(torch.from_numpy(style_windows(w, np.arange(len(w)))))
        masked = model.masked(wins)
        pooled = model.encode_style(masked).mean(0)
    if method == "encoder":
        return pooled.numpy().copy()
    dw = sub.windows(cfg.history + 1, 1, form="paper", pad=cfg.history)
    x, prev, target = driver_samples(dw, clearance=cfg.clearance, optional=cfg.clearance_optional)
    xs = model.norm_driver(torch.from_numpy(x))
    tt, pt = torch.from_numpy(target), torch.from_numpy(prev)
    g = torch.Generator().manual_seed(seed)
    code = torch.nn.Parameter(pooled.clone())
    with torch.no_grad():
        content0 = model.content_encoder(masked)
    content = torch.nn.Parameter(content0.clone())
    opt = torch.optim.Adam([{"params": [code], "lr": 0.05}, {"params": [content], "lr": 0.05}])
    styles = model.styles.detach()
    scale = float(styles.std()) ** 2 * styles.shape[1]
    halves = (model.driver.path_mask, model.driver.hand_mask) if cfg.hand_rows else None
    for p in model.parameters():
        p.requires_grad_(False)
    try:
        for _ in range(steps):
            i = torch.randint(0, len(wins), (min(256, len(wins)),), generator=g)
            j = torch.randint(0, len(xs), (min(512, len(xs)),), generator=g)
            rec = torch.nn.functional.mse_loss(model.generator(code.expand(len(i), -1), content[i]), wins[i])
            out = model.drive(xs[j], code.expand(len(j), -1))
            nll = head.nll(out, tt[j], pt[j], cfg.components, cfg.sigma_min).mean()
            loss = rec + nll + cfg.content_l2 * (content[i] ** 2).sum(1).mean()
            if pull:
                loss = loss - pull * code_pull(code, styles, scale, halves)
            opt.zero_grad()
            loss.backward()
            opt.step()
    finally:
        for p in model.parameters():
            p.requires_grad_(True)
    return code.detach().numpy().copy()


def adapt_head(model: Any, code: np.ndarray, demos: Any, *, k: int = 3, steps: int = ADAPT_STEPS,
               lr: float = ADAPT_LR, l2: float = ADAPT_L2) -> tuple[np.ndarray, np.ndarray]:
    """A new person's own output layer of the driver: ``(weight, bias)``, fitted to ``k`` demonstrations.

    The driver's last linear layer (what turns its hidden features into the
    head's mixture, hold and release; 13 k of its 0.4 M weights) refitted,
    under the person's ``code`` and with every other weight frozen, to the
    likelihood of the commands of the first ``k`` demonstrations
    (:func:`first_k`), plus ``l2`` times the squared distance of the weights
    from the model's: full-batch Adam at ``lr`` for ``steps`` steps, keeping
    the step of the lowest loss (deterministic: no draw). A code moves the
    shared driver only along what it learned from the trained persons, so a
    style they never showed together (a weave with a tremor) has no code; the
    person's own head can add it (docs/style-model-experiments.md, "A head of
    their own"). A model with a path and a hand (``hand_rows``) has no single
    head: :class:`ConfigError`.
    """
    import torch

    from style_models.lord.features import driver_samples

    cfg = model.cfg
    if cfg.hand_rows:
        raise ConfigError("method adapt needs a one-trunk driver; this model has a path and a hand "
                          f"(hand_rows {cfg.hand_rows}): use method=optimise", path="method", value="adapt")
    sub = first_k(demos, k)
    dw = sub.windows(cfg.history + 1, 1, form="paper", pad=cfg.history)
    x, prev, target = driver_samples(dw, clearance=cfg.clearance, optional=cfg.clearance_optional)
    if len(x) == 0:
        raise DataError(f"no driver sample in the {k} demonstrations")
    tt, pt = torch.from_numpy(target), torch.from_numpy(prev)
    with torch.no_grad():
        style = torch.from_numpy(np.asarray(code, np.float32))[None].expand(len(x), -1)
        consts = model.drive_constants(style, frozen=True)
        xs = torch.cat([model.norm_driver(torch.from_numpy(x)), consts[0]], dim=-1)
        h = model.driver.hidden(xs, consts)
        w0, b0 = (t.detach().clone() for t in consts[2][-1])
    w, b = torch.nn.Parameter(w0.clone()), torch.nn.Parameter(b0.clone())
    opt = torch.optim.Adam([w, b], lr=lr)
    nc = model.driver.nc
    best, keep = math.inf, (w0, b0)
    for i in range(steps + 1):
        out = torch.nn.functional.linear(h, w, b).view(-1, 2, nc)
        nll = head.nll(out, tt, pt, cfg.components, cfg.sigma_min).mean()
        loss = nll + l2 * (((w - w0) ** 2).sum() + ((b - b0) ** 2).sum())
        value = float(loss.detach())
        if value < best:
            best, keep = value, (w.detach().clone(), b.detach().clone())
        if i == steps:
            break
        opt.zero_grad()
        loss.backward()
        opt.step()
    return keep[0].numpy().copy(), keep[1].numpy().copy()


#: The files whose code ``embed_demos`` runs besides its own: the networks, the head, the driver's and the
#: windows' features (an edit there can move a code's last bits, as the driver's restructuring of
#: 2026-12-17 did by up to 4e-5).
EMBED_FILES = ("lord/nets.py", "lord/head.py", "lord/features.py", "windows.py")


def _source_digest(fns: tuple[Any, ...], files: tuple[str, ...] = ()) -> str:
    import hashlib
    import inspect

    h = hashlib.sha256()
    for fn in fns:
        h.update(inspect.getsource(fn).encode())
    root = Path(__file__).resolve().parent.parent
    for f in files:
        h.update((root / f).read_bytes())
    return h.hexdigest()[:16]


#: The functions of this file ``embed_demos`` runs (itself included).
EMBED_FUNCTIONS = (embed_demos, first_k, prior_weight)
#: Part of a cached code's key (``codecache``): an edit of :data:`EMBED_FUNCTIONS` or of :data:`EMBED_FILES`
#: never gets an old code.
EMBED_SOURCE = _source_digest(EMBED_FUNCTIONS, EMBED_FILES)
#: The same for a new person's own head (:func:`adapt_head`; its key has :data:`EMBED_SOURCE` too, for the
#: code it is fitted under, and the values of :data:`ADAPT_LR` and :data:`ADAPT_L2`).
ADAPT_SOURCE = _source_digest((adapt_head, first_k), EMBED_FILES)


# --------------------------------------------------------------------------- registry factories


def _floor(asked: bool | float, measured: Any) -> float | None:
    """A user's speed floor: none (False), its person's (True: ``measured()``) or its own (a number)."""
    if isinstance(asked, bool):
        return measured() if asked else None
    return float(asked)


def _new_code(model: Any, card: dict[str, Any], model_dir: Path, path: str, demos: Any, p: LordParams,
              method: str) -> np.ndarray:
    """A new person's code by ``method`` (``optimise`` or ``encoder``), once a process (the disk cache)."""
    key = (id(model), str(Path(path).resolve()), demos.content_hash(), p.k, method, p.steps, p.prior)
    if key not in _CODES:
        from style_models.lord import codecache
        from style_models.lord.checkpoint import WEIGHTS

        settings = {"k": p.k, "method": method, "steps": p.steps, "prior": p.prior}
        disk_key = codecache.code_key(model_dir / WEIGHTS, key[2], **settings, embed_source=EMBED_SOURCE)
        _CODES[key] = codecache.cached_code(
            disk_key, model.cfg.style_dim, lambda: embed_demos(model, card, demos, **settings))
    return _CODES[key]


def _new_head(model: Any, model_dir: Path, path: str, demos: Any, p: LordParams,
              code: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A new person's own output layer (:func:`adapt_head`) under ``code``, once a process (disk cache)."""
    key = (id(model), str(Path(path).resolve()), demos.content_hash(), p.k, "adapt", p.steps, p.prior,
           p.adapt_steps)
    if key not in _CODES:
        from style_models.lord import codecache
        from style_models.lord.checkpoint import WEIGHTS

        w = model.driver.head.weight
        settings = {"k": p.k, "method": "adapt", "steps": p.steps, "prior": p.prior,
                    "adapt_steps": p.adapt_steps, "adapt_lr": ADAPT_LR, "adapt_l2": ADAPT_L2}
        disk_key = codecache.code_key(model_dir / WEIGHTS, key[2], **settings, embed_source=EMBED_SOURCE,
                                      adapt_source=ADAPT_SOURCE)

        def compute() -> np.ndarray:
            hw, hb = adapt_head(model, code, demos, k=p.k, steps=p.adapt_steps)
            return np.concatenate([hw.ravel(), hb])

        _CODES[key] = codecache.cached_code(disk_key, w.numel() + w.shape[0], compute)
    flat = _CODES[key]
    n = model.driver.head.weight.numel()
    return flat[:n].reshape(model.driver.head.weight.shape), flat[n:]


def make_lord(rest: str, params: Mapping[str, Any] | None = None) -> LordUser:
    """The registry's factory for ``lord:<person>`` and ``lord:demos=PATH``."""
    where = f"lord:{rest}"
    p = _params(params, where)
    model, card = load_cached(p.model)
    floored = model.cfg.speed_floor if p.speed_floor is None else p.speed_floor
    if rest.startswith("demos="):
        from style_models.demos import Demonstrations

        path = rest.partition("=")[2]
        demos = Demonstrations.load(path)
        labels = demos.labels
        label = p.label
        if label is None:
            if len(labels) > 1:
                raise ConfigError(f"{path} holds {len(labels)} persons ({', '.join(labels)}); say which with "
                                  "label=<name>", path=f"{where}.label")
            label = labels[0]
        elif label not in labels:
            raise ConfigError(f"no person {label!r} in {path} (it holds {', '.join(labels)})",
                              path=f"{where}.label", value=label)
        demos = demos.select(demos.label == label)
        if p.method == "adapt" and model.cfg.hand_rows and "method" not in p.model_fields_set:
            p = p.model_copy(update={"method": "optimise"})  # no single head to refit: the code alone
        if p.method == "adapt" and model.cfg.hand_rows:
            raise ConfigError(f"method adapt needs a one-trunk driver; the model {p.model or DEFAULT_MODEL} "
                              f"has a path and a hand (hand_rows {model.cfg.hand_rows}): use method=optimise",
                              path=f"{where}.method", value="adapt")
        weights = Path(p.model or DEFAULT_MODEL)
        by = "encoder" if p.method == "encoder" else "optimise"
        code = _new_code(model, card, weights, path, demos, p, by)
        own = _new_head(model, weights, path, demos, p, code) if p.method == "adapt" else None
        floor = _floor(floored, lambda: speed_floor(first_k(demos, p.k)))
        return LordUser(model, card, code, label=rest, temperature=p.temperature,
                        joint_hold=p.joint_hold, speed_floor=floor, head=own)
    floor = _floor(floored, lambda: card_floor(card, rest, where) if rest in card["persons"] else None)
    return LordUser(model, card, person_code(model, card, rest, where), label=rest, temperature=p.temperature,
                    joint_hold=p.joint_hold, speed_floor=floor)


def make_lord_paper(rest: str, params: Mapping[str, Any] | None = None) -> PaperUser:
    """The registry's factory for ``lord-paper:<person>``."""
    where = f"lord-paper:{rest}"
    p = _params(params, where)
    if rest.startswith("demos="):
        raise ConfigError("lord-paper takes a trained person; use lord:demos=PATH for a new one", path=where)
    model, card = load_cached(p.model)
    return PaperUser(model, card, person_code(model, card, rest, where), label=rest)


# --------------------------------------------------------------------------- a new person under a fixed name


class FewShotConfig(BaseModel):
    """Parameters of :class:`FewShotLord`."""

    model_config = ConfigDict(extra="forbid")

    model: str = Field(description="LORD model directory")
    demos: str = Field(description="demonstrations of the new person (directory)")
    k: int = Field(3, ge=1, description="demonstrations used")
    method: Literal["adapt", "optimise", "encoder"] | None = Field(
        None, description="how the new person is found (LordParams.method; default: as lord:demos)")


class FewShotLord:
    """``lord:demos=PATH`` under a fixed name, so the episode seeds do not depend on where PATH lies.

    The harness mixes a user's *name* into its episode seeds; the evaluations
    write the K demonstrations under their output directory (the model's, for
    the card), so naming the user ``lord:demos=OUT/...`` would make the
    numbers depend on where the model or the report lies.
    This wrapper builds the same :class:`LordUser` through the registry and
    forwards to it. ``evaluate-style`` names it
    ``style_models.fidelity.baselines:FewShotLord``, the model card
    :data:`FEW_SHOT_TARGET`.
    """

    Config = FewShotConfig

    def __init__(self, config: FewShotConfig) -> None:
        from harness.registry import make_user

        params: dict[str, Any] = {"model": config.model, "k": config.k}
        if config.method is not None:
            params["method"] = config.method
        self.user = make_user(f"lord:demos={config.demos}", params)
        self.code = self.user.code
        self.faults = self.user.faults

    def __repr__(self) -> str:
        return f"FewShotLord({self.user!r})"

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:
        """Forward."""
        self.user.reset(scenario, rng)
        self.faults = self.user.faults

    def act(self, obs: Observation) -> Command:
        """Forward."""
        return self.user.act(obs)


#: The model card's few-shot users (``style_models.lord.evaluate``).
FEW_SHOT_TARGET = "style_models.lord.user:FewShotLord"
