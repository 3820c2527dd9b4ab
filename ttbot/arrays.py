"""Read-only numpy arrays for the frozen dataclasses of every package (messages, states, specs).

This module imports nothing from the project; the domain packages may use it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def frozen_array(a: object, shape: tuple[int, ...] | None = None) -> NDArray[np.float64]:
    """A read-only float64 copy of `a`, reshaped to `shape` if given (numpy's ValueError if its size
    does not fit): a frozen dataclass's array field then cannot be changed behind its back."""
    arr = np.array(a, dtype=np.float64, copy=True)
    if shape is not None:
        arr = arr.reshape(shape)
    arr.setflags(write=False)
    return arr
