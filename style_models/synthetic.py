"""Synthetic joystick users: ``synthetic:<style>[+<style>...]`` and ``synthetic:person=<name>``.

A :class:`SyntheticUser` is the base controller (``style_models.base``)
followed by the stages of its styles (``style_models.styles``); the result
is clamped to ``[-1, 1]^2`` like a real stick and mapped through the chair
profile (:meth:`harness.chair.ChairProfile.from_joystick`)::

    from harness.registry import make_user
    make_user("synthetic:sinusoid")                               # the paper's Eq. 4
    make_user("synthetic:tremor+sinusoid", {"tremor": {"band": [4.0, 4.4]}})
    make_user("synthetic:person=weaver")                          # a named person

Parameters: for one style they may be given flat (``{"amplitude": 0.3}``)
or under the style's name; for several, under each style's name. ``base``
holds the base controller's parameters and ``variation`` the relative
standard deviation of the per-demonstration variation (0 for plain styles,
0.05 for the built-in persons). Every parameter is validated and unknown
keys are errors.
"""

from __future__ import annotations

import copy
import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from harness.errors import ConfigError
from harness.scenario import Scenario
from harness.types import Command, Observation
from style_models.base import BaseConfig, BaseController
from style_models.styles import STYLES, StyleConfig

PREFIX = "synthetic"


@dataclass(frozen=True)
class Person:
    """A named person: styles with their own parameter values and a per-demonstration variation.

    Attributes:
        styles: style names, as in a spec (``("tremor", "slow")``).
        params: parameters keyed by style name, plus ``base``.
        variation: relative standard deviation of the lognormal factor drawn
            at each reset for every varying parameter (``VARY``).
        description: one line for the docs and ``sctest list``.
    """

    styles: tuple[str, ...]
    params: Mapping[str, Any] = field(default_factory=dict)
    variation: float = 0.05
    description: str = ""


#: The built-in persons. Their values are chosen to be told apart from each
#: other (see docs/users.md for the separability figures that show it).
PERSONS: dict[str, Person] = {
    "steady": Person(("none",), {}, 0.05, "no impairment: follows the plan smoothly (the paper's no-style)"),
    "weaver": Person(
        ("sinusoid",), {"sinusoid": {"amplitude": 0.5}}, 0.05, "the paper's sinusoidal weaving (Eq. 4)"
    ),
    "tremor": Person(
        ("tremor",),
        {"tremor": {"amplitude": (0.2, 0.3), "band": (4.0, 4.5)}},
        0.05,
        "a 4-4.5 Hz tremor on both axes, intermittent (Parkinsonian band, below Nyquist at 10 Hz)",
    ),
    "veer": Person(
        ("drift",),
        {"drift": {"bias": -0.3, "passive": 0.2, "correct_at": 0.45, "correction_gain": 2.2}},
        0.05,
        "veers right, corrects late (hemiparesis-like)",
    ),
    "spastic": Person(
        ("spastic",),
        {"spastic": {"burst_rate": 0.8}},
        0.05,
        "lag, overshoot and bursts, worst near the goal (CP-like)",
    ),
    "cautious": Person(("slow",), {}, 0.05, "low gain, a late start, hesitations, stops to turn"),
    "laggy": Person(("laggy",), {"laggy": {"p": 0.8}}, 0.05, "repeats the previous command 80% of the time"),
    "noisy": Person(
        ("noisy",), {"noisy": {"p": 0.15}}, 0.05, "a component replaced at random 15% of the time"
    ),
    "fast_weaver": Person(
        ("sinusoid",), {"sinusoid": {"amplitude": 0.5, "frequency": 0.35}}, 0.05,
        "the weaver's sinusoid at 0.35 Hz: with the weaver, spans the weaving frequencies",
    ),
    "mild_tremor": Person(
        ("tremor",),
        {"tremor": {"amplitude": (0.12, 0.2), "band": (3.0, 3.5), "on_time": 10.0, "off_time": 1.0}},
        0.05,
        "a milder, slower 3-3.5 Hz tremor, nearly always on",
    ),
    "gentle_weaver": Person(
        ("sinusoid",), {"sinusoid": {"amplitude": 0.3}}, 0.05, "the weaver's sinusoid at 60% of its amplitude"
    ),
    "quick_weaver": Person(
        ("sinusoid",), {"sinusoid": {"amplitude": 0.5, "frequency": 0.25}}, 0.05,
        "the weaver's sinusoid at 0.25 Hz instead of 0.16 Hz",
    ),
    "shaky_weaver": Person(
        ("sinusoid", "tremor"),
        {
            "sinusoid": {"amplitude": 0.4},
            "tremor": {"amplitude": (0.12, 0.2), "band": (3.0, 3.5), "on_time": 10.0, "off_time": 1.0},
        },
        0.05,
        "weaving plus a milder, slower 3-3.5 Hz tremor: two styles composed",
    ),
}


#: A training population for the style space (``synthetic:person=pop_...``):
#: variants and compositions of the trained persons' styles, so that the
#: space between them is learnt and a new person can be embedded there. The
#: weaving grid spans amplitudes 0.2-0.6 rad/s and frequencies 0.12-0.35 Hz;
#: the few-shot persons (``gentle_weaver``, ``quick_weaver``,
#: ``shaky_weaver``, ...) lie inside the ranges but are none of these, and no
#: composition here is theirs. Not in :data:`PERSONS`: they are training
#: data, not persons to compare against (docs/style-model.md).
POPULATION: dict[str, Person] = {
    "pop_weave_a20_f20": Person(("sinusoid",), {"sinusoid": {"amplitude": 0.2, "frequency": 0.2}}, 0.05,
                                "weaving, 0.2 rad/s at 0.2 Hz"),
    "pop_weave_a40_f12": Person(("sinusoid",), {"sinusoid": {"amplitude": 0.4, "frequency": 0.12}}, 0.05,
                                "weaving, 0.4 rad/s at 0.12 Hz"),
    "pop_weave_a60_f22": Person(("sinusoid",), {"sinusoid": {"amplitude": 0.6, "frequency": 0.22}}, 0.05,
                                "weaving, 0.6 rad/s at 0.22 Hz"),
    "pop_weave_a35_f30": Person(("sinusoid",), {"sinusoid": {"amplitude": 0.35, "frequency": 0.3}}, 0.05,
                                "weaving, 0.35 rad/s at 0.3 Hz"),
    "pop_weave_a50_f35": Person(("sinusoid",), {"sinusoid": {"amplitude": 0.5, "frequency": 0.35}}, 0.05,
                                "weaving, 0.5 rad/s at 0.35 Hz (fast_weaver)"),
    "pop_tremor_mild": Person(
        ("tremor",),
        {"tremor": {"amplitude": (0.12, 0.2), "band": (3.0, 3.5), "on_time": 10.0, "off_time": 1.0}},
        0.05, "a milder 3-3.5 Hz tremor, nearly always on (mild_tremor)"),
    "pop_tremor_a35_b25": Person(("tremor",), {"tremor": {"amplitude": (0.3, 0.4), "band": (2.5, 3.0)}}, 0.05,
                                 "a strong, slow 2.5-3 Hz tremor"),
    "pop_veer_left": Person(("drift",), {"drift": {"bias": 0.2, "passive": 0.3, "correct_at": 0.35}}, 0.05,
                            "veers left, milder"),
    "pop_laggy_p6": Person(("laggy",), {"laggy": {"p": 0.6}}, 0.05,
                           "repeats the previous command 60% of the time"),
    "pop_cautious_fast": Person(("slow",), {"slow": {"speed_scale": 0.75, "turn_scale": 0.85}}, 0.05,
                                "cautious, less slow"),
    "pop_veer_weave": Person(
        ("sinusoid", "drift"),
        {"sinusoid": {"amplitude": 0.4}, "drift": {"bias": -0.3, "passive": 0.2, "correct_at": 0.45,
                                                  "correction_gain": 2.2}},
        0.05, "veer's drift with weaving: two styles composed"),
    "pop_veer_tremor": Person(
        ("drift", "tremor"),
        {"drift": {"bias": -0.3, "passive": 0.2, "correct_at": 0.45, "correction_gain": 2.2},
         "tremor": {"amplitude": (0.2, 0.3), "band": (4.0, 4.5)}},
        0.05, "veer's drift with tremor's tremor: two styles composed"),
    "pop_cautious_tremor": Person(
        ("slow", "tremor"), {"tremor": {"amplitude": (0.12, 0.2), "band": (4.0, 4.5)}}, 0.05,
        "cautious with a mild 4-4.5 Hz tremor: two styles composed"),
}


def _config_error(e: ValidationError, where: str, model: type[BaseModel]) -> ConfigError:
    err = e.errors(include_url=False)[0]
    loc = ".".join(str(p) for p in err["loc"])
    fields = ", ".join(sorted(model.model_fields)) or "(none)"
    msg = err["msg"].removeprefix("Value error, ")
    value = err.get("input")
    if err["type"] == "extra_forbidden":
        close = difflib.get_close_matches(str(err["loc"][-1]), list(model.model_fields), n=1)
        msg = f"unknown parameter {err['loc'][-1]!r}" + (f"; did you mean {close[0]!r}?" if close else "")
        value = err["loc"][-1]
    return ConfigError(
        f"{msg} (value {value!r}); valid parameters: {fields}",
        path=f"{where}.{loc}" if loc else where,
        value=value,
    )


def _validate(model: type[BaseModel], data: Any, where: str) -> Any:
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(
            f"parameters must be a mapping, got {type(data).__name__}",
            path=where,
            value=data,
            expected=f"keys among {', '.join(sorted(model.model_fields))}",
        )
    try:
        return model.model_validate(dict(data))
    except ValidationError as e:
        raise _config_error(e, where, model) from None


def _merge(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(dict(a))
    for k, v in b.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def parse_styles(text: str, *, where: str = PREFIX) -> tuple[str, ...]:
    """``"tremor+sinusoid"`` -> the style names in stage order; ``none`` alone or dropped."""
    names = [s.strip() for s in text.split("+")]
    for n in names:
        if n not in STYLES:
            close = difflib.get_close_matches(n, list(STYLES), n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ConfigError(
                f"unknown style {n!r}; {hint}known styles: {', '.join(STYLES)}; "
                f"or person=<name> with a name among {', '.join(PERSONS)}",
                path=where,
                value=n,
            )
    if len(set(names)) != len(names):
        raise ConfigError(f"style named twice in {text!r}", path=where, value=text)
    real = [n for n in names if n != "none"]
    order = {n: (STYLES[n][1].order if STYLES[n][1] else 0) for n in real}
    return tuple(sorted(real, key=lambda n: order[n])) or ("none",)


class SyntheticUser:
    """A base controller followed by style stages; see the module docstring.

    Attributes:
        label: the spec after ``synthetic:`` (``"person=weaver"``, ``"tremor+sinusoid"``).
        styles: the style names in stage order.
        base: the base controller's nominal parameters.
        configs: each style's nominal parameters.
        variation: relative per-demonstration variation.
        effective: after :meth:`reset`, the parameters drawn for this episode,
            as a flat ``{"style.param": value}`` dict.
    """

    def __init__(
        self,
        styles: tuple[str, ...],
        configs: Mapping[str, StyleConfig],
        base: BaseConfig,
        *,
        variation: float = 0.0,
        label: str = "",
    ) -> None:
        self.styles = styles
        self.configs = dict(configs)
        self.base = base
        self.variation = float(variation)
        self.label = label or "+".join(styles)
        self.effective: dict[str, float] = {}
        self._ctrl = BaseController(base)
        self._stages: list[Any] = []
        self._offset = np.zeros(2)  # the last step's deflection less the base controller's intent

    def __repr__(self) -> str:
        return f"SyntheticUser({PREFIX}:{self.label})"

    def _vary(self, cfg: BaseModel, rng: np.random.Generator, prefix: str) -> BaseModel:
        """A copy of ``cfg`` with every ``VARY`` field times ``exp(variation * N(0, 1))``."""
        names = getattr(type(cfg), "VARY", ())
        draws = rng.standard_normal(len(names))  # drawn whatever the variation, to keep streams aligned
        upd = {}
        for name, z in zip(names, draws, strict=True):
            v = getattr(cfg, name)
            upd[name] = v * math.exp(self.variation * float(z))
        out = cfg.model_copy(update=upd)
        try:  # keep the drawn values valid (clamp what the factor pushed out of range)
            out = type(cfg).model_validate(out.model_dump())
        except ValidationError:
            out = cfg
        for name in names:
            self.effective[f"{prefix}.{name}"] = float(getattr(out, name))
        return out

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:
        """Draw this episode's parameters and stage streams from ``rng``."""
        self.effective = {}
        base = self._vary(self.base, rng, "base")
        self._ctrl = BaseController(base)  # type: ignore[arg-type]
        self._ctrl.reset(scenario.chair)
        self._offset = np.zeros(2)
        self._stages = []
        for name in self.styles:
            cfg_cls, stage_cls = STYLES[name]
            if stage_cls is None:
                continue
            cfg = self._vary(self.configs[name], rng, name)
            stage = stage_cls(cfg)  # type: ignore[arg-type]
            seed = int(rng.integers(0, 2**63 - 1))
            stage.reset(np.random.default_rng(seed), scenario.dt, scenario.chair.omega_max)
            self._stages.append(stage)
        self._info: dict[str, float] = {}

    def sync_hand(self, stick: np.ndarray) -> None:
        """Put the hand where the stick ``stick`` (2,) is, less this person's style offset of the last step.

        For a shadow demonstrator (``style_models.lord.dagger``): its next
        answer then starts from the stick another driver is holding, with its
        own style (a weave's phase, a tremor) carried on. No effect once it
        has let go at the goal.
        """
        if not self._ctrl.arrived:
            self._ctrl._u = np.clip(np.asarray(stick, dtype=float) - self._offset, -1.0, 1.0)

    def act(self, obs: Observation) -> Command:
        """The joystick command for this step (``info`` holds the deflection ``jx, jy``)."""
        ctx = self._ctrl.step(obs)
        if self._ctrl.arrived:
            u = np.zeros(2)
        else:
            u = ctx.intent.copy()
            for stage in self._stages:
                u = stage.apply(u, ctx)
        jx = min(1.0, max(-1.0, float(u[0])))
        jy = min(1.0, max(-1.0, float(u[1])))
        cmd = obs.profile.from_joystick(jx, jy)
        self._offset = np.array([jx, jy]) - ctx.intent
        info = {"jx": jx, "jy": jy, "intent_x": float(ctx.intent[0]), "intent_y": float(ctx.intent[1])}
        info.update(ctx.extra)
        return Command(cmd.v, cmd.omega, info)


def build_user(
    styles: tuple[str, ...],
    params: Mapping[str, Any] | None,
    *,
    label: str,
    where: str,
    variation: float = 0.0,
) -> SyntheticUser:
    """Validate ``params`` for ``styles`` and build the user."""
    params = dict(params or {})
    real = [s for s in styles if s != "none"]
    if "variation" in params:
        variation = params.pop("variation")
        if not isinstance(variation, int | float) or not 0 <= variation <= 1:
            raise ConfigError(
                "variation must be a number in [0, 1]",
                path=f"{where}.variation",
                value=variation,
                expected="a relative standard deviation such as 0.05",
            )
    base = _validate(BaseConfig, params.pop("base", {}), f"{where}.base")
    nested = {k: params.pop(k) for k in list(params) if k in STYLES}
    if params:
        if len(real) == 1 and not nested:
            nested = {real[0]: params}
        else:
            bad = sorted(params)[0]
            raise ConfigError(
                f"unknown parameter {bad!r}; with styles {'+'.join(styles)} give parameters under "
                f"each style's name, or base / variation",
                path=f"{where}.{bad}",
                value=bad,
                expected=f"keys among {', '.join([*real, 'base', 'variation'])}",
            )
    for k in nested:
        if k not in real:
            raise ConfigError(
                f"parameters for style {k!r}, which this user does not have",
                path=f"{where}.{k}",
                value=k,
                expected=f"keys among {', '.join([*real, 'base', 'variation'])}",
            )
    configs = {s: _validate(STYLES[s][0], nested.get(s, {}), f"{where}.{s}") for s in real}
    return SyntheticUser(styles, configs, base, variation=float(variation), label=label)


def make_synthetic(rest: str, params: Mapping[str, Any] | None = None) -> SyntheticUser:
    """The registry's factory for ``synthetic:<rest>`` (see the module docstring).

    Raises:
        ConfigError: an unknown style or person, or parameters that do not validate.
    """
    where = f"{PREFIX}:{rest}"
    if rest.startswith("person="):
        name = rest.partition("=")[2]
        known = {**PERSONS, **POPULATION}
        if name not in known:
            close = difflib.get_close_matches(name, list(known), n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ConfigError(
                f"unknown person {name!r}; {hint}known persons: {', '.join(PERSONS)}; "
                f"training population: {', '.join(POPULATION)}",
                path=where,
                value=name,
            )
        p = known[name]
        merged = _merge(p.params, params or {})
        return build_user(p.styles, merged, label=rest, where=where, variation=p.variation)
    styles = parse_styles(rest, where=where)
    return build_user(styles, params, label=rest, where=where)


def known_specs() -> list[str]:
    """Every built-in spec: each style alone and each person."""
    return [f"{PREFIX}:{s}" for s in STYLES] + [f"{PREFIX}:person={p}" for p in PERSONS]
