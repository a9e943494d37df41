"""The one plugin mechanism: validation, TOML round trip, errors that list what exists."""

from dataclasses import dataclass

import pytest

from katimage import registry
from katimage.errors import ConfigError
from katimage.registry import Plugin, create, param, register
from katimage.synth.effects import Effect
from katimage.tomlio import dumps_toml, loads_toml


@dataclass(frozen=True)
class _Dummy(Effect):
    """A test effect."""

    name = "_test_dummy"

    def apply(self, image, ctx):
        return image
    sigma_px: float = param(1.0, unit="px", min=0.0, max=50.0, help="blur")
    mode: str = param("a", choices=("a", "b"), help="mode")
    n: int = param(3, min=1, help="count")
    flag: bool = param(False)
    levels: tuple[float, ...] = param((0.1, 0.2))
    auto_px: float | None = param(None, allow_none=True, help="automatic when empty")


@pytest.fixture(autouse=True)
def _registered():
    """Register the test plugin only while a test of this module runs."""
    register(_Dummy)
    yield
    registry._REGISTRY["effect"].pop("_test_dummy", None)


def test_defaults_and_summary():
    d = _Dummy()
    assert d.sigma_px == 1.0 and d.n == 3 and d.auto_px is None
    assert _Dummy.summary() == "A test effect."


def test_round_trip_through_toml():
    d = _Dummy(sigma_px=2, mode="b", n=5, flag=True, levels=[0.3], auto_px=4.0)
    text = dumps_toml({"effects": [d.to_dict()]})
    back = create("effect", loads_toml(text)["effects"][0])
    assert back == d
    assert isinstance(back.sigma_px, float) and back.levels == (0.3,)


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"sigma_px": -1}, "below its minimum"),
        ({"sigma_px": 51}, "above its maximum"),
        ({"sigma_px": "x"}, "expected a number"),
        ({"sigma_px": float("nan")}, "finite"),
        ({"mode": "c"}, "not one of"),
        ({"n": 2.5}, "whole number"),
        ({"flag": 1}, "true or false"),
        ({"levels": "ab"}, "expected a list"),
    ],
)
def test_validation_at_construction(kwargs, needle):
    with pytest.raises(ConfigError, match=needle):
        _Dummy(**kwargs)


def test_unknown_plugin_and_parameter_list_what_exists():
    with pytest.raises(ConfigError, match="Available: .*_test_dummy"):
        create("effect", {"use": "_test_dumm"})
    with pytest.raises(ConfigError, match="Did you mean '_test_dummy'"):
        create("effect", {"use": "_test_dumm"})
    with pytest.raises(ConfigError, match="its parameters are .*sigma_px"):
        create("effect", {"use": "_test_dummy", "sigma": 1})
    with pytest.raises(ConfigError, match="kinds are"):
        registry.available("nonsense")
    with pytest.raises(ConfigError, match="use ="):
        create("effect", {"sigma_px": 1})


def test_param_specs_feed_a_form():
    specs = {s.name: s for s in _Dummy.param_specs()}
    assert specs["sigma_px"].unit == "px" and specs["sigma_px"].max == 50.0
    assert specs["mode"].choices == ("a", "b")
    assert specs["auto_px"].allow_none


def test_duplicate_name_from_another_class_is_refused():
    @dataclass(frozen=True)
    class Other(Plugin):
        kind = "effect"
        name = "_test_dummy"

    with pytest.raises(ValueError, match="registered twice"):
        register(Other)


def test_every_kind_loads_its_builtins():
    registry._REGISTRY["effect"].pop("_test_dummy", None)
    for kind in registry.KINDS:
        plugins = registry.available(kind)
        assert plugins, f"no built-in {kind} plugins"
        for name, cls in plugins.items():
            assert cls.kind == kind and cls.name == name
            cls.param_specs()  # introspectable for GUI forms
