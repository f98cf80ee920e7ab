"""Scenario files: a strict schema, a loader that reports file:line, randomisation.

A scenario is a room (bounds, walls, boxes, cylinders, doorways, moving
obstacles), a start and a goal, time and rate settings, the lidar, pass
criteria and randomisation ranges. Every block is a pydantic model that
forbids unknown keys, so a typo is an error, never a silently ignored key.

Example::

    name: doorway
    map:
      bounds: [0, 0, 8, 5]
      doorways:
        - {start: [4, 0], end: [4, 5], center: 2.5, width: 0.85}
    start: [1.0, 2.5, 0.0]
    goal: {x: 7.0, y: 2.5, tolerance: 0.3}
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from harness.chair import ChairProfile
from harness.errors import ConfigError, InfeasibleScenarioError, join_clauses


class Strict(BaseModel):
    """Base of every config block: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid")


def _xy(v: Any) -> Any:
    if isinstance(v, dict) and set(v) <= {"x", "y"}:
        return [v.get("x"), v.get("y")]
    return v


Point = Annotated[tuple[float, float], BeforeValidator(_xy)]


class Pose2D(Strict):
    """A pose ``x, y`` [m], ``theta`` [rad]; also accepted as ``[x, y, theta]``."""

    x: float
    y: float
    theta: float = 0.0

    @model_validator(mode="before")
    @classmethod
    def _from_list(cls, v: Any) -> Any:
        if isinstance(v, list | tuple):
            if len(v) not in (2, 3):
                raise ValueError(f"a pose list needs [x, y] or [x, y, theta], got {len(v)} numbers")
            return dict(zip(("x", "y", "theta"), v, strict=False))
        return v

    def as_array(self) -> np.ndarray:
        """Array of shape (3,)."""
        return np.array([self.x, self.y, self.theta], dtype=float)


class Goal(Pose2D):
    """Goal pose; reached when within ``tolerance`` [m] and slower than ``max_speed`` [m/s]."""

    tolerance: float = Field(0.3, gt=0, description="[m]")
    heading_tolerance: float | None = Field(None, gt=0, description="[rad]; None ignores the final heading")
    max_speed: float | None = Field(
        0.1,
        gt=0,
        description="[m/s] the chair must be this slow inside the tolerance to count as "
        "arrived (people stop at a goal); None: reaching the tolerance is enough",
    )

    @model_validator(mode="before")
    @classmethod
    def _from_list(cls, v: Any) -> Any:
        if isinstance(v, list | tuple):
            if len(v) not in (2, 3):
                raise ValueError(f"a goal list needs [x, y] or [x, y, theta], got {len(v)} numbers")
            return dict(zip(("x", "y", "theta"), v, strict=False))
        return v


class Bounds(Strict):
    """The room's extent [m]; closed by walls unless ``closed`` is false."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float
    closed: bool = True
    wall_thickness: float = Field(0.1, gt=0)

    @model_validator(mode="before")
    @classmethod
    def _from_list(cls, v: Any) -> Any:
        if isinstance(v, list | tuple):
            if len(v) != 4:
                raise ValueError(f"bounds need [xmin, ymin, xmax, ymax], got {len(v)} numbers")
            return dict(zip(("xmin", "ymin", "xmax", "ymax"), v, strict=True))
        return v

    @model_validator(mode="after")
    def _ordered(self) -> Bounds:
        if self.xmax <= self.xmin or self.ymax <= self.ymin:
            raise ValueError(
                f"bounds must have xmax > xmin and ymax > ymin, got "
                f"[{self.xmin}, {self.ymin}, {self.xmax}, {self.ymax}]"
            )
        return self


class Wall(Strict):
    """A straight wall from ``start`` to ``end`` [m]."""

    start: Point
    end: Point
    thickness: float = Field(0.1, gt=0, description="[m]")
    height: float = Field(1.0, gt=0, description="[m]")

    @model_validator(mode="after")
    def _length(self) -> Wall:
        if math.dist(self.start, self.end) <= 1e-6:
            raise ValueError("a wall needs start != end")
        return self


class Box(Strict):
    """An axis-aligned (then rotated by ``yaw``) box: desk, cabinet, pillar."""

    center: Point
    size: tuple[Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)]]
    yaw: float = Field(0.0, description="[rad]")
    height: float = Field(0.8, gt=0, description="[m]")


class Cylinder(Strict):
    """A cylinder: a chair leg cluster, a bin, a standing person."""

    center: Point
    radius: float = Field(gt=0, description="[m]")
    height: float = Field(1.0, gt=0, description="[m]")


class Doorway(Strict):
    """A wall from ``start`` to ``end`` with a door opening.

    ``center`` is the distance of the opening's centre from ``start`` along
    the wall [m]; ``width`` is the clear opening [m].
    """

    start: Point
    end: Point
    center: float = Field(gt=0, description="[m] along the wall from start")
    width: float = Field(gt=0, description="clear opening [m]")
    thickness: float = Field(0.1, gt=0)
    height: float = Field(1.0, gt=0)

    @model_validator(mode="after")
    def _fits(self) -> Doorway:
        length = math.dist(self.start, self.end)
        if self.center - self.width / 2 < 0 or self.center + self.width / 2 > length:
            raise ValueError(
                f"the opening (center {self.center}, width {self.width}) does not fit "
                f"in the wall of length {length:.3f}"
            )
        return self

    def segments(self) -> list[Wall]:
        """The two wall pieces either side of the opening."""
        (x0, y0), (x1, y1) = self.start, self.end
        length = math.dist(self.start, self.end)
        ux, uy = (x1 - x0) / length, (y1 - y0) / length
        a = self.center - self.width / 2
        b = self.center + self.width / 2
        out = []
        if a > 1e-6:
            out.append(
                Wall(
                    start=(x0, y0),
                    end=(x0 + ux * a, y0 + uy * a),
                    thickness=self.thickness,
                    height=self.height,
                )
            )
        if length - b > 1e-6:
            out.append(
                Wall(
                    start=(x0 + ux * b, y0 + uy * b),
                    end=(x1, y1),
                    thickness=self.thickness,
                    height=self.height,
                )
            )
        return out


class MovingObstacle(Strict):
    """A cylinder that moves along a polyline at constant speed (e.g. a pedestrian).

    ``mode``: ``once`` stops at the last point, ``loop`` jumps back to the
    first, ``pingpong`` walks back and forth.
    """

    path: list[Point] = Field(min_length=2)
    speed: float = Field(gt=0, description="[m/s]")
    radius: float = Field(0.25, gt=0, description="[m]")
    height: float = Field(1.7, gt=0)
    start_time: float = Field(0.0, ge=0, description="[s] it waits at path[0] until then")
    mode: Literal["once", "loop", "pingpong"] = "pingpong"

    def position(self, t: float) -> tuple[float, float]:
        """Position at time ``t`` [s] since the episode started."""
        pts = np.asarray(self.path, dtype=float)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        total = float(seg.sum())
        s = max(0.0, t - self.start_time) * self.speed
        if total <= 0:
            return tuple(pts[0])
        if self.mode == "once":
            s = min(s, total)
        elif self.mode == "loop":
            s = s % total
        else:
            s = s % (2 * total)
            if s > total:
                s = 2 * total - s
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        i = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1))
        f = (s - cum[i]) / seg[i] if seg[i] > 0 else 0.0
        p = pts[i] + f * (pts[i + 1] - pts[i])
        return float(p[0]), float(p[1])


class MapSpec(Strict):
    """The static and moving geometry of the room."""

    bounds: Bounds
    walls: list[Wall] = []
    boxes: list[Box] = []
    cylinders: list[Cylinder] = []
    doorways: list[Doorway] = []
    moving: list[MovingObstacle] = []


class Rates(Strict):
    """Control and physics rates [Hz]; physics must be a multiple of control."""

    control: float = Field(10.0, gt=0)
    physics: float = Field(240.0, gt=0)

    @model_validator(mode="after")
    def _multiple(self) -> Rates:
        ratio = self.physics / self.control
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"physics rate {self.physics} Hz must be a whole multiple of the control "
                f"rate {self.control} Hz (e.g. 240 and 10)"
            )
        return self

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return int(round(self.physics / self.control))


class Lidar(Strict):
    """A planar lidar at the footprint centre; rays start outside the chair's hull.

    ``backend``: ``bullet`` casts the rays in pybullet (``rayTestBatch``, the
    default); ``analytic`` intersects them with the scenario's rectangles and
    circles in numpy (same ranges within 2 mm, ~5x cheaper: the faster setting).
    """

    rays: int = Field(180, ge=1, le=4096)
    range: float = Field(8.0, gt=0, description="[m]")
    fov: float = Field(2 * math.pi, gt=0, le=2 * math.pi, description="[rad]")
    noise: float = Field(0.0, ge=0, description="range noise standard deviation [m]")
    height: float = Field(0.3, gt=0, description="[m] above the floor")
    backend: Literal["bullet", "analytic"] = "bullet"


class OmplSettings(Strict):
    """OMPL backend settings (SE(2) with a kinematic curve)."""

    planner: Literal["rrtstar", "prmstar", "rrtconnect", "bitstar"] = "rrtstar"
    curve: Literal["reeds_shepp", "dubins", "se2"] = "reeds_shepp"
    turning_radius: float = Field(0.4, gt=0, description="[m]")
    time: float = Field(1.0, gt=0, description="planning time budget [s]")


class PlannerSpec(Strict):
    """Global planner: a grid navigation field (default) or OMPL in SE(2)."""

    backend: Literal["grid", "ompl"] = "grid"
    resolution: float = Field(0.05, gt=0, le=0.5, description="grid cell size [m]")
    inflation: float | None = Field(None, ge=0, description="[m]; default: half the chair width plus margin")
    margin: float = Field(0.05, ge=0, description="extra clearance added to inflation [m]")
    ompl: OmplSettings = OmplSettings()


class Termination(Strict):
    """When an episode ends besides reaching the goal or the time limit."""

    stop_on_collision: bool = False
    stuck_time: float = Field(15.0, gt=0, description="[s] window over which too little progress means stuck")
    stuck_distance: float = Field(0.1, ge=0, description="[m] progress needed per window")
    stop_at_goal: bool = True


class Criterion(Strict):
    """One pass criterion on a metric: ``{metric: collision_count, max: 0}``.

    Exactly one of ``equals``, ``max``, ``min`` is given.
    """

    metric: str
    equals: bool | float | None = None
    max: float | None = None
    min: float | None = None

    @model_validator(mode="after")
    def _one_bound(self) -> Criterion:
        given = [k for k in ("equals", "max", "min") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"a criterion needs exactly one of equals/max/min, got {given or 'none'}")
        return self

    @field_validator("metric")
    @classmethod
    def _known(cls, v: str) -> str:
        from harness.metrics import METRIC_NAMES

        if v not in METRIC_NAMES:
            import difflib

            close = difflib.get_close_matches(v, METRIC_NAMES, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ValueError(f"unknown metric {v!r}; {hint}known: {', '.join(sorted(METRIC_NAMES))}")
        return v


def _default_criteria() -> list[Criterion]:
    return [
        Criterion(metric="success", equals=True),
        Criterion(metric="collision_count", max=0),
    ]


class Jitter(Strict):
    """Uniform jitter half-widths: position [m] and heading [rad]."""

    xy: float = Field(0.0, ge=0)
    theta: float = Field(0.0, ge=0)


class Randomize(Strict):
    """Ranges drawn from the episode seed (uniform in +-value)."""

    start: Jitter = Jitter()
    goal: Jitter = Jitter()
    obstacles: Jitter = Jitter()
    moving_speed: float = Field(0.0, ge=0, le=0.9, description="relative speed jitter")


class Scenario(Strict):
    """A complete test scenario. See the module docstring for an example."""

    name: str = Field(min_length=1)
    description: str = ""
    map: MapSpec
    start: Pose2D
    goal: Goal
    time_limit: float = Field(60.0, gt=0, description="[s]")
    rates: Rates = Rates()
    lidar: Lidar = Lidar()
    chair: ChairProfile = ChairProfile()
    planner: PlannerSpec = PlannerSpec()
    termination: Termination = Termination()
    criteria: list[Criterion] = Field(default_factory=_default_criteria)
    randomize: Randomize = Randomize()
    tags: list[str] = []

    # Not part of the schema: where it came from, for error messages.
    _source: str | None = None

    @property
    def source(self) -> str | None:
        """The file this scenario was loaded from, if any."""
        return self._source

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.rates.control

    @property
    def inflation(self) -> float:
        """Obstacle inflation radius for planning [m]."""
        if self.planner.inflation is not None:
            return self.planner.inflation
        return self.chair.inscribed_radius + self.planner.margin

    def all_walls(self) -> list[tuple[str, Wall]]:
        """Every wall with its YAML path: bounds walls, walls, doorway pieces."""
        out: list[tuple[str, Wall]] = []
        b = self.map.bounds
        if b.closed:
            t = b.wall_thickness
            h = t / 2
            corners = [
                ((b.xmin - h, b.ymin - h), (b.xmax + h, b.ymin - h)),
                ((b.xmax + h, b.ymin - h), (b.xmax + h, b.ymax + h)),
                ((b.xmax + h, b.ymax + h), (b.xmin - h, b.ymax + h)),
                ((b.xmin - h, b.ymax + h), (b.xmin - h, b.ymin - h)),
            ]
            for s, e in corners:
                out.append(("map.bounds", Wall(start=s, end=e, thickness=t)))
        for i, w in enumerate(self.map.walls):
            out.append((f"map.walls[{i}]", w))
        for i, d in enumerate(self.map.doorways):
            for w in d.segments():
                out.append((f"map.doorways[{i}]", w))
        return out

    def static_boxes(self) -> list[tuple[str, np.ndarray]]:
        """Every static rectangle as ``(yaml_path, [cx, cy, half_x, half_y, yaw])``."""
        out = []
        for path, w in self.all_walls():
            (x0, y0), (x1, y1) = w.start, w.end
            length = math.dist(w.start, w.end)
            yaw = math.atan2(y1 - y0, x1 - x0)
            out.append(
                (
                    path,
                    np.array([(x0 + x1) / 2, (y0 + y1) / 2, length / 2, w.thickness / 2, yaw]),
                )
            )
        for i, bx in enumerate(self.map.boxes):
            out.append(
                (
                    f"map.boxes[{i}]",
                    np.array([bx.center[0], bx.center[1], bx.size[0] / 2, bx.size[1] / 2, bx.yaw]),
                )
            )
        return out

    def static_circles(self) -> list[tuple[str, np.ndarray]]:
        """Every static cylinder as ``(yaml_path, [x, y, r])``."""
        return [
            (f"map.cylinders[{i}]", np.array([c.center[0], c.center[1], c.radius]))
            for i, c in enumerate(self.map.cylinders)
        ]

    def realize(self, rng: np.random.Generator) -> Scenario:
        """A copy with the randomisation ranges drawn from ``rng``.

        The number of draws does not depend on the ranges' values, so two
        scenarios that differ only in a range stay in step.
        """
        r = self.randomize
        data = self.model_dump()

        def jit(p: dict, j: Jitter) -> None:
            d = rng.uniform(-1.0, 1.0, size=3)
            p["x"] += j.xy * d[0]
            p["y"] += j.xy * d[1]
            p["theta"] += j.theta * d[2]

        jit(data["start"], r.start)
        jit(data["goal"], r.goal)
        for key in ("boxes", "cylinders"):
            for ob in data["map"][key]:
                d = rng.uniform(-1.0, 1.0, size=3)
                ob["center"] = (
                    ob["center"][0] + r.obstacles.xy * d[0],
                    ob["center"][1] + r.obstacles.xy * d[1],
                )
                if key == "boxes":
                    ob["yaw"] += r.obstacles.theta * d[2]
        for mv in data["map"]["moving"]:
            d = rng.uniform(-1.0, 1.0)
            mv["speed"] *= 1.0 + r.moving_speed * d
        out = Scenario.model_validate(data)
        out._source = self._source
        return out


# ---------------------------------------------------------------------------
# Loading with file:line error messages


class _LineLoader(yaml.SafeLoader):
    """SafeLoader that remembers the line of every mapping key and sequence item."""


def _compose_lines(node: yaml.Node, path: tuple, out: dict[tuple, int]) -> None:
    out[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            key = k.value
            out[path + (key,)] = k.start_mark.line + 1
            _compose_lines(v, path + (key,), out)
            out[path + (key,)] = k.start_mark.line + 1
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _compose_lines(item, path + (i,), out)


def _fmt_path(loc: Sequence[Any]) -> str:
    s = ""
    for p in loc:
        if isinstance(p, int):
            s += f"[{p}]"
        else:
            s += ("." if s else "") + str(p)
    return s


def _lookup(data: Any, loc: Sequence[Any]) -> tuple[bool, Any]:
    cur = data
    for p in loc:
        try:
            cur = cur[p]
        except (KeyError, IndexError, TypeError):
            return False, None
    return True, cur


def _clean_loc(loc: Sequence[Any], data: Any) -> tuple:
    """Drop pydantic's synthetic loc parts (union tags, 'function-after[...]')."""
    out: list[Any] = []
    for p in loc:
        ok, _ = _lookup(data, out + [p])
        if ok:
            out.append(p)
        elif isinstance(p, str) and ("[" in p or p in ("tagged-union", "function-after")):
            continue
        else:
            out.append(p)
            break
    return tuple(out)


def config_error_from_validation(
    exc: ValidationError,
    data: Any,
    file: str | None,
    lines: dict[tuple, int],
    model: type[BaseModel] | None = None,
) -> ConfigError:
    """Turn the first pydantic error into a ConfigError naming file, line, path, value.

    ``model`` is the schema that was validated (default :class:`Scenario`),
    whose fields a misspelt key is compared with. The others, each as a
    ConfigError of its own, are in the returned error's ``more`` (``sctest
    validate`` prints them all).
    """
    errs = exc.errors(include_url=False)
    # A misspelt key also makes the real key "missing": report the typo first.
    errs.sort(key=lambda e: e["type"] != "extra_forbidden")
    first = _one_error(errs[0], data, file, lines, model)
    more = f" (and {len(errs) - 1} more error(s))" if len(errs) > 1 else ""
    out = ConfigError(first.reason + more, file=file, line=first.line, path=first.path, value=first.value)
    out.more = [_one_error(e, data, file, lines, model) for e in errs[1:]]
    return out


def _one_error(
    err: Any, data: Any, file: str | None, lines: dict[tuple, int], model: type[BaseModel] | None
) -> ConfigError:
    """One pydantic error as a ConfigError (see :func:`config_error_from_validation`)."""
    loc = _clean_loc(err["loc"], data)
    found, value = _lookup(data, loc)
    line = None
    for cut in range(len(loc), -1, -1):
        if loc[:cut] in lines:
            line = lines[loc[:cut]]
            break
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    if err["type"] == "extra_forbidden":
        msg = unknown_key_message(model or Scenario, loc)
        value = loc[-1]
    elif err["type"] == "missing":
        msg = "required field is missing"
    elif found:
        msg = f"{value!r} is invalid: {msg}"
    return ConfigError(msg, file=file, line=line, path=_fmt_path(loc), value=value)


def unknown_key_message(model: type[BaseModel], loc: Sequence[Any]) -> str:
    """``unknown key 'x'; did you mean 'y'? Valid keys here: ...`` for a misspelt key at ``loc``."""
    msg = f"unknown key {loc[-1]!r}"
    node = model_at(model, loc[:-1])
    if node is None:
        return msg
    import difflib

    fields = sorted(node.model_fields)
    close = difflib.get_close_matches(str(loc[-1]), fields, n=1)
    hint = [f"did you mean {close[0]!r}?"] if close else []
    return join_clauses([msg, *hint, f"valid keys here: {', '.join(fields)}"])


def model_at(model: type[BaseModel], loc: Sequence[Any]) -> type[BaseModel] | None:
    """The pydantic model class that validates the node at ``loc`` in ``model`` (best effort).

    ``loc`` is a pydantic error location such as ``("map", "cylinders", 0)``;
    ``None`` when the node is not validated by a model.
    """
    import typing

    cur: Any = model
    for p in loc:
        if isinstance(p, int):
            continue
        if not (isinstance(cur, type) and issubclass(cur, BaseModel)):
            return None
        f = cur.model_fields.get(str(p))
        if f is None:
            return None
        ann = f.annotation
        # unwrap list[X], X | None
        for _ in range(3):
            args = typing.get_args(ann)
            if args and not (isinstance(ann, type) and issubclass(ann, BaseModel)):
                ann = next((a for a in args if isinstance(a, type)), args[0])
        cur = ann
    if isinstance(cur, type) and issubclass(cur, BaseModel):
        return cur
    return None


def parse_yaml(text: str, file: str | None) -> tuple[Any, dict[tuple, int]]:
    """Parse YAML text and return ``(data, lines)`` with the line of every node path."""
    try:
        node = yaml.compose(text, Loader=_LineLoader)
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(e, "problem", None) or str(e)
        raise ConfigError(
            f"malformed YAML: {problem}",
            file=file,
            line=line,
            expected="valid YAML (check indentation, colons and brackets)",
        ) from None
    lines: dict[tuple, int] = {}
    if node is not None:
        _compose_lines(node, (), lines)
    return data, lines


def load_scenario(path: str | Path, *, check: bool = True) -> Scenario:
    """Load and validate a scenario file.

    Args:
        path: the YAML file.
        check: also refuse infeasible scenarios (start or goal in an obstacle
            after inflation, goal unreachable, doorway narrower than the chair).

    Raises:
        ConfigError: naming the file, line, field path, bad value and what is valid.
        InfeasibleScenarioError: when ``check`` and the scenario cannot be driven.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"cannot read scenario file: {e.strerror}", file=str(path)) from None
    return scenario_from_text(text, file=str(path), check=check)


def scenario_from_text(text: str, *, file: str | None = None, check: bool = True) -> Scenario:
    """Validate scenario YAML text (see :func:`load_scenario`)."""
    data, lines = parse_yaml(text, file)
    if not isinstance(data, dict):
        raise ConfigError(
            f"a scenario file must be a mapping of keys, got {type(data).__name__}",
            file=file,
            line=1,
            expected="keys name, map, start, goal, ...",
        )
    try:
        sc = Scenario.model_validate(data)
    except ValidationError as e:
        raise config_error_from_validation(e, data, file, lines) from None
    sc._source = file
    if check:
        from harness.feasibility import check_feasible

        check_feasible(sc, lines=lines)
    return sc


__all__ = [
    "Bounds",
    "Box",
    "ConfigError",
    "Criterion",
    "Cylinder",
    "Doorway",
    "Goal",
    "InfeasibleScenarioError",
    "Lidar",
    "MapSpec",
    "MovingObstacle",
    "PlannerSpec",
    "Pose2D",
    "Rates",
    "Randomize",
    "Scenario",
    "Termination",
    "Wall",
    "load_scenario",
    "scenario_from_text",
]
