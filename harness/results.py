"""Results on disk: one JSON line per episode, plus a per-episode ``.npz`` step log.

Layout of an output directory::

    DIR/results.jsonl           one line per finished episode (appended, flushed, fsynced)
    DIR/episodes/<id>.npz       the step log of that episode

A line is written only after its step log is in place, so a killed run
leaves at most a step log without a line (rerun, it is overwritten), never a
line without its log or half a line that is not detected: :func:`read_results`
skips a torn last line and says so.
"""

from __future__ import annotations

import json
import math
import os
import re
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from harness.errors import DataError

RESULTS_FILE = "results.jsonl"
EPISODES_DIR = "episodes"


def _clean(obj: Any) -> Any:
    """Make a record strict JSON: non-finite floats become None, numpy scalars Python."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item) and getattr(obj, "shape", None) == ():
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def to_json(record: dict[str, Any]) -> str:
    """A record as one line of strict JSON, as ``results.jsonl`` holds it (non-finite numbers as null)."""
    return json.dumps(_clean(record), allow_nan=False, sort_keys=False)


def safe_name(text: str) -> str:
    """A file-name-safe version of an episode id."""
    return re.sub(r"[^A-Za-z0-9_.=+-]", "_", text)[:200]


class ResultsWriter:
    """Appends episode results to ``DIR/results.jsonl`` and step logs to ``DIR/episodes``."""

    def __init__(self, out_dir: str | Path) -> None:
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / EPISODES_DIR).mkdir(exist_ok=True)
        self.path = self.dir / RESULTS_FILE

    def write(self, record: dict[str, Any], log: Any = None) -> dict[str, Any]:
        """Write the step log (if any), then append and flush the record line."""
        record = dict(record)
        if log is not None:
            rel = f"{EPISODES_DIR}/{safe_name(record['episode_id'])}.npz"
            log.save(self.dir / rel)
            record["steplog"] = rel
        line = to_json(record)
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(line + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        return record


def free_episode_id(out_dir: str | Path, episode_id: str) -> str:
    """``episode_id``, or ``episode_id-2``, ``-3``, ... if ``out_dir`` already holds that id or its step log.

    For ``sctest run --out``: running the same episode again into a directory
    records it beside the earlier one instead of overwriting the earlier
    one's step log (a batch never reuses an id: it resumes or refuses).
    """
    d = Path(out_dir)
    taken: set[str] = set()
    if (d / RESULTS_FILE).exists():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a torn last line: its id is not taken
            taken = {str(r.get("episode_id")) for r in iter_results(d)}

    def free(eid: str) -> bool:
        return eid not in taken and not (d / EPISODES_DIR / f"{safe_name(eid)}.npz").exists()

    eid, n = episode_id, 1
    while not free(eid):
        n += 1
        eid = f"{episode_id}-{n}"
    return eid


def read_results(path: str | Path) -> list[dict[str, Any]]:
    """Every record of a results file (or of ``DIR/results.jsonl``).

    A torn last line (the process died while writing it) is skipped with a
    warning; a malformed line elsewhere is an error naming the line.
    """
    return list(iter_results(path))


def iter_results(path: str | Path) -> Iterator[dict[str, Any]]:
    """Iterate the records of a results file (see :func:`read_results`)."""
    p = Path(path)
    if p.is_dir():
        p = p / RESULTS_FILE
    if not p.exists():
        raise DataError(f"{p}: no results file (run `sctest run` or `sctest batch` with --out first)")
    lines = p.read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            yield json.loads(line)
        except json.JSONDecodeError as e:
            if i == len(lines):
                warnings.warn(f"{p}:{i}: skipping a torn last line ({e.msg})", stacklevel=2)
                return
            raise DataError(f"{p}:{i}: malformed result line: {e.msg}") from None
