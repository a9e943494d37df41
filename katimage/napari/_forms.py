"""Forms generated from a plugin's parameters, so every stage, estimator and edge method
gets a GUI without GUI code of its own.

:func:`widget_options` maps one :class:`katimage.registry.ParamSpec` to a magicgui widget
type and its options (pure Python, testable without Qt); :class:`PluginForm` builds the
form and turns it back into the plugin with :func:`katimage.registry.create` -- the same
constructor, validation and TOML table as the batch.
"""

from __future__ import annotations

import math
import typing
from dataclasses import MISSING
from typing import Any, Mapping

from magicgui import widgets

from katimage.registry import ParamSpec, Plugin, create, get

__all__ = ["PluginForm", "decimals_for", "parse_list", "widget_options"]

_BIG = 1e12  # "unbounded" for a spin box
_INT_MAX = 2**31 - 1


def _base_type(tp: Any) -> Any:
    """``float | None`` -> ``float``; ``tuple[float, ...]`` stays."""
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if (typing.get_origin(tp) is typing.Union or type(tp).__name__ == "UnionType") and len(args) == 1:
        return args[0]
    return tp


def decimals_for(value: float | None, step: float, *, most: int = 10) -> int:
    """Fewest decimals (>= those of ``step``, >= 2) that show ``value`` exactly.

    A spin box rounds its value to its decimals; a default such as 0.0125 must survive
    the form unchanged, or the GUI would run another pipeline than the batch.
    """
    d = max(2, -math.floor(math.log10(step)) if step > 0 else 2)
    if value is None or not math.isfinite(value):
        return min(d, most)
    while d < most and round(value, d) != value:
        d += 1
    return d


def _step(value: float | None, lo: float | None, hi: float | None) -> float:
    if value:
        return 10.0 ** (math.floor(math.log10(abs(value))) - 1)
    if lo is not None and hi is not None and hi > lo:
        return 10.0 ** math.floor(math.log10((hi - lo) / 100))
    return 0.1


def parse_list(text: str, item_type: type = float) -> tuple:
    """``"1, 2.5"`` -> ``(1.0, 2.5)`` (comma or space separated; empty -> ``()``)."""
    parts = [p for p in text.replace(",", " ").split() if p]
    return tuple(item_type(p) for p in parts)


def widget_options(spec: ParamSpec, value: Any = MISSING) -> tuple[str, dict[str, Any]]:
    """The magicgui widget class name and options for one parameter.

    Parameters
    ----------
    spec : ParamSpec
        From ``Plugin.param_specs()``.
    value : object, optional
        Current value (default: the spec's default).

    Returns
    -------
    widget_type : str
        ``"FloatSpinBox"``, ``"SpinBox"``, ``"CheckBox"``, ``"ComboBox"`` or ``"LineEdit"``.
    options : dict
        Keyword arguments for the magicgui widget (``value``, ``step``, ``choices``,
        ``label``, ``tooltip``), plus ``min`` and ``max`` (the valid range: a spin box
        spans far wider and :class:`PluginForm` marks and refuses a value outside it
        instead of clamping it silently), ``suffix`` (the unit, for spin boxes) and
        ``decimals`` (float spin boxes), which :class:`PluginForm` applies to the Qt
        widget. The label carries the unit (``sigma_px [px]``; ``[-]`` for a
        dimensionless number).

    Examples
    --------
    >>> from katimage.registry import ParamSpec
    >>> kind, opts = widget_options(ParamSpec("sigma_px", float, 1.5, unit="px", min=0.0, help="blur"))
    >>> kind, opts["label"], opts["min"], opts["suffix"], opts["tooltip"]
    ('FloatSpinBox', 'sigma_px [px]', 0.0, ' px', 'blur [px]')
    """
    if value is MISSING:
        value = spec.default
    tp = _base_type(spec.type)
    unit = f" [{spec.unit}]" if spec.unit else ""
    tooltip = f"{spec.help}{unit}".strip() + (" (leave unticked for automatic)" if spec.allow_none else "")
    numeric = tp in (int, float) or typing.get_origin(tp) is tuple
    shown_unit = spec.unit or ("-" if numeric and spec.choices is None else "")
    label = f"{spec.name} [{shown_unit}]" if shown_unit else spec.name
    opts: dict[str, Any] = {"name": spec.name, "label": label, "tooltip": tooltip}
    given = value is not MISSING and value is not None
    if spec.choices is not None:
        opts["choices"] = list(spec.choices)
        if given:
            opts["value"] = value
        return "ComboBox", opts
    if tp is bool:
        opts["value"] = bool(value) if given else False
        return "CheckBox", opts
    if tp in (int, float):
        lo = spec.min if spec.min is not None else (-_INT_MAX if tp is int else -_BIG)
        hi = spec.max if spec.max is not None else (_INT_MAX if tp is int else _BIG)
        opts.update(min=lo, max=hi, suffix=f" {spec.unit}" if spec.unit else "")
        if tp is int:
            opts.update(value=int(value) if given else int(max(lo, min(hi, 0))), step=1)
            return "SpinBox", opts
        v = float(value) if given else float(max(lo, min(hi, 0.0)))
        step = _step(v, spec.min, spec.max)
        opts.update(value=v, step=step, decimals=decimals_for(v, step))
        return "FloatSpinBox", opts
    if typing.get_origin(tp) is tuple:
        opts["value"] = ", ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in value) if given else ""
        opts["tooltip"] += " (comma-separated list)"
        return "LineEdit", opts
    opts["value"] = str(value) if given else ""
    return "LineEdit", opts


class _Optional(widgets.Container):
    """A tick box "set" beside a value widget: unticked means None (automatic)."""

    def __init__(self, inner: widgets.Widget, is_set: bool, **kwargs: Any) -> None:
        self.set_box = widgets.CheckBox(value=is_set, text="set", tooltip="untick: automatic (None)")
        self.inner = inner
        inner.label = ""
        inner.enabled = is_set
        super().__init__(widgets=[self.set_box, inner], layout="horizontal", labels=False, **kwargs)
        self.margins = (0, 0, 0, 0)
        self.set_box.changed.connect(lambda v: setattr(self.inner, "enabled", v))

    @property
    def value(self) -> Any:
        return self.inner.value if self.set_box.value else None

    @value.setter
    def value(self, v: Any) -> None:
        self.set_box.value = v is not None
        if v is not None:
            self.inner.value = v


def _mark_range(wdg: widgets.Widget, lo: float, hi: float) -> None:
    """Red border while the value is outside ``[lo, hi]`` (the plugin then refuses it)."""
    ok = lo <= wdg.value <= hi
    wdg.native.setStyleSheet("" if ok else "border: 2px solid #d62728;")
    wdg.native.setToolTip(wdg.tooltip if ok else f"{wdg.value:g} is outside {lo:g} .. {hi:g}: the run will refuse it")


def _make_widget(spec: ParamSpec, value: Any) -> widgets.Widget:
    kind, opts = widget_options(spec, value)
    suffix = opts.pop("suffix", "")
    decimals = opts.pop("decimals", None)
    valid = None
    if kind in ("SpinBox", "FloatSpinBox"):  # keep what is typed; the plugin's constructor validates
        valid = (opts["min"], opts["max"])
        opts["min"], opts["max"] = (-_INT_MAX, _INT_MAX) if kind == "SpinBox" else (-_BIG, _BIG)
    wdg = getattr(widgets, kind)(**opts)
    if valid is not None:
        wdg.changed.connect(lambda *_: _mark_range(wdg, *valid))
    native = wdg.native
    if decimals is not None and hasattr(native, "setDecimals"):
        native.setDecimals(decimals)
        wdg.value = opts["value"]  # re-set: the spin box rounded it to its old decimals
    if suffix and hasattr(native, "setSuffix"):
        native.setSuffix(suffix)
    if spec.allow_none:
        return _Optional(wdg, value is not None and value is not MISSING, name=spec.name, label=opts["label"],
                         tooltip=opts["tooltip"])
    return wdg


class PluginForm(widgets.Container):
    """A form for one plugin, generated from its :meth:`~katimage.registry.Plugin.param_specs`.

    Parameters
    ----------
    kind : str
        Plugin kind (``"stage"``, ``"estimator"``, ``"edge_method"``, ``"effect"``).
    name : str
        Registered plugin name.
    values : mapping, optional
        Initial parameter values (a TOML table without ``use``); defaults otherwise.

    Notes
    -----
    ``form.changed`` fires on any edit. :meth:`to_dict` gives the TOML table and
    :meth:`plugin` the validated plugin (``ConfigError`` on an invalid value).
    """

    def __init__(self, kind: str, name: str, values: Mapping[str, Any] | None = None, **kwargs: Any) -> None:
        self.kind = kind
        self.plugin_cls = get(kind, name)
        self.plugin_name = name
        self.specs = self.plugin_cls.param_specs()
        values = dict(values or {})
        unknown = set(values) - {s.name for s in self.specs}
        if unknown:  # same message as the batch
            create(kind, {"use": name, **values})
        items = [_make_widget(s, values.get(s.name, s.default)) for s in self.specs]
        kwargs.setdefault("tooltip", self.plugin_cls.summary())
        super().__init__(widgets=items, **kwargs)

    def values(self) -> dict[str, Any]:
        """Current parameter values (None for an automatic optional one)."""
        out = {}
        for spec in self.specs:
            v = self[spec.name].value
            tp = _base_type(spec.type)
            if typing.get_origin(tp) is tuple and isinstance(v, str):
                items = typing.get_args(tp)
                v = parse_list(v, float if items and items[0] is float else str)
            out[spec.name] = v
        return out

    def to_dict(self) -> dict[str, Any]:
        """The plugin's TOML table, exactly as :meth:`Plugin.to_dict` writes it."""
        return self.plugin().to_dict()

    def plugin(self) -> Plugin:
        """The plugin built from the form, through :func:`katimage.registry.create`."""
        table = {"use": self.plugin_name, **{k: v for k, v in self.values().items() if v is not None}}
        return create(self.kind, table, where=f"{self.kind} form '{self.plugin_name}'")
