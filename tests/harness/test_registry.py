"""The registry: short names, import strings, entry points, did-you-mean, config validation."""

from __future__ import annotations

import pytest
from pydantic import BaseModel, ConfigDict

from harness import registry
from harness.errors import ConfigError, UnknownComponentError
from harness.types import Command


class _Cfg(BaseModel):
    model_config = ConfigDict(extra="forbid")
    gain: float = 1.0


class ScaledArbiter:
    """A test arbiter with a config model."""

    Config = _Cfg

    def __init__(self, config: _Cfg) -> None:
        self.config = config

    def reset(self, scenario) -> None:
        pass

    def __call__(self, obs, user: Command) -> Command:
        return Command(user.v * self.config.gain, user.omega)


def test_builtin_short_names_resolve() -> None:
    from controllers.passthrough import PassThrough
    from style_models.planner import PlannerUser

    assert isinstance(registry.make_arbiter("passthrough"), PassThrough)
    assert isinstance(registry.make_user("planner"), PlannerUser)


def test_import_string_with_params() -> None:
    arb = registry.make_arbiter(f"{__name__}:ScaledArbiter", {"gain": 0.5})
    assert arb.config.gain == 0.5


def test_unknown_name_lists_known_and_suggests() -> None:
    with pytest.raises(UnknownComponentError) as e:
        registry.make_arbiter("passthru")
    msg = str(e.value)
    assert "did you mean 'passthrough'" in msg
    assert "passthrough" in e.value.known


def test_unknown_parameter_is_rejected_with_valid_names() -> None:
    with pytest.raises(ConfigError) as e:
        registry.make_arbiter(f"{__name__}:ScaledArbiter", {"gian": 2})
    assert "gian" in str(e.value) and "gain" in str(e.value)
    assert "unknown parameter 'gian' (did you mean 'gain'?); valid parameters: gain" in str(e.value)


def test_nested_parameter_typo_suggests_among_the_nested_fields() -> None:
    with pytest.raises(ConfigError) as e:
        registry.make_arbiter("blend", {"robot": {"crusie": 0.5}}, where="--arbiter")
    msg = str(e.value)
    assert msg.startswith("--arbiter.robot.crusie: unknown parameter 'crusie' (did you mean 'cruise'?)"), msg
    assert "; valid parameters of robot: corridor_margin, cruise," in msg


def test_bad_import_string() -> None:
    with pytest.raises(UnknownComponentError, match="cannot import module"):
        registry.make_arbiter("no_such_pkg.mod:Thing")
    with pytest.raises(UnknownComponentError, match="has no attribute"):
        registry.make_arbiter(f"{__name__}:Nope")


def test_import_string_failures_say_what_failed_and_list_the_builtins(tmp_path, monkeypatch) -> None:
    builtins = ["blend", "cbf_qp", "mpc", "mpc_qp", "passthrough"]
    with pytest.raises(UnknownComponentError) as e:
        registry.make_arbiter("my_lab_absent.bad:Nope")
    msg = str(e.value)
    assert "no module named 'my_lab_absent'" in msg and "(none)" not in msg
    assert all(b in e.value.known for b in builtins) and "passthrough" in msg
    with pytest.raises(UnknownComponentError) as e:
        registry.make_arbiter(f"{__name__}:ScaledArbitr")
    msg = str(e.value)
    assert "has no attribute 'ScaledArbitr'" in msg and "did you mean 'ScaledArbiter'?" in msg
    assert "(none)" not in msg and "passthrough" in msg
    (tmp_path / "needs_dep_mod.py").write_text("import no_such_dependency_xyz\nclass A: ...\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(UnknownComponentError, match="it imports 'no_such_dependency_xyz', which is not"):
        registry.make_arbiter("needs_dep_mod:A")
    with pytest.raises(UnknownComponentError, match="not an import string"):
        registry.import_string("myloop", kind="episode function")
    # a plug-in module of its own that fails to import: what it raised and where, not a traceback
    (tmp_path / "bad_name_mod.py").write_text("from os import no_such_name_xyz\nclass A: ...\n")
    (tmp_path / "bad_syntax_mod.py").write_text("class A(:\n")
    with pytest.raises(UnknownComponentError, match=r"raised ImportError: cannot import .*bad_name_mod.py:1"):
        registry.make_arbiter("bad_name_mod:A")
    with pytest.raises(UnknownComponentError, match=r"raised SyntaxError: .*bad_syntax_mod.py:1; known"):
        registry.make_arbiter("bad_syntax_mod:A")


def test_unknown_name_without_suggestion_is_punctuated() -> None:
    with pytest.raises(UnknownComponentError) as e:
        registry.make_arbiter("xyzzy")
    assert str(e.value).startswith("unknown arbiter 'xyzzy'; known arbiters: blend, ")


def test_register_and_prefix_family() -> None:
    def factory(rest: str, params: dict):
        return ("built", rest, params)

    registry.register("user", "testfam", factory, prefix=True, replace=True)
    assert registry.make_user("testfam:abc", {"k": 1}) == ("built", "abc", {"k": 1})
    assert "testfam:<...>" in registry.known("user")


def test_harness_imports_no_components_at_load() -> None:
    import subprocess
    import sys

    code = (
        "import sys, harness.registry, harness.episode, harness.cli;"
        "bad=[m for m in sys.modules if m.split('.')[0] in ('controllers','style_models','reports','torch','casadi','osqp')];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
