"""Scenario files: every shipped file validates; each bad input gives its clear error."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from harness.errors import ConfigError, InfeasibleScenarioError
from harness.scenario import Scenario, load_scenario, scenario_from_text

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.yaml"))

GOOD = textwrap.dedent(
    """\
    name: small
    map:
      bounds: [0, 0, 6, 4]
      cylinders:
        - {center: [3.0, 1.0], radius: 0.3}
    start: [1.0, 2.0, 0.0]
    goal: {x: 5.0, y: 2.0, tolerance: 0.3}
    time_limit: 20
    """
)


def write(tmp_path: Path, text: str, name: str = "bad.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_shipped_scenario_validates(path: Path) -> None:
    sc = load_scenario(path)
    assert sc.name == path.stem
    assert "starter" in sc.tags


def test_at_least_eight_starter_scenarios() -> None:
    assert len(SCENARIOS) >= 8


def test_good_scenario_loads(tmp_path: Path) -> None:
    sc = load_scenario(write(tmp_path, GOOD, "good.yaml"))
    assert sc.rates.control == 10 and sc.rates.physics == 240 and sc.rates.substeps == 24
    assert sc.source.endswith("good.yaml")
    # bounds walls (4) are part of the static geometry
    assert len(sc.static_boxes()) == 4


def test_typo_key_names_file_line_path_and_suggests(tmp_path: Path) -> None:
    text = GOOD.replace("radius: 0.3", "radius: 0.3, radious: 0.2")
    with pytest.raises(ConfigError) as e:
        load_scenario(write(tmp_path, text))
    msg = str(e.value)
    assert "bad.yaml:5" in msg
    assert "map.cylinders[0].radious" in msg
    assert "did you mean 'radius'" in msg
    assert e.value.line == 5 and e.value.value == "radious"


def test_top_level_typo_reported_before_missing(tmp_path: Path) -> None:
    text = GOOD.replace("goal:", "gaol:")
    with pytest.raises(ConfigError) as e:
        load_scenario(write(tmp_path, text))
    assert "unknown key 'gaol'" in str(e.value)
    assert "did you mean 'goal'" in str(e.value)
    assert "bad.yaml:7" in str(e.value)


def test_unknown_key_without_suggestion_is_its_own_clause(tmp_path: Path) -> None:
    text = GOOD.replace("goal:", "map_extra: 1\ngoal:")
    with pytest.raises(ConfigError) as e:
        load_scenario(write(tmp_path, text))
    msg = str(e.value)
    assert "unknown key 'map_extra'; valid keys here: chair, criteria," in msg, msg
    assert "did you mean" not in msg


def test_negative_radius(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as e:
        load_scenario(write(tmp_path, GOOD.replace("radius: 0.3", "radius: -0.3")))
    msg = str(e.value)
    assert "bad.yaml:5" in msg and "map.cylinders[0].radius" in msg
    assert "-0.3" in msg and "greater than 0" in msg


def test_wrong_type(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as e:
        load_scenario(write(tmp_path, GOOD.replace("time_limit: 20", "time_limit: soon")))
    msg = str(e.value)
    assert "bad.yaml:8" in msg and "time_limit" in msg and "'soon'" in msg and "number" in msg


def test_malformed_yaml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as e:
        load_scenario(write(tmp_path, GOOD + "  oops: [1, 2\n"))
    assert "bad.yaml" in str(e.value) and "malformed YAML" in str(e.value)
    assert e.value.line is not None


def test_not_a_mapping(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="must be a mapping"):
        load_scenario(write(tmp_path, "- just\n- a list\n"))


def test_missing_file() -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_scenario("/nonexistent/x.yaml")


def test_unknown_metric_in_criteria(tmp_path: Path) -> None:
    text = GOOD + "criteria:\n  - {metric: colisions, max: 0}\n"
    with pytest.raises(ConfigError) as e:
        load_scenario(write(tmp_path, text))
    assert "criteria[0].metric" in str(e.value) and "colisions" in str(e.value)


def test_physics_rate_multiple(tmp_path: Path) -> None:
    text = GOOD + "rates: {control: 7, physics: 240}\n"
    with pytest.raises(ConfigError, match="whole multiple"):
        load_scenario(write(tmp_path, text))


def test_start_in_wall_is_refused(tmp_path: Path) -> None:
    text = GOOD.replace("start: [1.0, 2.0, 0.0]", "start: [3.0, 1.1, 0.0]")
    with pytest.raises(InfeasibleScenarioError) as e:
        load_scenario(write(tmp_path, text))
    msg = str(e.value)
    assert "bad.yaml" in msg and "start" in msg and "map.cylinders[0]" in msg


def test_unreachable_goal_is_refused(tmp_path: Path) -> None:
    # a wall across the whole room, between start and goal
    text = GOOD.replace(
        "  cylinders:",
        "  walls:\n    - {start: [4.0, 0.0], end: [4.0, 4.0], thickness: 0.2}\n  cylinders:",
    )
    with pytest.raises(InfeasibleScenarioError) as e:
        load_scenario(write(tmp_path, text))
    assert "unreachable" in str(e.value) and "bad.yaml" in str(e.value)


def test_doorway_narrower_than_chair_is_refused(tmp_path: Path) -> None:
    text = GOOD.replace(
        "  cylinders:",
        "  doorways:\n    - {start: [4.0, 0.0], end: [4.0, 4.0], center: 2.0, width: 0.6}\n  cylinders:",
    )
    with pytest.raises(InfeasibleScenarioError) as e:
        load_scenario(write(tmp_path, text))
    msg = str(e.value)
    assert "map.doorways[0].width" in msg and "0.6" in msg


def test_realize_is_seeded_and_stays_in_step() -> None:
    sc = scenario_from_text(
        GOOD + "randomize:\n  start: {xy: 0.2, theta: 0.1}\n  obstacles: {xy: 0.1}\n", check=False
    )
    a = sc.realize(np.random.default_rng(3))
    b = sc.realize(np.random.default_rng(3))
    c = sc.realize(np.random.default_rng(4))
    assert a.start == b.start and a.map.cylinders == b.map.cylinders
    assert a.start != c.start
    assert abs(a.start.x - 1.0) <= 0.2 and abs(a.start.theta) <= 0.1
    assert isinstance(a, Scenario) and a.randomize == sc.randomize


def test_moving_obstacle_positions() -> None:
    from harness.scenario import MovingObstacle

    m = MovingObstacle(path=[(0, 0), (2, 0)], speed=1.0, start_time=1.0, mode="pingpong")
    assert m.position(0.5) == (0.0, 0.0)
    assert m.position(2.0) == pytest.approx((1.0, 0.0))
    assert m.position(4.0) == pytest.approx((1.0, 0.0))  # on its way back
    once = MovingObstacle(path=[(0, 0), (2, 0)], speed=1.0, mode="once")
    assert once.position(10.0) == pytest.approx((2.0, 0.0))


def test_the_full_example_of_docs_scenarios_md_validates(tmp_path: Path) -> None:
    """Every field of the documented example, feasibility included (sctest validate)."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "scenarios.md").read_text()
    text = doc.split("```yaml\n", 1)[1].split("```", 1)[0]
    for key in ("walls:", "boxes:", "cylinders:", "doorways:", "moving:", "randomize:", "termination:"):
        assert key in text
    f = tmp_path / "example.yaml"
    f.write_text(text)
    sc = load_scenario(f)
    assert sc.map.walls and sc.map.boxes and sc.map.cylinders and sc.map.doorways and sc.map.moving
