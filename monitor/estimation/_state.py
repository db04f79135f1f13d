"""Estimator state held in float64 arrays.

Every estimator of the bank keeps its numbers in two small float64 arrays:
``_p`` (parameters, fixed after construction) and ``_s`` (state and the
latest outputs). Its equations are numba functions over those arrays, so
the bank can run all estimators in one compiled call over one shared state
array (each estimator then holds views into the bank's arrays), while an
estimator built on its own owns its arrays. The attributes of the classes
are properties reading (and writing) the array slots, so the public API is
unchanged.
"""

from __future__ import annotations

import numpy as np

__all__ = ["slot", "flag", "code", "bind"]


def slot(index: int, doc: str = "", *, params: bool = False) -> property:
    """A float attribute stored at ``index`` of ``_s`` (or ``_p``)."""
    name = "_p" if params else "_s"

    def get(self) -> float:
        return float(getattr(self, name)[index])

    def set_(self, value: float) -> None:
        getattr(self, name)[index] = value

    return property(get, set_, doc=doc)


def flag(index: int, doc: str = "") -> property:
    """A bool attribute stored as 0.0 / 1.0 at ``index`` of ``_s``."""

    def get(self) -> bool:
        return bool(self._s[index] != 0.0)

    def set_(self, value: bool) -> None:
        self._s[index] = 1.0 if value else 0.0

    return property(get, set_, doc=doc)


def code(index: int, names: tuple, doc: str = "") -> property:
    """An attribute taking one of ``names``, stored as its index at ``index`` of ``_s``."""

    def get(self):
        return names[int(self._s[index])]

    def set_(self, value) -> None:
        self._s[index] = float(names.index(value))

    return property(get, set_, doc=doc)


def bind(array: np.ndarray | None, size: int, name: str) -> np.ndarray:
    """``array`` checked to be a float64 vector of ``size`` (a view into a
    bank's state), or a new zero vector when None."""
    if array is None:
        return np.zeros(size, dtype=np.float64)
    if array.dtype != np.float64 or array.ndim != 1 or array.size != size:
        raise ValueError(f"{name}: state array must be float64 of length {size}, got {array.dtype} {array.shape}")
    return array
