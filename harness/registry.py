"""One registry for users and arbiters: short names, import strings, entry points.

A component is named in YAML or on the command line as

- a registered short name: ``passthrough``, ``mpc``, ``synthetic:tremor``;
- an import string: ``my_lab.arbiters:VfhArbiter``;
- a name published by a third-party package in the entry-point groups
  ``sctest.arbiters`` / ``sctest.users``.

Built-ins and plug-ins go through the same path (like Gymnasium's
``register``/``make``). The harness names built-ins by import string, so it
imports neither ``controllers`` nor ``style_models`` at load time.

A component class may declare a pydantic config model as ``Config`` (a class
attribute); parameters are validated by it (unknown keys rejected) and the
instance is built as ``cls(config)``. A class without ``Config`` is built
as ``cls(**params)``.

Prefixed names: a spec ``name:rest`` whose full text is not registered, but
whose ``name:`` prefix is, is passed to the prefix's factory as
``factory(rest, params)``; ``lord:demos=PATH`` and ``synthetic:tremor+sinusoid``
use this.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Literal

from pydantic import BaseModel, ValidationError

from harness.errors import ConfigError, UnknownComponentError

Kind = Literal["arbiter", "user"]
GROUPS: dict[str, str] = {"arbiter": "sctest.arbiters", "user": "sctest.users"}


@dataclass(frozen=True)
class Spec:
    """A registered component: a target (import string or callable) and a description."""

    name: str
    kind: Kind
    target: str | Callable[..., Any]
    description: str = ""
    prefix: bool = False


_REGISTRY: dict[Kind, dict[str, Spec]] = {"arbiter": {}, "user": {}}
_ENTRY_POINTS_LOADED: set[str] = set()


def register(
    kind: Kind,
    name: str,
    target: str | Callable[..., Any],
    *,
    description: str = "",
    prefix: bool = False,
    replace: bool = False,
) -> None:
    """Register a component.

    Args:
        kind: ``"arbiter"`` or ``"user"``.
        name: the short name (``mpc``); with ``prefix`` the family name
            (``synthetic``), matched by ``synthetic:<anything>``.
        target: an import string ``pkg.module:Attr`` or a callable/class.
        description: one line for ``sctest list``.
        prefix: the target is a factory ``f(rest: str, params: dict)``.
        replace: allow overriding an existing registration.
    """
    if kind not in _REGISTRY:
        raise ValueError(f"kind must be one of {sorted(_REGISTRY)}, got {kind!r}")
    table = _REGISTRY[kind]
    if name in table and not replace and table[name].target != target:
        raise ValueError(f"{kind} {name!r} is already registered (pass replace=True)")
    table[name] = Spec(name, kind, target, description, prefix)


def _load_entry_points(kind: Kind) -> None:
    group = GROUPS[kind]
    if group in _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED.add(group)
    for ep in entry_points(group=group):
        if ep.name not in _REGISTRY[kind]:
            _REGISTRY[kind][ep.name] = Spec(ep.name, kind, ep.value, f"entry point ({ep.value})")


def reload_entry_points() -> None:
    """Forget which entry-point groups were read (after installing a plug-in)."""
    _ENTRY_POINTS_LOADED.clear()


def interactive(name: str) -> bool:
    """Whether the user ``name`` is a person at a device (``joystick:...``): one episode at a time, here."""
    from harness import builtins

    return name.partition(":")[0] in builtins.INTERACTIVE_USERS


def known(kind: Kind) -> list[str]:
    """Every registered name of a kind (prefix families shown as ``name:<...>``)."""
    _ensure_builtins()
    _load_entry_points(kind)
    return sorted(s.name + (":<...>" if s.prefix else "") for s in _REGISTRY[kind].values())


def specs(kind: Kind) -> list[Spec]:
    """Every registered spec of a kind."""
    _ensure_builtins()
    _load_entry_points(kind)
    return sorted(_REGISTRY[kind].values(), key=lambda s: s.name)


def import_string(target: str, *, kind: str = "component") -> Any:
    """Resolve ``pkg.module:Attr`` (or ``pkg.module.Attr``).

    Raises:
        UnknownComponentError: saying what failed (not an import string, the
            module or a module it imports not found, no such attribute), with
            the registered names of ``kind`` when it has a registry.
    """
    names = known(kind) if kind in GROUPS else []  # type: ignore[arg-type]
    if ":" in target:
        mod_name, _, attr = target.partition(":")
    else:
        mod_name, _, attr = target.rpartition(".")
    if not mod_name or not attr:
        raise UnknownComponentError(
            kind, target, names, reason="not an import string (expected 'package.module:Name')"
        )
    try:
        mod = importlib.import_module(mod_name)
    except ModuleNotFoundError as e:
        missing = e.name or "?"
        if mod_name == missing or mod_name.startswith(missing + "."):
            why = f"cannot import module {mod_name!r}: no module named {missing!r}"
        else:
            why = f"cannot import module {mod_name!r}: it imports {missing!r}, which is not installed"
        raise UnknownComponentError(kind, target, names, reason=why) from None
    except Exception as e:  # the plug-in's own module failed to import (a SyntaxError, a bad import, ...)
        import traceback

        frames = traceback.extract_tb(e.__traceback__)
        at = ""
        if isinstance(e, SyntaxError) and e.filename:
            at = f" at {e.filename}:{e.lineno}"
        elif frames:
            at = f" at {frames[-1].filename}:{frames[-1].lineno}"
        why = f"importing module {mod_name!r} raised {type(e).__name__}: {e}{at}"
        raise UnknownComponentError(kind, target, names, reason=why) from None
    obj: Any = mod
    where = mod_name
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            import difflib

            public = [n for n in dir(obj) if not n.startswith("_")]
            close = difflib.get_close_matches(part, public, n=1)
            why = f"module {mod_name!r} has no attribute {attr!r}"
            if where != mod_name:
                why = f"{where!r} has no attribute {part!r} (in {target!r})"
            if close:
                why += f"; did you mean {close[0]!r}?"
            raise UnknownComponentError(kind, target, names, reason=why) from None
        where = f"{where}.{part}" if where != mod_name else f"{mod_name}:{part}"
    return obj


def _resolve(target: str | Callable[..., Any], kind: str) -> Any:
    return import_string(target, kind=kind) if isinstance(target, str) else target


def build(factory: Any, params: Mapping[str, Any] | None, *, where: str = "") -> Any:
    """Instantiate ``factory`` with ``params`` validated by its ``Config`` model, if any."""
    params = dict(params or {})
    config_cls = getattr(factory, "Config", None)
    if isinstance(config_cls, type) and issubclass(config_cls, BaseModel):
        try:
            config = config_cls.model_validate(params)
        except ValidationError as e:
            raise _config_error(e, config_cls, where) from None
        return factory(config)
    try:
        return factory(**params)
    except TypeError as e:
        raise ConfigError(f"bad parameters {params}: {e}", path=where) from None


def _config_error(exc: ValidationError, config_cls: type[BaseModel], where: str) -> ConfigError:
    """The first error of ``exc`` (a misspelt name first) as a ConfigError with the valid names."""
    import difflib

    from harness.scenario import model_at

    errs = exc.errors(include_url=False)
    errs.sort(key=lambda e: e["type"] != "extra_forbidden")  # a typo also makes a field "missing"
    err = errs[0]
    loc = tuple(err["loc"])
    path = ".".join(str(p) for p in loc)
    path = f"{where}.{path}" if where else path
    if err["type"] == "extra_forbidden":
        model = model_at(config_cls, loc[:-1]) or config_cls
        fields = sorted(model.model_fields)
        name = str(loc[-1])
        close = difflib.get_close_matches(name, fields, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        of = f" of {'.'.join(str(p) for p in loc[:-1])}" if loc[:-1] else ""
        msg = f"unknown parameter {name!r}{hint}; valid parameters{of}: {', '.join(fields) or '(none)'}"
        return ConfigError(msg, path=path, value=name)
    fields = ", ".join(sorted(config_cls.model_fields)) or "(none)"
    value = err.get("input")
    msg = err["msg"].removeprefix("Value error, ")
    return ConfigError(f"{msg} (value {value!r}); valid parameters: {fields}", path=path, value=value)


def make(kind: Kind, name: str, params: Mapping[str, Any] | None = None, *, where: str = "") -> Any:
    """Build the component called ``name`` with ``params``.

    Raises:
        UnknownComponentError: with the known names and a "did you mean".
        ConfigError: when ``params`` do not validate against the component's config.
    """
    _ensure_builtins()
    _load_entry_points(kind)
    table = _REGISTRY[kind]
    where = where or name
    if name in table and not table[name].prefix:
        return build(_resolve(table[name].target, kind), params, where=where)
    head, sep, rest = name.partition(":")
    if sep and head in table and table[head].prefix:
        factory = _resolve(table[head].target, kind)
        return factory(rest, dict(params or {}))
    if sep:
        return build(_resolve(name, kind), params, where=where)
    raise UnknownComponentError(kind, name, known(kind))


def make_arbiter(name: str, params: Mapping[str, Any] | None = None, *, where: str = "") -> Any:
    """Build an arbiter by name (see :func:`make`)."""
    return make("arbiter", name, params, where=where)


def make_user(name: str, params: Mapping[str, Any] | None = None, *, where: str = "") -> Any:
    """Build a user by name (see :func:`make`)."""
    return make("user", name, params, where=where)


_BUILTINS_DONE = False


def _ensure_builtins() -> None:
    """Register the built-in components by import string (imports nothing)."""
    global _BUILTINS_DONE
    if _BUILTINS_DONE:
        return
    _BUILTINS_DONE = True
    from harness import builtins

    for kind, name, target, desc, prefix in builtins.BUILTINS:
        if name not in _REGISTRY[kind]:
            _REGISTRY[kind][name] = Spec(name, kind, target, desc, prefix)
