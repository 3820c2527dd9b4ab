"""Read-only numpy arrays for the frozen dataclasses of every package (messages, states, specs).

This module imports nothing from the project; the domain packages may use it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray


def frozen_array(a: ArrayLike, shape: tuple[int, ...] | None = None) -> NDArray[np.float64]:
    """A read-only float64 copy of `a`, reshaped to `shape` if given (numpy's ValueError if its size
    does not fit): a frozen dataclass's array field then cannot be changed behind its back."""
    arr = np.array(a, dtype=np.float64, copy=True)
    if shape is not None:
        arr = arr.reshape(shape)
    arr.setflags(write=False)
    return arr


def checked_frozen_array(
    a: ArrayLike,
    shape: tuple[int, ...] | None,
    error: Callable[[NDArray[np.float64]], Exception],
    *,
    reshape: bool = False,
    finite: bool = True,
) -> NDArray[np.float64]:
    """`frozen_array(a)` of shape `shape`, checked: raises `error(arr)` (`arr` the float64 copy of `a`
    as given) when it has another shape (with `reshape`, another number of values: it is then
    reshaped to `shape`) or, if `finite`, a value that is not finite. `shape` None checks no shape.
    The caller's `error` names the field and raises its package's own exception."""
    arr = frozen_array(a)
    wrong_shape = shape is not None and (arr.size != math.prod(shape) if reshape else arr.shape != shape)
    if wrong_shape or (finite and not np.all(np.isfinite(arr))):
        raise error(arr)
    return arr.reshape(shape) if reshape and shape is not None else arr
