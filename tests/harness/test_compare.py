"""``sctest compare``: two runs cell by cell, exact tests, Holm's adjustment, the exit status for CI."""

from __future__ import annotations

import json

import pytest

from harness.cli import main
from harness.compare import _holm, compare_runs
from harness.errors import ConfigError, DataError
from harness.results import ResultsWriter


def _record(eid: str, scenario: str, arbiter: str, *, success: bool, collisions: int = 0,
            ok: bool = True, clearance: float = 0.5) -> dict:
    return {
        "schema": "sctest.episode/1", "episode_id": eid, "scenario": scenario, "user": "planner",
        "arbiter": arbiter, "seed": int(eid.rsplit("s", 1)[-1]), "repetition": 0,
        "status": "ok" if ok else "error", "verdict": ("pass" if success and not collisions else "fail")
        if ok else "error", "end_reason": "goal" if success else "stuck",
        "metrics": {"success": success, "collision_count": collisions, "min_clearance": clearance}
        if ok else {},
        "criteria": [],
    }


def _run(d, cells: dict[tuple[str, str], list[tuple[bool, int, bool]]]) -> None:
    w = ResultsWriter(d)
    for (scenario, arbiter), outcomes in cells.items():
        for seed, (success, collisions, ok) in enumerate(outcomes):
            w.write(_record(f"{scenario}__planner__{arbiter}__s{seed}", scenario, arbiter, success=success,
                            collisions=collisions, ok=ok))


GOOD = [(True, 0, True)] * 20


def test_a_cell_that_got_worse_is_found_and_fails_the_comparison(tmp_path, capsys) -> None:
    base, new = tmp_path / "base", tmp_path / "new"
    worse = [(True, 1, True)] * 12 + [(True, 0, True)] * 8  # 12 of the same 20 seeds now collide
    slightly = [(True, 0, True)] * 19 + [(False, 0, True)]  # one episode of 20: not a change one can tell
    _run(base, {("door", "cbf"): GOOD, ("hall", "cbf"): GOOD, ("room", "cbf"): GOOD, ("old", "cbf"): GOOD})
    _run(new, {("door", "cbf"): worse, ("hall", "cbf"): slightly, ("room", "cbf"): GOOD,
               ("new", "cbf"): GOOD})
    res = compare_runs(base, new)
    cells = {c["scenario"]: c for c in res["cells"]}
    assert set(cells) == {"door", "hall", "room"} and res["only_in_base"] == ["old/planner/cbf"]
    assert res["only_in_new"] == ["new/planner/cbf"]
    door = cells["door"]["rates"]
    assert door["collision"]["change"] == "worse" and door["collision"]["test"] == "paired"
    assert door["collision"]["changed_up"] == 12 and door["collision"]["base"]["k"] == 0
    assert door["pass"]["change"] == "worse" and door["success"]["change"] == "same"
    assert cells["door"]["change"] == "worse" and cells["hall"]["change"] == "same"
    assert cells["room"]["change"] == "same" and res["worse"] == 1
    # the CLI: the worse cell named, exit 1 for a CI gate, Markdown and JSON written
    rc = main(["compare", str(base), str(new), "--out", str(tmp_path / "c.md"),
               "--json", str(tmp_path / "c.json")])
    out = capsys.readouterr().out
    assert rc == 1 and "WORSE  door / planner / cbf: collision 0/20 -> 12/20" in out
    assert "3 cells compared: 1 worse, 0 better; 1 only in BASE; 1 only in NEW" in out
    assert "| worse | door | planner | cbf |" in (tmp_path / "c.md").read_text()
    assert json.loads((tmp_path / "c.json").read_text())["worse"] == 1
    # the other way round the same cell got better: exit 0
    assert main(["compare", str(new), str(base)]) == 0
    assert "BETTER door / planner / cbf" in capsys.readouterr().out


def test_unpaired_runs_use_fishers_test_and_errors_count(tmp_path) -> None:
    base, new = tmp_path / "base", tmp_path / "new"
    _run(base, {("door", "mpc"): GOOD})
    w = ResultsWriter(new)  # other seeds: not paired
    for s in range(20):
        w.write(_record(f"door__planner__mpc__s{100 + s}", "door", "mpc", success=True, ok=s < 10))
    t = compare_runs(base, new)["cells"][0]["rates"]
    assert t["error"]["test"] == "unpaired" and (t["error"]["base"]["k"], t["error"]["new"]["k"]) == (0, 10)
    assert t["error"]["change"] == "worse" and t["success"]["new"]["n"] == 10  # rates over the ok episodes
    assert t["success"]["change"] == "same"


def test_holm_keeps_the_familywise_error_and_bad_input_is_clear(tmp_path) -> None:
    assert _holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert _holm([0.5, 0.001]) == pytest.approx([0.5, 0.002])
    with pytest.raises(DataError, match="no such run directory"):
        compare_runs(tmp_path / "nope", tmp_path)
    _run(tmp_path / "a", {("door", "cbf"): GOOD})
    _run(tmp_path / "b", {("hall", "cbf"): GOOD})
    with pytest.raises(DataError, match="no cell .* in common"):
        compare_runs(tmp_path / "a", tmp_path / "b")
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b")]) == 2


def test_episodes_pair_by_seed_even_when_a_labelled_components_parameters_changed(tmp_path, capsys) -> None:
    # a suite that keeps a component's label while its parameters change gives other episode ids (their hash
    # covers the parameters) but the same seeds: still paired
    base, new = tmp_path / "base", tmp_path / "new"
    wb, wn = ResultsWriter(base), ResultsWriter(new)
    for s in range(20):
        rb = _record(f"door__planner__cbf__s{s}", "door", "cbf", success=True)
        rn = _record(f"door__planner__cbf__s{s}", "door", "cbf", success=True, collisions=int(s < 12))
        rb["episode_id"] += "r0-aaaa"
        rn["episode_id"] += "r0-bbbb"
        wb.write(rb)
        wn.write(rn)
    res = compare_runs(base, new)
    t = res["cells"][0]["rates"]["collision"]
    assert t["test"] == "paired" and t["changed_up"] == 12 and t["change"] == "worse"
    with pytest.raises(ConfigError, match="unknown metric.*min_clearence.*did you mean 'min_clearance'"):
        compare_runs(base, new, metrics=["min_clearence"])
    assert main(["compare", str(base), str(base)]) == 0
    assert "BASE and NEW are the same run" in capsys.readouterr().err
