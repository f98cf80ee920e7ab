"""Writing a bench's own section of ``docs/performance.md`` (a rerun replaces that section only)."""

from __future__ import annotations

from pathlib import Path

PERF = Path(__file__).resolve().parent.parent / "docs" / "performance.md"


def write_section(heading: str, lines: list[str], path: Path = PERF) -> None:
    """Put ``## heading`` and ``lines`` in ``path``: replacing that section (to the next ``## ``), or last."""
    text = path.read_text() if path.exists() else "# Performance\n"
    section = "\n".join([f"## {heading}", *lines])
    start = text.find(f"\n## {heading}\n")
    if start < 0:  # append our section; other sections are never touched
        text = text.rstrip("\n") + "\n\n" + section
    else:  # replace only our own section, up to the next "## " heading
        end = text.find("\n## ", start + 1)
        text = text[: start + 1] + section + ("\n" + text[end + 1 :] if end >= 0 else "")
    path.write_text(text)


def cpu() -> str:
    """The processor a figure was measured on, e.g. ``"AMD EPYC, AVX2"``: one step differs 1.6x between them.

    (A BC training step, ``bench/fidelity.py``: 6.75 ms on the machine of
    2026-12-13, 10.6 ms on an AMD EPYC with AVX2 only on 2026-12-17.)
    """
    import platform

    info: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            info.setdefault(key.strip(), value.strip())  # the first processor's lines
    except OSError:
        pass
    name, flags = info.get("model name") or platform.machine(), set(info.get("flags", "").split())
    isa = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else ""
    return ", ".join(p for p in (name, isa) if p)
