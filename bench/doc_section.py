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
