"""Suite files: scenarios x users x arbiters x seeds, validated like scenarios.

A suite names what to test and the runner (:mod:`harness.batch`) takes the
product of its lists::

    name: nightly
    scenarios: [../corridor.yaml, ../doorway.yaml, "../*_room.yaml"]
    users:
      - planner
      - {name: synthetic:tremor, params: {amplitude: 0.3}, label: tremor-strong}
      - lord:alice
      - lord:demos=demos/bob.npz
    arbiters:
      - passthrough
      - {name: cbf_qp, params: {gamma: 2.0}}
    seeds: [0, 1]
    repetitions: 5
    filters:
      tags: [starter]
      exclude: [{scenario: pedestrian_*, arbiter: passthrough}]
    override: {time_limit: 30}
    timeout: 120
    criteria:
      - {rate: collision, bound: upper, max: 0.05}

Paths (scenarios, ``lord:demos=PATH``) are relative to the suite file. Every
block forbids unknown keys; an error names the file, the line, the YAML path
and what would be valid, as for scenarios.
"""

from __future__ import annotations

import fnmatch
import glob
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from harness.errors import ConfigError, HarnessError
from harness.scenario import (
    Scenario,
    config_error_from_validation,
    load_scenario,
    parse_yaml,
)
from harness.seeding import stable_hash

SUITE_SCHEMA = "sctest.suite/1"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ComponentEntry(_Strict):
    """A user or an arbiter of the suite: ``name`` (or import string), ``params``, ``label``.

    A plain string is shorthand for ``{name: <string>}``. The label names the
    component in results, reports and seeds; by default it is the name,
    followed by the parameters when there are any (``blend(alpha=0.5)``).
    """

    name: str = Field(min_length=1)
    params: dict[str, Any] = {}
    label: str | None = Field(None, min_length=1)

    @model_validator(mode="before")
    @classmethod
    def _from_string(cls, v: Any) -> Any:
        if isinstance(v, str):
            return {"name": v}
        return v

    def display_label(self) -> str:
        """The label, or the default one derived from name and parameters."""
        if self.label:
            return self.label
        if not self.params:
            return self.name
        inner = ",".join(f"{k}={json.dumps(self.params[k], sort_keys=True)}" for k in sorted(self.params))
        return f"{self.name}({inner})"


class CellPattern(_Strict):
    """Selects cells by glob patterns on the scenario name, user and arbiter labels, and tags."""

    scenario: str = "*"
    user: str = "*"
    arbiter: str = "*"
    tags: list[str] = Field(default_factory=list, description="the scenario has any of these tags")

    def matches(self, scenario: str, user: str, arbiter: str, tags: list[str] | tuple[str, ...] = ()) -> bool:
        """True when every given pattern matches."""
        if self.tags and not set(self.tags) & set(tags):
            return False
        return (
            fnmatch.fnmatchcase(scenario, self.scenario)
            and fnmatch.fnmatchcase(user, self.user)
            and fnmatch.fnmatchcase(arbiter, self.arbiter)
        )


class Filters(_Strict):
    """Which cells of the product to run.

    ``tags`` keeps scenarios that have any of the tags; ``include`` keeps only
    cells that match at least one pattern; ``exclude`` drops cells that match
    any pattern.
    """

    tags: list[str] = []
    include: list[CellPattern] = []
    exclude: list[CellPattern] = []

    def keep(self, scenario: str, user: str, arbiter: str, tags: list[str] | tuple[str, ...] = ()) -> bool:
        """Whether the cell ``(scenario, user, arbiter)`` is part of the batch."""
        if self.tags and not set(self.tags) & set(tags):
            return False
        if self.include and not any(p.matches(scenario, user, arbiter, tags) for p in self.include):
            return False
        return not any(p.matches(scenario, user, arbiter, tags) for p in self.exclude)


RATES = ("success", "collision", "pass", "error")


class SuiteCriterion(_Strict):
    """A statistical criterion on a per-cell rate, over the cell's seeds and repetitions.

    ``rate``: ``success`` (the goal was reached), ``collision`` (at least one
    collision), ``pass`` (the episode passed its scenario criteria) or
    ``error``; rates are over the cell's episodes that ran without error,
    except ``error`` (over all episodes). ``bound`` chooses what is compared:
    the point ``estimate``, or the ``upper`` / ``lower`` end of the
    Clopper-Pearson interval at the suite's ``confidence``. Exactly one of
    ``max`` and ``min``. ``scenario``/``user``/``arbiter`` (globs) restrict
    the cells it applies to.

    Example: the upper 95% bound of the collision rate at most 5%::

        {rate: collision, bound: upper, max: 0.05}
    """

    name: str | None = None
    rate: Literal["success", "collision", "pass", "error"]
    bound: Literal["estimate", "upper", "lower"] = "estimate"
    max: float | None = Field(None, ge=0, le=1)
    min: float | None = Field(None, ge=0, le=1)
    scenario: str = "*"
    user: str = "*"
    arbiter: str = "*"

    @model_validator(mode="after")
    def _one_bound(self) -> SuiteCriterion:
        given = [k for k in ("max", "min") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"a suite criterion needs exactly one of max/min, got {given or 'none'}")
        return self

    def applies(self, scenario: str, user: str, arbiter: str) -> bool:
        """Whether the criterion applies to this cell."""
        return (
            fnmatch.fnmatchcase(scenario, self.scenario)
            and fnmatch.fnmatchcase(user, self.user)
            and fnmatch.fnmatchcase(arbiter, self.arbiter)
        )

    def display_name(self) -> str:
        """A short description such as ``collision upper95 <= 0.05``."""
        if self.name:
            return self.name
        op, v = ("<=", self.max) if self.max is not None else (">=", self.min)
        what = {"estimate": "rate", "upper": "upper bound", "lower": "lower bound"}[self.bound]
        return f"{self.rate} {what} {op} {v:g}"


#: Used when a suite gives no criteria: every episode of the cell passes.
DEFAULT_CRITERIA = [SuiteCriterion(name="every episode passes", rate="pass", min=1.0)]


class SuiteSpec(_Strict):
    """The suite file's schema (see the module docstring)."""

    name: str = Field(min_length=1)
    description: str = ""
    scenarios: list[str] = Field(min_length=1, description="paths or globs, relative to the suite file")
    users: list[ComponentEntry] = Field(min_length=1)
    arbiters: list[ComponentEntry] = Field(min_length=1)
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1)
    repetitions: int = Field(1, ge=1, description="repetitions per seed")
    filters: Filters = Filters()
    override: dict[str, Any] = Field(
        default_factory=dict, description="scenario keys replaced in every scenario (deep merge)"
    )
    timeout: float | None = Field(
        None, gt=0, description="per-episode wall-clock limit [s]; default 60 + 2 x time_limit"
    )
    confidence: float = Field(0.95, gt=0.5, lt=1.0, description="level of the rate intervals")
    criteria: list[SuiteCriterion] = []

    @field_validator("seeds")
    @classmethod
    def _unique_seeds(cls, v: list[int]) -> list[int]:
        if len(set(v)) != len(v):
            raise ValueError(f"seeds must be distinct, got {v}")
        return v


# ---------------------------------------------------------------------------
# The resolved suite and its episodes


@dataclass(frozen=True)
class ComponentRef:
    """A user or arbiter as a worker builds it: registry ``name``, ``params``, and the ``label``."""

    name: str
    label: str
    params: dict[str, Any] = field(default_factory=dict, hash=False)


@dataclass(frozen=True)
class ScenarioEntry:
    """A scenario of the suite with the override applied."""

    name: str
    file: str | None
    data: dict[str, Any] = field(hash=False, repr=False)
    tags: tuple[str, ...] = ()
    time_limit: float = 60.0

    def build(self) -> Scenario:
        """The validated :class:`Scenario`."""
        sc = Scenario.model_validate(self.data)
        sc._source = self.file
        return sc


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything a worker needs to run one episode (picklable, no open resources).

    Attributes:
        index: position in the suite's plan.
        episode_id: stable identity of (scenario, user, arbiter + params, seed, repetition).
        config_hash: hash of the identity and the scenario's content; a resumed
            batch refuses results recorded under another configuration.
    """

    index: int
    episode_id: str
    config_hash: str
    scenario: ScenarioEntry
    user: ComponentRef
    arbiter: ComponentRef
    seed: int
    repetition: int
    suite: str = ""

    @property
    def cell(self) -> tuple[str, str, str]:
        """``(scenario, user label, arbiter label)``."""
        return (self.scenario.name, self.user.label, self.arbiter.label)


def episode_identity(
    scenario: str, user: ComponentRef, arbiter: ComponentRef, seed: int, repetition: int
) -> tuple[str, int]:
    """The readable ``episode_id`` and its 64-bit hash for a cell, seed and repetition."""
    key = json.dumps(
        [
            scenario,
            user.label,
            user.name,
            user.params,
            arbiter.label,
            arbiter.name,
            arbiter.params,
            int(seed),
            int(repetition),
        ],
        sort_keys=True,
        default=str,
    )
    h = stable_hash("episode", key)
    eid = f"{scenario}__{user.label}__{arbiter.label}__s{seed}r{repetition}-{h & 0xFFFFFFFF:08x}"
    return eid, h


@dataclass
class Suite:
    """A validated suite with its files resolved; :meth:`episodes` is the plan."""

    spec: SuiteSpec
    source: str | None
    scenarios: list[ScenarioEntry]
    users: list[ComponentRef]
    arbiters: list[ComponentRef]

    @property
    def name(self) -> str:
        """The suite's name."""
        return self.spec.name

    @property
    def criteria(self) -> list[SuiteCriterion]:
        """The suite's criteria, or :data:`DEFAULT_CRITERIA` when it gives none."""
        return list(self.spec.criteria) or list(DEFAULT_CRITERIA)

    def cells(self) -> list[tuple[ScenarioEntry, ComponentRef, ComponentRef]]:
        """The cells that pass the filters, in file order."""
        f = self.spec.filters
        return [
            (s, u, a)
            for s in self.scenarios
            for u in self.users
            for a in self.arbiters
            if f.keep(s.name, u.label, a.label, s.tags)
        ]

    def episodes(self) -> list[EpisodeSpec]:
        """Every episode: each cell x seed x repetition."""
        out: list[EpisodeSpec] = []
        for sc, u, a in self.cells():
            content = stable_hash("scenario", json.dumps(sc.data, sort_keys=True, default=str))
            for seed in self.spec.seeds:
                for rep in range(self.spec.repetitions):
                    eid, h = episode_identity(sc.name, u, a, seed, rep)
                    cfg = f"{stable_hash('config', h, content):016x}"
                    out.append(EpisodeSpec(len(out), eid, cfg, sc, u, a, int(seed), rep, self.spec.name))
        return out

    def timeout_for(self, scenario: ScenarioEntry) -> float:
        """The per-episode wall-clock limit [s] for a scenario."""
        if self.spec.timeout is not None:
            return float(self.spec.timeout)
        return 60.0 + 2.0 * scenario.time_limit

    def to_json(self) -> dict[str, Any]:
        """The resolved suite as JSON (written to ``DIR/suite.json`` for reports)."""
        return {
            "schema": SUITE_SCHEMA,
            "name": self.spec.name,
            "description": self.spec.description,
            "source": self.source,
            "confidence": self.spec.confidence,
            "criteria": [c.model_dump() for c in self.criteria],
            "seeds": list(self.spec.seeds),
            "repetitions": self.spec.repetitions,
            "users": [{"label": u.label, "name": u.name, "params": u.params} for u in self.users],
            "arbiters": [{"label": a.label, "name": a.name, "params": a.params} for a in self.arbiters],
            "scenarios": {s.name: {"file": s.file, "data": s.data} for s in self.scenarios},
        }


# ---------------------------------------------------------------------------
# Loading


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def _override_reason(err: dict[str, Any]) -> str:
    """An ``override`` error in words: a misspelt key with a "did you mean" and the valid keys there."""
    if err["type"] != "extra_forbidden":
        return str(err["msg"])
    from harness.scenario import unknown_key_message

    return unknown_key_message(Scenario, err["loc"])


def _resolve_scenarios(
    spec: SuiteSpec, base: Path, file: str | None, lines: dict, check: bool
) -> list[ScenarioEntry]:
    out: list[ScenarioEntry] = []
    seen: dict[str, str] = {}
    for i, pattern in enumerate(spec.scenarios):
        where = {"file": file, "line": lines.get(("scenarios", i)), "path": f"scenarios[{i}]"}
        p = Path(pattern).expanduser()
        full = p if p.is_absolute() else base / p
        if glob.has_magic(pattern):
            files = sorted(Path(x) for x in glob.glob(str(full), recursive=True))
            if not files:
                raise ConfigError(
                    f"the glob {pattern!r} matches no file (relative to {base})", value=pattern, **where
                )
        else:
            if not full.is_file():
                raise ConfigError(f"no scenario file {pattern!r} (looked for {full})", value=pattern, **where)
            files = [full]
        for f in files:
            sc = load_scenario(f, check=check)
            data = sc.model_dump(mode="json")
            if spec.override:
                try:
                    sc2 = Scenario.model_validate(_deep_merge(data, spec.override))
                except ValidationError as e:
                    errs = e.errors(include_url=False)
                    errs.sort(key=lambda x: x["type"] != "extra_forbidden")  # a typo before what it hides
                    err = errs[0]
                    loc = ".".join(str(x) for x in err["loc"])
                    raise ConfigError(
                        f"{_override_reason(err)} (in scenario {sc.name!r})",
                        file=file,
                        line=lines.get(("override",)),
                        path=f"override.{loc}",
                        value=err.get("input"),
                    ) from None
                data = sc2.model_dump(mode="json")
                sc = sc2
            if sc.name in seen and seen[sc.name] != str(f):
                raise ConfigError(
                    f"two scenario files have the name {sc.name!r}: {seen[sc.name]} and {f}; "
                    "scenario names identify cells, so they must be unique in a suite",
                    **where,
                )
            if sc.name in seen:
                continue
            seen[sc.name] = str(f)
            out.append(ScenarioEntry(sc.name, str(f), data, tuple(sc.tags), float(sc.time_limit)))
    return out


def _resolve_components(
    kind: str, entries: list[ComponentEntry], base: Path, file: str | None, lines: dict, check: bool
) -> list[ComponentRef]:
    from harness.registry import make

    out: list[ComponentRef] = []
    labels: dict[str, int] = {}
    key = f"{kind}s"
    for i, e in enumerate(entries):
        line = lines.get((key, i, "name")) or lines.get((key, i))
        label = e.display_label()
        if label in labels:
            raise ConfigError(
                f"duplicate {kind} label {label!r} (also {key}[{labels[label]}]); "
                "give one a distinct 'label'",
                file=file,
                line=line,
                path=f"{key}[{i}]",
                value=label,
            )
        labels[label] = i
        name = e.name
        head, sep, rest = name.partition(":")
        if kind == "user" and head == "lord" and rest.startswith("demos="):
            demo = Path(rest[len("demos=") :]).expanduser()
            if not demo.is_absolute():
                demo = (base / demo).resolve()
            name = f"lord:demos={demo}"
        ref = ComponentRef(name=name, label=label, params=dict(e.params))
        if check:
            try:
                make(kind, ref.name, ref.params, where=f"{key}[{i}].params")  # type: ignore[arg-type]
            except ConfigError as err:
                raise ConfigError(
                    err.reason, file=file, line=line, path=err.path or f"{key}[{i}]", value=err.value
                ) from None
            except HarnessError as err:
                raise ConfigError(
                    str(err), file=file, line=line, path=f"{key}[{i}].name", value=e.name
                ) from None
        out.append(ref)
    return out


def _try_users_on(suite: Suite, file: str | None, lines: dict) -> None:
    """Reset each user once on each scenario it meets in a cell: parameters unfit for one are bad input now.

    A tremor band above the Nyquist frequency of a scenario's control rate,
    say, raises its ConfigError in the user's ``reset``; without this every
    episode of that user and scenario would be recorded as an error. Only the
    (scenario, user) pairs of the cells that pass the filters are tried; a
    reset costs under a millisecond for the built-in users. A user whose
    reset waits for a person (``reset_waits``, a joystick with a start
    button) is not tried; errors other than ConfigError are left to the
    episodes, which record them.
    """
    import numpy as np

    from harness.registry import make

    pairs: dict[str, list[ScenarioEntry]] = {}
    for sc, u, _ in suite.cells():
        if sc not in pairs.setdefault(u.label, []):
            pairs[u.label].append(sc)
    for i, ref in enumerate(suite.users):
        if ref.label not in pairs:
            continue
        user = make("user", ref.name, ref.params, where=f"users[{i}].params")
        if getattr(user, "reset_waits", False):
            continue
        for entry in pairs[ref.label]:
            try:
                user.reset(entry.build(), np.random.default_rng(0))
            except ConfigError as err:
                raise ConfigError(
                    f"user {ref.label!r} cannot drive scenario {entry.name!r}: {err.reason}",
                    file=file,
                    line=lines.get(("users", i, "name")) or lines.get(("users", i)),
                    path=f"users[{i}].params" + (f" ({err.path})" if err.path else ""),
                    value=err.value,
                    expected=err.expected,
                ) from None
            except Exception:  # noqa: BLE001 (a component's bug: the episodes record it)
                pass


def suite_from_text(
    text: str,
    *,
    file: str | None = None,
    base: str | Path | None = None,
    check: bool = True,
    build: bool | None = None,
) -> Suite:
    """Validate suite YAML text (see :func:`load_suite`); relative paths resolve against ``base``."""
    build = check if build is None else build
    data, lines = parse_yaml(text, file)
    if not isinstance(data, dict):
        raise ConfigError(
            f"a suite file must be a mapping of keys, got {type(data).__name__}",
            file=file,
            line=1,
            expected="keys name, scenarios, users, arbiters, ...",
        )
    try:
        spec = SuiteSpec.model_validate(data)
    except ValidationError as e:
        raise config_error_from_validation(e, data, file, lines, SuiteSpec) from None
    root = Path(base) if base is not None else (Path(file).parent if file else Path.cwd())
    scenarios = _resolve_scenarios(spec, root, file, lines, check)
    users = _resolve_components("user", spec.users, root, file, lines, build)
    arbiters = _resolve_components("arbiter", spec.arbiters, root, file, lines, build)
    suite = Suite(spec=spec, source=file, scenarios=scenarios, users=users, arbiters=arbiters)
    if not suite.cells():
        raise ConfigError(
            "the filters leave no cell to run", file=file, line=lines.get(("filters",)), path="filters"
        )
    if build:
        _try_users_on(suite, file, lines)
    return suite


def load_suite(path: str | Path, *, check: bool = True, build: bool | None = None) -> Suite:
    """Load and validate a suite file.

    Args:
        path: the suite YAML file.
        check: also check the scenarios' feasibility.
        build: build every user and arbiter once, so that a misspelt name or
            parameter fails before the batch starts, not in every episode
            (default: as ``check``).

    Raises:
        ConfigError: naming the file, line, YAML path, the bad value and what is valid.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"cannot read suite file: {e.strerror}", file=str(path)) from None
    return suite_from_text(text, file=str(path), check=check, build=build)


__all__ = [
    "DEFAULT_CRITERIA",
    "CellPattern",
    "ComponentEntry",
    "ComponentRef",
    "EpisodeSpec",
    "Filters",
    "ScenarioEntry",
    "Suite",
    "SuiteCriterion",
    "SuiteSpec",
    "episode_identity",
    "load_suite",
    "suite_from_text",
]
