"""The global planner: grid navigation field and OMPL backend."""

from __future__ import annotations

import math

import numpy as np
import pytest

from harness.errors import PlanningError
from harness.planner import (
    PLAN_POINTS,
    PLAN_SPACING,
    GridPlanner,
    OccupancyGrid,
    OmplPlanner,
    Planner,
    make_planner,
)
from harness.scenario import scenario_from_text

EMPTY = """
name: empty
map:
  bounds: [0, 0, 10, 8]
start: [1.0, 1.0, 0.0]
goal: {x: 8.5, y: 6.5}
"""

CLUTTER = """
name: clutter
map:
  bounds: [0, 0, 10, 10]
  boxes:
    - {center: [5, 5], size: [2, 1], yaw: 0.4}
    - {center: [2.5, 7.5], size: [1, 1.5]}
    - {center: [7.5, 2.5], size: [0.6, 2.0], yaw: -0.7}
  cylinders:
    - {center: [3, 3], radius: 0.4}
    - {center: [7, 7], radius: 0.6}
    - {center: [8.5, 5], radius: 0.3}
  walls:
    - {start: [0, 5], end: [2.5, 5]}
start: [1.0, 1.0, 0.0]
goal: {x: 9.0, y: 9.0}
"""

DOORWAY = """
name: doorway
map:
  bounds: [0, 0, 10, 4]
  doorways:
    - {start: [5, 0], end: [5, 4], center: 1.2, width: 0.85}
start: [1.0, 3.0, 0.0]
goal: {x: 9.0, y: 3.0}
"""

# A central block leaves a short corridor below (y 0..1.2) and a long way round above.
TWO_WAYS = """
name: two_ways
map:
  bounds: [0, 0, 10, 6]
  boxes:
    - {center: [5, 3.2], size: [6, 4.0]}
start: [1.0, 0.6, 0.0]
goal: {x: 9.0, y: 0.6}
"""


def load(text: str):
    return scenario_from_text(text, file="inline.yaml", check=False)


@pytest.fixture(scope="module")
def empty():
    return GridPlanner(load(EMPTY))


@pytest.fixture(scope="module")
def clutter():
    return GridPlanner(load(CLUTTER))


def spacing(start, pts):
    return np.hypot(*np.diff(np.vstack([start, pts]), axis=0).T)


# -- occupancy grid -------------------------------------------------------


def test_grid_covers_bounds_and_measures_distance():
    sc = load(DOORWAY)
    g = OccupancyGrid(sc)
    assert g.shape == (80, 200)
    assert g.inflation == pytest.approx(0.375)
    # 1 m from the bottom wall's inner face (the wall's surface is at y = 0)
    assert g.obstacle_distance(2.0, 1.0) == pytest.approx(1.0, abs=0.01)
    # the doorway jamb ends at y = 1.2 - 0.425 on the wall x = 5 +- 0.05
    assert g.obstacle_distance(5.0, 0.0 + 0.775 - 0.3) < 0
    assert not g.is_free(5.0, 2.5)
    assert g.is_free(5.0, 1.2)
    assert not g.is_free(-1.0, 1.0)
    assert g.is_free(2.0, 2.0) and not g.is_free(2.0, 0.3)


def test_grid_far_field_is_close_to_exact():
    sc = load(EMPTY.replace("bounds: [0, 0, 10, 8]", "bounds: [0, 0, 20, 20]"))
    g = OccupancyGrid(sc, exact_range=0.5)
    # centre of a 20 x 20 room: 10 m from every wall
    assert g.obstacle_distance(10.0, 10.0) == pytest.approx(10.0, abs=0.05)


# -- plan -------------------------------------------------------------------


def test_plan_shape_spacing_and_heading(empty):
    p = empty.plan(1.0, 1.0)
    assert p.shape == (PLAN_POINTS, 2)
    assert np.allclose(spacing([1.0, 1.0], p), PLAN_SPACING, atol=1e-9)
    goal_dir = np.array([7.5, 5.5]) / math.hypot(7.5, 5.5)
    d = p[-1] - p[0]
    assert float(d @ goal_dir) / np.linalg.norm(d) > math.cos(math.radians(15))


def test_plan_collapses_onto_goal(empty):
    at = empty.plan(8.5, 6.5)
    assert np.allclose(at, [8.5, 6.5])
    near = empty.plan(8.5 - 0.07, 6.5)
    assert np.allclose(near[-1], [8.5, 6.5])
    assert np.allclose(near[:3], [[8.45, 6.5], [8.47, 6.5], [8.49, 6.5]])
    assert np.allclose(near[4:], [8.5, 6.5])
    s = spacing([8.43, 6.5], near)
    assert (s <= PLAN_SPACING + 1e-9).all()


def test_path_is_smooth_in_an_empty_room(empty):
    path = empty.remaining_path(1.0, 1.0)
    d = np.diff(path, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    turn = np.abs(np.diff(heading))
    assert turn.max() < math.radians(12)  # no 45-degree zigzag of an 8-connected grid
    # and nearly straight overall
    length = np.hypot(*d.T).sum()
    assert length < 1.03 * math.hypot(7.5, 5.5)


def test_remaining_path_and_length_in_empty_room(empty):
    path = empty.remaining_path(1.0, 1.0)
    assert np.allclose(path[0], [1.0, 1.0]) and np.allclose(path[-1], [8.5, 6.5])
    steps = np.hypot(*np.diff(path, axis=0).T)
    assert steps.max() <= 0.05 + 1e-9
    euclid = math.hypot(7.5, 5.5)
    assert empty.remaining_length(1.0, 1.0) == pytest.approx(euclid, rel=0.03)
    assert empty.remaining_length(8.5, 6.5) == pytest.approx(0.0, abs=1e-9)
    lengths = np.array([empty.remaining_length(*q) for q in path[::5]])
    assert (np.diff(lengths) <= 1e-3).all()
    assert lengths[0] > lengths[-1]


def test_remaining_length_decreases_along_a_detour(clutter):
    path = clutter.remaining_path(1.0, 1.0)
    lengths = np.array([clutter.remaining_length(*q) for q in path[::4]])
    assert (np.diff(lengths) <= 0.01).all()
    walked = np.hypot(*np.diff(path, axis=0).T).sum()
    assert lengths[0] == pytest.approx(walked, rel=0.05)


def test_paths_never_enter_inflated_obstacles(clutter):
    g = clutter.grid
    rng = np.random.default_rng(7)
    starts = []
    while len(starts) < 40:
        x, y = rng.uniform(0.2, 9.8, size=2)
        if clutter.is_free(x, y) and clutter.reachable(x, y):
            starts.append((x, y))
    for x, y in starts:
        path = clutter.remaining_path(x, y)
        assert np.allclose(path[-1], clutter.goal)
        d = np.array([clutter.obstacle_distance(*q) for q in path])
        assert d.min() >= g.inflation - g.resolution, (x, y, d.min())
        plan = clutter.plan(x, y)
        assert all(clutter.is_free(*q) for q in plan), (x, y)
        assert np.allclose(spacing([x, y], plan)[:-1], PLAN_SPACING, atol=1e-9) or np.allclose(
            plan[-1], clutter.goal
        )


def test_path_follows_corridor_through_doorway():
    pl = GridPlanner(load(DOORWAY))
    path = pl.remaining_path(1.0, 3.0)
    i = int(np.argmin(np.abs(path[:, 0] - 5.0)))
    # crosses the wall x = 5 within the opening (centre 1.2, width 0.85), near its middle
    assert abs(path[i, 1] - 1.2) < 0.85 / 2 - 0.375 + 0.05
    d = np.array([pl.obstacle_distance(*q) for q in path])
    assert d.min() >= pl.grid.inflation - pl.grid.resolution
    # the plan at the opening points through it
    p = pl.plan(4.7, 1.2)
    assert p[-1, 0] > p[0, 0] and abs(p[-1, 1] - 1.2) < 0.05


DIAGONAL = """
name: diagonal
map:
  bounds: [0, 0, 8, 8]
  doorways:
    - {start: [-0.1, 8.1], end: [8.1, -0.1], center: CENTRE, width: 0.75}
start: [1.0, 1.0, 0.0]
goal: {x: 7.0, y: 7.0}
"""


@pytest.mark.parametrize("centre", [5.8, 5.81, 5.82, 5.835])
def test_following_the_plan_through_the_narrowest_diagonal_doorway(centre):
    # the free gap is one cell wide and only diagonally connected: the walk must
    # neither leave free cells nor get stuck
    pl = GridPlanner(load(DIAGONAL.replace("CENTRE", str(centre))))
    x, y = 1.0, 1.0
    for _ in range(600):
        p = pl.plan(x, y)
        assert all(pl.is_free(*q) for q in p)
        s = spacing([x, y], p)
        assert (s <= PLAN_SPACING + 1e-9).all()
        x, y = p[4]
        if (x, y) == pl.goal:
            break
    assert (x, y) == pl.goal


def test_lethal_start_leads_out_and_counts_as_reachable():
    pl = GridPlanner(load(DOORWAY))
    x, y = 2.0, 0.25  # 0.25 m from the bottom wall: inside the inflation
    assert not pl.is_free(x, y)
    assert pl.reachable(x, y)
    assert math.isfinite(pl.remaining_length(x, y))
    p = pl.plan(x, y)
    assert p.shape == (10, 2)
    assert pl.obstacle_distance(*p[-1]) > pl.obstacle_distance(x, y)
    path = pl.remaining_path(x, y)
    assert np.allclose(path[-1], pl.goal)


def test_update_dynamic_reroutes_and_blocks():
    sc = load(TWO_WAYS)
    pl = GridPlanner(sc)
    short = pl.remaining_length(1.0, 0.6)
    assert short == pytest.approx(8.0, rel=0.1)
    assert pl.remaining_path(1.0, 0.6)[:, 1].max() < 1.2
    pl.update_dynamic(np.array([[5.0, 0.6, 0.4]]))  # a person in the short corridor
    assert pl.reachable(1.0, 0.6)
    detour = pl.remaining_path(1.0, 0.6)
    assert detour[:, 1].max() > 5.2  # round the top
    assert pl.remaining_length(1.0, 0.6) > short + 4.0
    # a second person closes the way round too
    pl.update_dynamic(np.array([[5.0, 0.6, 0.4], [5.0, 5.6, 0.4]]))
    assert not pl.reachable(1.0, 0.6)
    assert pl.remaining_length(1.0, 0.6) == math.inf
    p = pl.plan(1.0, 0.6)
    assert p.shape == (10, 2) and np.isfinite(p).all()
    # and gone again
    pl.update_dynamic(np.zeros((0, 3)))
    assert pl.remaining_length(1.0, 0.6) == pytest.approx(short)


HALLWAY = """
name: hallway
map:
  bounds: [0, 0, 12, 3]
start: [1.0, 1.5, 0.0]
goal: {x: 11.0, y: 1.5}
"""


def assert_same_field(pl: GridPlanner, ref: GridPlanner) -> None:
    assert np.array_equal(pl._w, ref._w)
    assert np.array_equal(pl.cost_to_go, ref.cost_to_go)
    assert pl._ux == ref._ux and pl._uy == ref._uy and pl._predl == ref._predl
    assert np.array_equal(pl.connected, ref.connected)


def test_moving_obstacle_updates_equal_a_full_rebuild():
    """A pedestrian walking across the path: each update (edge weights recomputed only
    around it) gives exactly the field of a planner built from scratch with it, and
    the plan goes round it wherever it stands; if an update were skipped or the
    window missed a changed move, the plan would run through the pedestrian."""
    sc = load(HALLWAY)
    pl = GridPlanner(sc)
    infl = pl.grid.inflation
    straight = pl.remaining_path(2.0, 1.5)
    assert np.abs(straight[:, 1] - 1.5).max() < 0.05
    for y in (0.2, 0.8, 1.5, 2.0, 2.8, 1.5):  # steps onto the path, across, and back
        person = np.array([[6.0, y, 0.25]])
        pl.update_dynamic(person)
        grid = OccupancyGrid(sc, exact_range=6 * pl.cost_decay)
        grid.set_dynamic(person)
        assert_same_field(pl, GridPlanner(sc, grid=grid))
        path = pl.remaining_path(2.0, 1.5)
        gap = np.hypot(path[:, 0] - 6.0, path[:, 1] - y).min() - 0.25
        assert gap > infl - pl.grid.resolution
        if abs(y - 1.5) < 0.6:
            assert np.abs(path[:, 1] - 1.5).max() > 0.3  # it goes round
    # and gone again: the static field, exactly
    pl.update_dynamic(None)
    assert_same_field(pl, GridPlanner(sc))
    assert np.array_equal(pl.remaining_path(2.0, 1.5), straight)


def test_unreachable_behind_static_walls_stands_still():
    sc = load(
        EMPTY.replace(
            "  bounds: [0, 0, 10, 8]",
            "  bounds: [0, 0, 10, 8]\n  walls:\n    - {start: [5, 0], end: [5, 8], thickness: 0.2}",
        )
    )
    pl = GridPlanner(sc)
    assert not pl.reachable(1.0, 1.0)
    assert pl.remaining_length(1.0, 1.0) == math.inf
    assert np.allclose(pl.plan(1.0, 1.0), [1.0, 1.0])
    assert np.allclose(pl.remaining_path(1.0, 1.0), [[1.0, 1.0]])


def test_preview_is_eight_points_quarter_metre_apart(empty):
    pv = empty.preview(1.0, 1.0)
    assert pv.shape == (8, 2)
    assert np.allclose(spacing([1.0, 1.0], pv), 0.25, rtol=0.02)
    assert np.allclose(empty.preview(8.4, 6.5)[-1], [8.5, 6.5])


def test_make_planner_picks_backend():
    pl = make_planner(load(EMPTY))
    assert isinstance(pl, GridPlanner) and isinstance(pl, Planner)


# -- OMPL ---------------------------------------------------------------------

OMPL_ROOM = """
name: ompl_room
map:
  bounds: [0, 0, 8, 5]
  cylinders:
    - {center: [4, 2.5], radius: 0.8}
start: [1.0, 2.5, 0.0]
goal: {x: 7.0, y: 2.5, theta: 0.0}
planner:
  backend: ompl
  ompl: {planner: PLANNER, curve: CURVE, time: 0.4}
"""


def ompl_scenario(planner="rrtstar", curve="reeds_shepp"):
    return load(OMPL_ROOM.replace("PLANNER", planner).replace("CURVE", curve))


@pytest.fixture(scope="module")
def ompl():
    return make_planner(ompl_scenario(), seed=3)


def test_ompl_finds_a_path_that_avoids_inflated_obstacles(ompl):
    assert isinstance(ompl, OmplPlanner) and isinstance(ompl, Planner)
    path = ompl.remaining_path(1.0, 2.5)
    assert np.allclose(path[0], [1.0, 2.5]) and np.allclose(path[-1], [7.0, 2.5], atol=1e-6)
    g = ompl.grid
    d = np.array([g.obstacle_distance(*q) for q in ompl.path[:, :2]])
    assert d.min() >= g.inflation - g.resolution
    assert 6.0 < ompl.length < 12.0
    assert ompl.remaining_length(1.0, 2.5) == pytest.approx(ompl.length, abs=1e-6)
    assert ompl.reachable(1.0, 2.5)


def test_ompl_plan_shape_and_spacing(ompl):
    p = ompl.plan(1.0, 2.5)
    assert p.shape == (10, 2)
    assert np.allclose(np.hypot(*np.diff(p, axis=0).T), PLAN_SPACING, rtol=0.05)
    assert math.hypot(*(p[0] - [1.0, 2.5])) == pytest.approx(PLAN_SPACING, rel=0.05)
    # from a point part-way along, the plan continues from its projection
    mid = ompl.path[len(ompl.path) // 2, :2]
    q = ompl.plan(*mid)
    assert np.linalg.norm(q[0] - mid) == pytest.approx(PLAN_SPACING, rel=0.1)
    assert ompl.remaining_length(*mid) < ompl.length
    assert np.allclose(ompl.plan(7.0, 2.5), [7.0, 2.5])


def test_ompl_is_deterministic_for_a_seed(ompl):
    again = make_planner(ompl_scenario(), seed=3)
    assert again.stopped_by == "checks"
    assert np.array_equal(again.path, ompl.path)


@pytest.mark.parametrize("curve", ["dubins", "se2"])
def test_ompl_rrtconnect_curves(curve):
    a = OmplPlanner(ompl_scenario("rrtconnect", curve), seed=1)
    b = OmplPlanner(ompl_scenario("rrtconnect", curve), seed=1)
    assert np.array_equal(a.path, b.path)
    d = np.array([a.grid.obstacle_distance(*q) for q in a.path[:, :2]])
    assert d.min() >= a.grid.inflation - a.grid.resolution
    a.update_dynamic(np.array([[4.0, 1.0, 0.3]]))  # documented no-op
    assert a.plan(1.0, 2.5).shape == (10, 2)


def test_ompl_failure_raises_planning_error():
    closed = OMPL_ROOM.replace(
        "  cylinders:\n    - {center: [4, 2.5], radius: 0.8}",
        "  walls:\n    - {start: [4, 0], end: [4, 5], thickness: 0.2}",
    )
    sc = load(
        closed.replace("PLANNER", "rrtconnect").replace("CURVE", "se2").replace("time: 0.4", "time: 0.1")
    )
    with pytest.raises(PlanningError, match="found no path"):
        OmplPlanner(sc)
    bad = ompl_scenario().model_copy(update={"start": ompl_scenario().start.model_copy(update={"x": 3.5})})
    with pytest.raises(PlanningError, match="start"):
        OmplPlanner(bad)
