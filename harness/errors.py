"""One exception family for the whole product.

Every error a user can cause says *where* (file, line, YAML path), *what*
(the bad value) and *what would be valid*, so a typo in a scenario file costs
one read of the message, not a debugging session.
"""

from __future__ import annotations

from typing import Any


class HarnessError(Exception):
    """Base class of every error the harness raises on purpose."""


class ConfigError(HarnessError, ValueError):
    """A configuration file or block is invalid.

    Attributes:
        file: path of the offending file, or ``None`` for in-memory configs.
        line: 1-based line of the offending node, or ``None`` when unknown.
        path: dotted YAML path such as ``obstacles[2].radius``.
        value: the offending value (``None`` when the key is missing).
        expected: what would have been valid, in words.
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        line: int | None = None,
        path: str = "",
        value: Any = None,
        expected: str = "",
    ) -> None:
        self.file = file
        self.line = line
        self.path = path
        self.value = value
        self.expected = expected
        self.reason = message
        #: further errors of the same input, each a ConfigError (a file's other schema errors)
        self.more: list[ConfigError] = []
        super().__init__(self._render())

    def _render(self) -> str:
        where = ""
        if self.file:
            where = str(self.file)
            if self.line is not None:
                where += f":{self.line}"
        head = " ".join(x for x in (where, self.path) if x)
        text = f"{head}: {self.reason}" if head else self.reason
        if self.expected and self.expected not in text:
            text += f" (expected {self.expected})"
        return text


class InfeasibleScenarioError(ConfigError):
    """The scenario validates but cannot be driven (start in an obstacle, goal unreachable, ...)."""


class UnknownComponentError(HarnessError, LookupError):
    """A component name that the registry cannot resolve.

    Attributes:
        kind: ``"arbiter"``, ``"user"``, ``"episode function"``, ...
        name: the name or import string as given.
        known: the registered names of that kind (empty for kinds without a registry).
        reason: for an import string, what failed (the module, or the attribute);
            empty for an unknown short name.
    """

    def __init__(self, kind: str, name: str, known: list[str], hint: str = "", *, reason: str = "") -> None:
        import difflib

        self.kind = kind
        self.name = name
        self.known = sorted(known)
        self.reason = reason
        names = ", ".join(self.known)
        if reason:
            parts = [f"cannot load {kind} {name!r}: {reason}"]
            if names:
                parts.append(f"known {kind}s: {names}")
        else:
            parts = [f"unknown {kind} {name!r}"]
            close = difflib.get_close_matches(name, self.known, n=3, cutoff=0.5)
            if close:
                parts.append(f"did you mean {', '.join(repr(c) for c in close)}?")
            parts.append(f"known {kind}s: {names or '(none)'}")
            parts.append("or give an import string 'package.module:Class'")
        msg = join_clauses(parts)
        if hint:
            msg += f" ({hint})"
        super().__init__(msg)


def join_clauses(parts: list[str]) -> str:
    """``["a", "did you mean 'b'?", "known: c"]`` -> ``"a; did you mean 'b'? Known: c"``."""
    out = ""
    for p in parts:
        if not out:
            out = p
        elif out.endswith("?"):
            out += " " + p[:1].upper() + p[1:]
        else:
            out += "; " + p
    return out


class PlanningError(HarnessError):
    """The global planner found no path."""


class EpisodeError(HarnessError):
    """An episode could not run (a component raised, returned NaN, ...).

    Raised inside the loop and recorded by the runner, never allowed to crash
    a batch.
    """

    def __init__(self, message: str, *, step: int | None = None, component: str = "") -> None:
        self.step = step
        self.component = component
        where = f" at step {step}" if step is not None else ""
        who = f"{component}: " if component else ""
        super().__init__(f"{who}{message}{where}")


class StaleResultsError(HarnessError):
    """An output directory to resume holds episodes recorded under another configuration."""


class DataError(HarnessError, ValueError):
    """A data file (demonstrations, results, bag) is unreadable or malformed."""
