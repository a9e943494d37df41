"""One plugin mechanism for every extensible piece of katimage.

Image stages (filter, threshold, split, label, measure), d_C estimators, RICM edge
methods and synthetic-scene effects are all *plugins*: small classes whose constructor
parameters are their whole state (the scikit-learn rule). They are declared as
dataclasses with :func:`param` fields, so that a plugin

- validates its parameters at construction (ranges, choices, types),
- round-trips to a plain ``dict`` and hence to TOML (:meth:`Plugin.to_dict`,
  :func:`create`),
- describes its fields for a GUI form (:meth:`Plugin.param_specs`), with units,
  ranges and help text.

Plugins are registered by *kind* and *name*. Built-ins live in ``katimage.plugins``
(the repository's ``plugins/`` folder); third-party packages add their own through
entry points, one group per kind::

    [project.entry-points."katimage.stages"]
    my_filter = "my_package.stages:MyFilter"

Registration is lazy: nothing under ``katimage.plugins`` and no entry point is imported
until a kind is first looked up, and only the modules of that kind are imported.

Examples
--------
>>> from dataclasses import dataclass
>>> from katimage.registry import Plugin, param, register, create
>>> @register
... @dataclass(frozen=True)
... class Scale(Plugin):
...     kind = "effect"
...     name = "doc_scale"
...     factor: float = param(2.0, min=0.0, help="Multiply the image by this.")
>>> create("effect", {"use": "doc_scale", "factor": 3.0}).factor
3.0
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import math
import typing
from dataclasses import MISSING, dataclass
from typing import Any, ClassVar, Iterable, Mapping

from katimage.errors import ConfigError

__all__ = [
    "KINDS",
    "ParamSpec",
    "Plugin",
    "available",
    "create",
    "get",
    "param",
    "register",
]

#: Kind -> (entry-point group, built-in modules under katimage.plugins).
KINDS: dict[str, tuple[str, tuple[str, ...]]] = {
    "stage": (
        "katimage.stages",
        (
            "katimage.plugins.stages.filters",
            "katimage.plugins.stages.thresholds",
            "katimage.plugins.stages.split",
            "katimage.plugins.stages.label",
            "katimage.plugins.stages.measure",
        ),
    ),
    "estimator": ("katimage.estimators", ("katimage.plugins.estimators",)),
    "edge_method": ("katimage.ricm_methods", ("katimage.plugins.ricm_methods",)),
    "effect": ("katimage.effects", ("katimage.plugins.effects",)),
}

_REGISTRY: dict[str, dict[str, type["Plugin"]]] = {k: {} for k in KINDS}
_LOADED: set[str] = set()


@dataclass(frozen=True)
class ParamSpec:
    """Description of one plugin parameter, for validation, docs and GUI forms.

    Attributes
    ----------
    name : str
        Field name; carries the unit suffix (``sigma_px``, ``px_um``).
    type : type
        Python type of the value (``float``, ``int``, ``bool``, ``str``, tuple...).
    default : object
        Default value (``dataclasses.MISSING`` when required).
    unit : str
        Unit for display ("px", "um", "" for dimensionless).
    min, max : float or None
        Inclusive bounds, when numeric.
    choices : tuple or None
        Allowed values, when an enumeration.
    help : str
        One-line description, used as GUI tooltip.
    """

    name: str
    type: Any
    default: Any
    unit: str = ""
    min: float | None = None
    max: float | None = None
    choices: tuple | None = None
    help: str = ""
    allow_none: bool = False

    @property
    def required(self) -> bool:
        return self.default is MISSING


def param(
    default: Any = MISSING,
    *,
    unit: str = "",
    min: float | None = None,
    max: float | None = None,
    choices: Iterable | None = None,
    help: str = "",
    allow_none: bool = False,
) -> Any:
    """Declare a plugin parameter (a dataclass field with validation metadata).

    Parameters
    ----------
    default : object, optional
        Default value; omit for a required parameter. Lists are not allowed as
        defaults (use tuples: plugins are immutable).
    unit : str, optional
        Display unit. The field name should carry it too (``sigma_px``).
    min, max : float, optional
        Inclusive numeric bounds, checked at construction.
    choices : iterable, optional
        Allowed values.
    help : str, optional
        One-line description (GUI tooltip, ``katimage plugins`` listing).
    allow_none : bool, optional
        Accept ``None`` (meaning "automatic" or "not set").

    Returns
    -------
    dataclasses.Field
    """
    meta = {
        "katimage": dict(
            unit=unit,
            min=min,
            max=max,
            choices=None if choices is None else tuple(choices),
            help=help,
            allow_none=allow_none,
        )
    }
    return dataclasses.field(default=default, metadata=meta)


class Plugin:
    """Base class of all plugins. Subclasses are (frozen) dataclasses.

    Class attributes
    ----------------
    kind : str
        One of :data:`KINDS`.
    name : str
        Registry key, as written in TOML (``use = "gaussian"``).
    """

    kind: ClassVar[str] = ""
    name: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for spec in self.param_specs():
            value = getattr(self, spec.name)
            object.__setattr__(self, spec.name, _check_value(type(self), spec, value))
        self.validate()

    def validate(self) -> None:
        """Cross-parameter checks; raise :class:`ConfigError`. Override when needed."""

    @classmethod
    def param_specs(cls) -> list[ParamSpec]:
        """The parameters of this plugin, in declaration order."""
        hints = typing.get_type_hints(cls)
        specs = []
        for f in dataclasses.fields(cls):
            meta = f.metadata.get("katimage", {})
            default = f.default
            if default is MISSING and f.default_factory is not MISSING:  # pragma: no cover
                default = f.default_factory()
            specs.append(ParamSpec(name=f.name, type=hints.get(f.name, Any), default=default, **meta))
        return specs

    def to_dict(self) -> dict[str, Any]:
        """Parameters as a TOML-ready dict, with ``use = name`` first."""
        out: dict[str, Any] = {"use": self.name}
        for spec in self.param_specs():
            value = getattr(self, spec.name)
            if value is None:  # TOML has no null: omitted means default (None)
                continue
            out[spec.name] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def summary(cls) -> str:
        """First line of the class docstring."""
        doc = (cls.__doc__ or "").strip().splitlines()
        return doc[0] if doc else ""


def _origin(tp: Any) -> Any:
    """Strip Optional/Union with None to the underlying type."""
    args = typing.get_args(tp)
    if typing.get_origin(tp) is typing.Union or type(tp).__name__ == "UnionType":
        non_none = [a for a in args if a is not type(None)]
        if len(non_none) == 1:
            return non_none[0]
    return tp


def _check_value(cls: type, spec: ParamSpec, value: Any) -> Any:
    where = f"{cls.kind} '{cls.name}': parameter '{spec.name}'"
    if value is MISSING:
        raise ConfigError(f"{where} is required ({spec.help or 'no default'})")
    if value is None:
        if spec.allow_none:
            return None
        raise ConfigError(f"{where} must not be empty")
    tp = _origin(spec.type)
    origin = typing.get_origin(tp)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: expected true or false")
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(f"{where} = {value!r}: expected a whole number")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} = {value!r}: expected a number")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{where} = {value!r}: expected a finite number")
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: expected a string")
    elif origin is tuple:
        if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
            raise ConfigError(f"{where} = {value!r}: expected a list")
        items = typing.get_args(tp)
        conv = float if items and items[0] is float else (lambda x: x)
        try:
            value = tuple(conv(v) for v in value)
        except (TypeError, ValueError):
            raise ConfigError(f"{where} = {value!r}: expected a list of numbers") from None
    if spec.choices is not None and value not in spec.choices:
        raise ConfigError(
            f"{where} = {value!r} is not one of {', '.join(map(repr, spec.choices))}"
        )
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if spec.min is not None and value < spec.min:
            raise ConfigError(f"{where} = {value!r} is below its minimum {spec.min}")
        if spec.max is not None and value > spec.max:
            raise ConfigError(f"{where} = {value!r} is above its maximum {spec.max}")
    return value


def register(cls: type[Plugin]) -> type[Plugin]:
    """Class decorator: add a plugin class to the registry of its kind."""
    if cls.kind not in KINDS:
        raise ValueError(f"{cls.__name__}.kind = {cls.kind!r}; kinds are {sorted(KINDS)}")
    if not cls.name:
        raise ValueError(f"{cls.__name__} has no name")
    existing = _REGISTRY[cls.kind].get(cls.name)
    if existing is not None and existing is not cls:
        if (existing.__module__, existing.__qualname__) != (cls.__module__, cls.__qualname__):
            raise ValueError(
                f"{cls.kind} '{cls.name}' is registered twice: "
                f"{existing.__module__}.{existing.__qualname__} and {cls.__module__}.{cls.__qualname__}"
            )
    _REGISTRY[cls.kind][cls.name] = cls
    return cls


def _load(kind: str) -> None:
    if kind in _LOADED:
        return
    _LOADED.add(kind)
    group, modules = KINDS[kind]
    for mod in modules:
        importlib.import_module(mod)
    from importlib.metadata import entry_points

    for ep in entry_points(group=group):
        try:
            cls = ep.load()
        except Exception as exc:  # a broken third-party plugin must not break katimage
            import warnings

            warnings.warn(f"plugin entry point {group}:{ep.name} failed to load: {exc}", stacklevel=2)
            continue
        if getattr(cls, "kind", None) != kind:
            import warnings

            warnings.warn(f"entry point {group}:{ep.name} is not a '{kind}' plugin", stacklevel=2)
            continue
        register(cls)


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise ConfigError(f"unknown plugin kind {kind!r}; kinds are {', '.join(sorted(KINDS))}")


def available(kind: str) -> dict[str, type[Plugin]]:
    """All registered plugins of a kind, by name (sorted)."""
    _check_kind(kind)
    _load(kind)
    return dict(sorted(_REGISTRY[kind].items()))


def get(kind: str, name: str) -> type[Plugin]:
    """The plugin class of a kind registered under ``name``.

    Raises
    ------
    ConfigError
        When no such plugin exists; the message lists what does.
    """
    plugins = available(kind)
    try:
        return plugins[name]
    except KeyError:
        close = difflib.get_close_matches(str(name), plugins, n=1)
        hint = f" Did you mean '{close[0]}'?" if close else ""
        raise ConfigError(
            f"unknown {kind} {name!r}.{hint} Available: {', '.join(plugins) or '(none)'}"
        ) from None


def create(kind: str, spec: Mapping[str, Any] | str, *, where: str = "") -> Plugin:
    """Build a plugin from a TOML-style table ``{"use": name, **params}`` or a name.

    Parameters
    ----------
    kind : str
        Plugin kind.
    spec : mapping or str
        ``{"use": "gaussian", "sigma_px": 1.0}`` or just ``"gaussian"``.
    where : str, optional
        Context for error messages (a file name, "[[stages]] #2").

    Raises
    ------
    ConfigError
        Unknown plugin, unknown parameter (the message lists the valid ones), or an
        invalid value.
    """
    prefix = f"{where}: " if where else ""
    if isinstance(spec, str):
        spec = {"use": spec}
    if "use" not in spec:
        raise ConfigError(f"{prefix}a {kind} table needs 'use = \"NAME\"'; available: {', '.join(available(kind))}")
    params = dict(spec)
    name = params.pop("use")
    try:
        cls = get(kind, name)
        valid = {s.name for s in cls.param_specs()}
        unknown = sorted(set(params) - valid)
        if unknown:
            raise ConfigError(
                f"{kind} '{name}' has no parameter {', '.join(map(repr, unknown))}; "
                f"its parameters are {', '.join(sorted(valid)) or '(none)'}"
            )
        return cls(**params)
    except ConfigError as exc:
        raise ConfigError(f"{prefix}{exc}") from None
