"""A disk cache of new persons' style codes and own heads (``lord:demos=PATH``), shared by every process.

Finding a new person's code takes seconds (``user.embed_demos``: 2-5 s at
K = 1-10 on one thread), and every process that makes the user needs it:
each worker of a batch, each seed of an evaluation, each resumed run. The
code is a deterministic function of the model's weights, the person's
demonstrations and the embedding's settings, so it is computed once and
kept on disk under

    $SCTEST_CACHE/lord-codes/<key>.npy      (default ~/.cache/sctest, or $XDG_CACHE_HOME/sctest)

where ``key`` is the SHA-256 of the weights file's bytes, the demonstrations'
content hash, ``k``, ``method``, ``steps``, ``prior``, a digest of
``embed_demos``'s source and :data:`EMBED_VERSION` (bump it when something
``embed_demos`` calls changes what it computes). A new person's own head
(``user.adapt_head``, ``method: adapt``) lies there too, flat (weight then
bias), under a key that adds ``adapt_steps``, its rate and pull and a
digest of ``adapt_head``'s source. ``SCTEST_CACHE=off`` turns the cache off. A file
that cannot be read back as a finite code of the model's size is computed
again and replaced; a directory that cannot be written is skipped with one
warning (the code is then computed in every process, as without a cache).
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

#: Bumped whenever ``embed_demos`` computes a code differently: codes cached by another version are not used.
EMBED_VERSION = 2  # 2: the key covers the networks' and features' files too (user.EMBED_FILES)
OFF = ("off", "0", "false", "no")

_DIGESTS: dict[tuple[str, int, int], str] = {}
_warned: list[str] = []


def cache_root() -> Path | None:
    """The cache directory: ``$SCTEST_CACHE``, else ``$XDG_CACHE_HOME/sctest`` or ``~/.cache/sctest``.

    None when ``SCTEST_CACHE`` is ``off``.
    """
    v = os.environ.get("SCTEST_CACHE")
    if v is not None and v.strip().lower() in OFF:
        return None
    if v:
        return Path(v).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "sctest"


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's bytes, computed once per process and file version (path, size, mtime)."""
    p = Path(path).resolve()
    st = p.stat()
    key = (str(p), st.st_size, st.st_mtime_ns)
    if key not in _DIGESTS:
        h = hashlib.sha256()
        with p.open("rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        _DIGESTS[key] = h.hexdigest()
    return _DIGESTS[key]


def code_key(weights: str | Path, demos_hash: str, **settings: Any) -> str:
    """The cache key of a code: the weights' bytes, the demonstrations and every setting that changes it."""
    text = json.dumps(
        {"version": EMBED_VERSION, "weights": file_digest(weights), "demos": demos_hash, **settings},
        sort_keys=True,
    )
    return hashlib.sha256(text.encode()).hexdigest()


def _warn_once(text: str) -> None:
    if text not in _warned:
        _warned.append(text)
        warnings.warn(text, RuntimeWarning, stacklevel=3)


def cached_code(key: str, size: int, compute: Callable[[], np.ndarray]) -> np.ndarray:
    """The code stored under ``key``, else ``compute()`` stored there (written atomically)."""
    root = cache_root()
    if root is None:
        return compute()
    path = root / "lord-codes" / f"{key}.npy"
    if path.exists():
        try:
            code = np.load(path, allow_pickle=False)
            if code.shape == (size,) and np.all(np.isfinite(code)):
                return code.astype(np.float32)
        except (OSError, ValueError):
            pass  # unreadable: computed again and replaced below
    code = np.asarray(compute(), dtype=np.float32)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        with tmp.open("wb") as f:
            np.save(f, code, allow_pickle=False)
        os.replace(tmp, path)
    except OSError as e:
        _warn_once(f"{path.parent}: cannot cache style codes there ({e.strerror}); set SCTEST_CACHE to a "
                   "writable directory, or SCTEST_CACHE=off")
    return code
