"""`fast_new(T, (a, b, ...))`: the NamedTuple `T` built without its Python-level `__new__`.

The per-cycle functions return a dozen small state tuples each cycle; `T(a, b)` runs a Python
frame that `tuple.__new__(T, (a, b))` skips (0.27 us against 0.54 us in CPython 3.11). For values
already in field order only: nothing checks their number or types at run time (mypy does).
"""

from __future__ import annotations

__all__ = ["fast_new"]

fast_new = tuple.__new__
