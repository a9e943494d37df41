"""Built-in plugins of katimage, installed as ``katimage.plugins``.

One module (or sub-package) per plugin kind:

- ``stages/``: image stages of the segmentation chain (kind ``stage``),
- ``estimators.py``: d_C estimators (kind ``estimator``),
- ``ricm_methods.py``: RICM contact-edge methods (kind ``edge_method``),
- ``effects.py``: synthetic-scene effects (kind ``effect``).

Each class is registered with :func:`katimage.registry.register`; third-party
packages add plugins of the same kinds through entry points (see
:mod:`katimage.registry`).
"""
