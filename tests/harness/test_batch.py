"""The batch runner: executors agree, nothing is lost, failures are data."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from batch_doubles import write_suite

from harness.batch import Progress, repair_results, run_suite
from harness.cli import main
from harness.errors import HarnessError
from harness.results import read_results
from harness.stats import TIMING_METRICS
from harness.steplog import StepLog
from harness.suite import load_suite

FAKE = "batch_doubles:fake_episode"
HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


def _by_id(out: Path) -> dict[str, dict]:
    return {r["episode_id"]: r for r in read_results(out)}


def _comparable(r: dict) -> dict:
    m = {k: v for k, v in r["metrics"].items() if k not in TIMING_METRICS}
    return {
        "metrics": m,
        "verdict": r["verdict"],
        "criteria": r["criteria"],
        "end_reason": r["end_reason"],
        "status": r["status"],
        "seed": r["seed"],
        "repetition": r["repetition"],
    }


def _assert_same(a: dict[str, dict], b: dict[str, dict], what: str) -> None:
    assert set(a) == set(b), f"{what}: different episodes"
    for eid in a:
        ca, cb = _comparable(a[eid]), _comparable(b[eid])
        diff = {
            k: (ca["metrics"].get(k), cb["metrics"].get(k))
            for k in ca["metrics"]
            if ca["metrics"].get(k) != cb["metrics"].get(k)
        }
        assert ca == cb, f"{what}: episode {eid} differs; metrics (a, b): {diff}"


def test_a_pool_worker_starts_its_next_episode_while_the_caller_records_the_last(tmp_path, monkeypatch):
    """The pool hands a worker its next episode before yielding the finished one (not after)."""
    from harness.batch import plan
    from harness.executors import make_executor

    marks = tmp_path / "marks"
    marks.mkdir()
    monkeypatch.setenv("SCTEST_TEST_MARKS", str(marks))
    suite_file = write_suite(tmp_path, arbiters=["safe"], seeds=[0], repetitions=1)
    _, specs = plan(suite_file, check=False)
    assert len(specs) == 2
    run = make_executor("process", workers=1, episode_fn=FAKE).run(specs, lambda spec: None)
    next(run)  # the generator now waits, as it does while the batch writes the record and step log
    deadline = time.monotonic() + 60
    while len(list(marks.iterdir())) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    started = len(list(marks.iterdir()))
    rest = list(run)
    assert started == 2, "the worker sat idle while the caller recorded the previous episode"
    assert len(rest) == 1


def test_serial_and_process_pool_give_identical_results(tmp_path):
    suite = write_suite(tmp_path, arbiters=["safe", "risky"], seeds=[0, 1], repetitions=2)
    s1 = run_suite(suite, tmp_path / "serial", executor="serial", episode_fn=FAKE, check=False)
    s2 = run_suite(suite, tmp_path / "pool", executor="process", workers=2, episode_fn=FAKE, check=False)
    assert s1.planned == s2.planned == 2 * 1 * 2 * 2 * 2
    assert s1.ran == s2.ran == s1.planned
    _assert_same(_by_id(tmp_path / "serial"), _by_id(tmp_path / "pool"), "serial vs process")
    assert [c.verdict for c in s1.cells] == [c.verdict for c in s2.cells]
    # the steplogs are written beside the results
    for r in read_results(tmp_path / "pool"):
        assert (tmp_path / "pool" / r["steplog"]).exists()


def test_ray_local_instance_gives_identical_results(tmp_path):
    pytest.importorskip("ray")
    suite = write_suite(tmp_path, arbiters=["safe", "risky"], seeds=[0], repetitions=2)
    run_suite(suite, tmp_path / "serial", executor="serial", episode_fn=FAKE, check=False)
    s = run_suite(suite, tmp_path / "ray", executor="ray", workers=2, episode_fn=FAKE, check=False)
    assert s.executor == "ray" and s.ran == s.planned == 8
    _assert_same(_by_id(tmp_path / "serial"), _by_id(tmp_path / "ray"), "serial vs ray")


def test_failing_components_are_recorded_and_the_batch_goes_on(tmp_path):
    suite = write_suite(
        tmp_path, arbiters=["safe", "raise", "hang", "die"], seeds=[0], repetitions=1, scenarios=["room_a"]
    )
    s = run_suite(
        suite, tmp_path / "out", executor="process", workers=2, timeout=2.0, episode_fn=FAKE, check=False
    )
    recs = {r["arbiter"]: r for r in read_results(tmp_path / "out")}
    assert set(recs) == {"safe", "raise", "hang", "die"}
    assert recs["safe"]["status"] == "ok"
    raised = recs["raise"]
    assert raised["status"] == "error" and raised["verdict"] == "error"
    assert raised["error"]["type"] == "RuntimeError"
    assert "blew up on purpose" in raised["error"]["traceback"]
    hung = recs["hang"]
    assert hung["error"]["type"] == "EpisodeTimeout"
    assert "fake_episode" in hung["error"]["traceback"], "the hung worker's stack should be dumped"
    died = recs["die"]
    assert died["error"]["type"] == "WorkerDied" and "SIGKILL" in died["error"]["message"]
    assert s.errors == 3 and s.exit_code == 3
    assert {c.arbiter: c.verdict for c in s.cells} == {
        "safe": "pass",
        "raise": "error",
        "hang": "error",
        "die": "error",
    }


def test_serial_executor_times_out_a_hung_episode(tmp_path):
    suite = write_suite(tmp_path, arbiters=["hang", "safe"], seeds=[0], repetitions=1, scenarios=["room_a"])
    run_suite(suite, tmp_path / "out", executor="serial", timeout=0.5, episode_fn=FAKE, check=False)
    recs = {r["arbiter"]: r for r in read_results(tmp_path / "out")}
    assert recs["hang"]["error"]["type"] == "EpisodeTimeout"
    assert (
        "time.sleep" in recs["hang"]["error"]["traceback"]
        or "fake_episode" in recs["hang"]["error"]["traceback"]
    )
    assert recs["safe"]["status"] == "ok"


def test_an_unbuildable_component_is_an_error_record(tmp_path):
    suite = write_suite(tmp_path, arbiters=["safe"], seeds=[0], repetitions=1, scenarios=["room_a"])
    text = suite.read_text().replace(
        "{name: passthrough, label: safe}", "{name: passthrough, label: safe, params: {gain: 2}}"
    )
    suite.write_text(text)
    s = run_suite(suite, tmp_path / "out", executor="serial", episode_fn=FAKE, check=False)
    (rec,) = read_results(tmp_path / "out")
    assert rec["status"] == "error" and rec["error"]["phase"] == "arbiter"
    assert "gain" in rec["error"]["message"]
    assert s.exit_code == 3


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "harness.cli", *args]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), str(ROOT), env.get("PYTHONPATH", "")])
    return env


def test_sigkill_then_resume_completes_with_no_duplicate_and_no_gap(tmp_path):
    suite = write_suite(tmp_path, users=["slow"], arbiters=["safe", "risky"], seeds=[0, 1, 2], repetitions=2)
    planned = {s.episode_id for s in load_suite(suite, check=False).episodes()}
    out = tmp_path / "out"
    args = _cli("batch", str(suite), "--out", str(out), "--workers", "2", "--episode-fn", FAKE, "--no-check")
    proc = subprocess.Popen(args, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    results = out / "results.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if results.exists() and len(results.read_bytes().splitlines()) >= 4:
            break
        if proc.poll() is not None:
            pytest.fail(f"the batch ended before it could be killed: {proc.stderr.read().decode()}")
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    first = read_results(out)
    assert 4 <= len(first) < len(planned), "the kill should land half way"
    # a torn last line, as if the kill had landed while a line was written
    with open(results, "a") as fh:
        fh.write('{"episode_id": "torn')
    rc = subprocess.run(args + ["--resume", "--quiet"], env=_env(), capture_output=True, timeout=300)
    assert rc.returncode in (0, 1), rc.stderr.decode()
    ids = [r["episode_id"] for r in read_results(out)]
    assert len(ids) == len(set(ids)), "duplicate episodes after resume"
    assert set(ids) == planned, f"missing: {planned - set(ids)}"
    assert {r["episode_id"]: r for r in first}.keys() <= set(ids)
    for line in results.read_text().splitlines():
        json.loads(line)


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_text()
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_a_killed_batch_leaves_no_worker_behind_even_a_hung_one(tmp_path):
    suite = write_suite(
        tmp_path, arbiters=["hang", "hang_too"], seeds=[0], repetitions=1, scenarios=["room_a"]
    )
    args = _cli(
        "batch",
        str(suite),
        "--out",
        str(tmp_path / "out"),
        "--workers",
        "2",
        "--episode-fn",
        FAKE,
        "--no-check",
    )
    proc = subprocess.Popen(args, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    workers: list[int] = []
    helpers: list[int] = []
    while len(workers) < 2 and time.monotonic() < deadline:
        # spawned workers are the batch's children; forkserver ones the forkserver's
        helpers = [p for p in _children(proc.pid) if "forkserver" in _cmdline(p)]
        workers = [p for p in _children(proc.pid) if "spawn_main" in _cmdline(p)]
        workers += [p for h in helpers for p in _children(h)]
        time.sleep(0.1)
    assert len(workers) >= 2, "the workers did not start"
    time.sleep(1.0)  # both are now inside their hung episode
    workers += helpers
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 20
    while any(_alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [(p, _cmdline(p)[:80]) for p in workers if _alive(p)]
    assert not left, f"orphaned workers outlived the killed batch: {left}"


def test_resume_refuses_results_recorded_under_another_configuration(tmp_path):
    suite = write_suite(tmp_path, arbiters=["safe"], seeds=[0], repetitions=1, scenarios=["room_a"])
    run_suite(suite, tmp_path / "out", executor="serial", episode_fn=FAKE, check=False)
    sc = tmp_path / "sc" / "room_a.yaml"
    sc.write_text(sc.read_text().replace("time_limit: 10", "time_limit: 11"))
    with pytest.raises(HarnessError, match="another configuration"):
        run_suite(suite, tmp_path / "out", executor="serial", resume=True, episode_fn=FAKE, check=False)


def test_existing_results_need_resume_or_overwrite(tmp_path):
    suite = write_suite(tmp_path, arbiters=["safe"], seeds=[0], repetitions=1, scenarios=["room_a"])
    run_suite(suite, tmp_path / "out", executor="serial", episode_fn=FAKE, check=False)
    with pytest.raises(HarnessError, match="--resume"):
        run_suite(suite, tmp_path / "out", executor="serial", episode_fn=FAKE, check=False)
    again = run_suite(suite, tmp_path / "out", executor="serial", resume=True, episode_fn=FAKE, check=False)
    assert again.ran == 0 and again.skipped == 1
    fresh = run_suite(
        suite, tmp_path / "out", executor="serial", overwrite=True, episode_fn=FAKE, check=False
    )
    assert fresh.ran == 1 and len(read_results(tmp_path / "out")) == 1


def test_resume_runs_only_the_new_seeds_of_an_extended_suite(tmp_path):
    suite = write_suite(tmp_path, arbiters=["safe"], seeds=[0], repetitions=2, scenarios=["room_a"])
    run_suite(suite, tmp_path / "out", executor="serial", episode_fn=FAKE, check=False)
    suite.write_text(suite.read_text().replace("seeds: [0]", "seeds: [0, 1]"))
    s = run_suite(suite, tmp_path / "out", executor="serial", resume=True, episode_fn=FAKE, check=False)
    assert (s.skipped, s.ran, s.planned) == (2, 2, 4)


def test_repair_results_cuts_only_a_torn_tail(tmp_path):
    p = tmp_path / "results.jsonl"
    p.write_text('{"a": 1}\n{"b": 2}\n')
    assert not repair_results(p)
    with open(p, "a") as fh:
        fh.write('{"c": ')
    with pytest.warns(UserWarning, match="torn"):
        assert repair_results(p)
    assert p.read_text() == '{"a": 1}\n{"b": 2}\n'


def test_progress_bar_shows_done_failures_and_eta():
    buf = io.StringIO()
    bar = Progress(10, done=2, stream=buf, enabled=True)
    bar.update({"verdict": "fail", "status": "ok"})
    bar.update({"verdict": "error", "status": "error"})
    bar.draw()
    line = buf.getvalue().split("\r")[-1]
    assert "4/10 episodes" in line and "1 failed" in line and "1 errors" in line and "ETA" in line
    quiet = io.StringIO()  # not a terminal: silent
    Progress(3, stream=quiet).update({"verdict": "pass"})
    assert quiet.getvalue() == ""


def test_cli_batch_quiet_prints_nothing_and_exits_with_the_verdict(tmp_path, capsys):
    suite = write_suite(tmp_path, arbiters=["risky"], seeds=[0, 1], repetitions=2, scenarios=["room_a"])
    rc = main(
        [
            "batch",
            str(suite),
            "--out",
            str(tmp_path / "out"),
            "--executor",
            "serial",
            "--quiet",
            "--episode-fn",
            FAKE,
            "--no-check",
        ]
    )
    assert capsys.readouterr().out == ""
    assert rc == 1  # "risky" collides: the default criterion (every episode passes) fails
    rc = main(
        [
            "batch",
            str(suite),
            "--out",
            str(tmp_path / "out"),
            "--executor",
            "serial",
            "--resume",
            "--episode-fn",
            FAKE,
            "--no-check",
        ]
    )
    out = capsys.readouterr().out
    assert "4 already recorded" in out and "results:" in out and rc == 1


def test_cli_batch_dry_run_lists_the_cells(tmp_path, capsys):
    suite = write_suite(tmp_path, arbiters=["a1", "a2"], users=["u1"], seeds=[0, 1], repetitions=3)
    assert main(["batch", str(suite), "--dry-run", "--no-check"]) == 0
    out = capsys.readouterr().out
    assert "4 cells x 2 seeds x 3 repetitions = 24 episodes" in out


def test_a_bad_episode_fn_is_refused_before_the_batch_starts(tmp_path, capsys):
    suite = write_suite(tmp_path, arbiters=["safe"], seeds=[0], repetitions=1, scenarios=["room_a"])
    out = tmp_path / "out"
    assert main(["batch", str(suite), "--out", str(out), "--episode-fn", "myloop", "--no-check"]) == 2
    err = capsys.readouterr().err
    assert "--episode-fn: cannot load episode function 'myloop': not an import string" in err
    assert main(["batch", str(suite), "--out", str(out), "--episode-fn", "batch_doubles:fake_episod"]) == 2
    assert "did you mean 'fake_episode'?" in capsys.readouterr().err
    assert not out.exists()  # nothing started, no error records
    with pytest.raises(HarnessError, match="episode_fn: .* is a str, not a function"):
        run_suite(suite, out, executor="serial", episode_fn="harness.episode:RESULT_SCHEMA", check=False)


# ---------------------------------------------------------------------------
# Real episodes (harness.episode.run_episode, pybullet)

REAL_SUITE = """\
name: real
scenarios: [sc/room_a.yaml]
users: [planner, "synthetic:tremor"]
arbiters: [passthrough, cbf_qp]
seeds: [0, 1]
"""

BAD_ARBITERS = """\
import math
import time

from harness.types import Command


class _Base:
    def reset(self, scenario):
        self.n = 0

    def __call__(self, obs, user):
        self.n += 1
        if self.n > 5:
            return self.misbehave(obs, user)
        return Command(user.v, user.omega)


class Raises(_Base):
    def misbehave(self, obs, user):
        return 1 / 0


class ReturnsNaN(_Base):
    def misbehave(self, obs, user):
        return Command(math.nan, 0.0)


class Hangs(_Base):
    def misbehave(self, obs, user):
        time.sleep(600)
"""


def _real_suite(tmp_path: Path, text: str = REAL_SUITE) -> Path:
    write_suite(tmp_path, scenarios=["room_a"])
    p = tmp_path / "real.yaml"
    p.write_text(text)
    return p


def test_real_episodes_are_identical_serial_process_and_ray(tmp_path):
    suite = _real_suite(tmp_path)
    runs = {}
    for ex in ("serial", "process", "ray"):
        if ex == "ray":
            pytest.importorskip("ray")
        s = run_suite(suite, tmp_path / ex, executor=ex, workers=2)
        assert s.errors == 0 and s.ran == 8
        runs[ex] = _by_id(tmp_path / ex)
    assert any(r["verdict"] == "pass" for r in runs["serial"].values())
    _assert_same(runs["serial"], runs["process"], "serial vs process (real episodes)")
    _assert_same(runs["serial"], runs["ray"], "serial vs ray (real episodes)")


def test_real_arbiters_that_raise_return_nan_or_hang_are_errors_and_the_batch_goes_on(tmp_path, monkeypatch):
    pkg = tmp_path / "lib" / "sctest_e2e"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "arbiters.py").write_text(BAD_ARBITERS)
    monkeypatch.syspath_prepend(str(tmp_path / "lib"))
    text = REAL_SUITE.replace(
        "arbiters: [passthrough, cbf_qp]",
        "arbiters: [passthrough, {name: 'sctest_e2e.arbiters:Raises', label: raises},\n"
        "  {name: 'sctest_e2e.arbiters:ReturnsNaN', label: nan},\n"
        "  {name: 'sctest_e2e.arbiters:Hangs', label: hangs}]",
    ).replace("seeds: [0, 1]", "seeds: [0]\ntimeout: 4")
    suite = _real_suite(tmp_path, text)
    s = run_suite(suite, tmp_path / "out", executor="process", workers=2)
    recs = {(r["user"], r["arbiter"]): r for r in read_results(tmp_path / "out")}
    assert len(recs) == 8 and s.ran == 8
    for user in ("planner", "synthetic:tremor"):
        assert recs[(user, "passthrough")]["status"] == "ok"
        raised = recs[(user, "raises")]
        assert raised["status"] == "error" and raised["error"]["step"] == 5
        assert "ZeroDivisionError" in raised["error"]["traceback"]
        log = StepLog.load(tmp_path / "out" / raised["steplog"])
        assert len(log) == 5, "the steps before the error are kept"
        nan = recs[(user, "nan")]
        assert nan["status"] == "error" and "non-finite" in nan["error"]["message"]
        hung = recs[(user, "hangs")]
        assert hung["error"]["type"] == "EpisodeTimeout" and "arbiters.py" in hung["error"]["traceback"]
    assert {c.arbiter: c.verdict for c in s.cells if c.user == "planner"} == {
        "passthrough": "pass",
        "raises": "error",
        "nan": "error",
        "hangs": "error",
    }


@pytest.mark.slow
def test_real_batch_killed_and_resumed_has_every_episode_once(tmp_path):
    suite = _real_suite(tmp_path, REAL_SUITE.replace("seeds: [0, 1]", "seeds: [0, 1, 2, 3]"))
    planned = {s.episode_id for s in load_suite(suite).episodes()}
    out = tmp_path / "out"
    args = _cli("batch", str(suite), "--out", str(out), "--workers", "2")
    proc = subprocess.Popen(args, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    results = out / "results.jsonl"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if results.exists() and len(results.read_bytes().splitlines()) >= 5:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert len(read_results(out)) < len(planned)
    subprocess.run(args + ["--resume", "--quiet"], env=_env(), timeout=600)
    ids = [r["episode_id"] for r in read_results(out)]
    assert len(ids) == len(set(ids)) and set(ids) == planned
    serial = run_suite(suite, tmp_path / "serial", executor="serial")
    assert serial.errors == 0
    _assert_same(_by_id(tmp_path / "serial"), _by_id(out), "killed-and-resumed vs serial")


def test_shards_split_the_plan_and_together_make_the_whole(tmp_path):
    suite = write_suite(tmp_path, arbiters=["safe", "risky"], seeds=[0, 1, 2], repetitions=1)
    whole = {s.episode_id for s in load_suite(suite, check=False).episodes()}
    for i in (1, 2, 3):
        run_suite(
            suite,
            tmp_path / "out",
            executor="serial",
            episode_fn=FAKE,
            check=False,
            shard=(i, 3),
            resume=True,
        )
    ids = [r["episode_id"] for r in read_results(tmp_path / "out")]
    assert sorted(ids) == sorted(whole)
    assert main(["batch", str(suite), "--dry-run", "--no-check", "--shard", "4/3"]) == 2


def test_the_demo_starts_over_when_its_earlier_run_was_made_under_another_configuration(tmp_path, capsys):
    """`make demo` after an update: a stale runs/demo is replaced, not an error; a plain resume refuses it."""
    from harness.demo import main as demo
    from harness.errors import StaleResultsError

    suite = write_suite(tmp_path, arbiters=["safe"], seeds=[0], repetitions=1)
    out = tmp_path / "demo"
    assert demo(["--suite", str(suite), "--out", str(out), "--executor", "serial"]) == 0
    first = _by_id(out)
    sc = tmp_path / "sc" / "room_a.yaml"
    sc.write_text(sc.read_text().replace("time_limit: 10", "time_limit: 12"))  # the scenario changed
    with pytest.raises(StaleResultsError, match="another configuration"):
        run_suite(suite, out, executor="serial", resume=True, check=False)
    capsys.readouterr()
    assert demo(["--suite", str(suite), "--out", str(out), "--executor", "serial"]) == 0
    assert "starting over" in capsys.readouterr().out
    again = _by_id(out)
    assert set(again) == set(first) and (out / "report.html").exists()
