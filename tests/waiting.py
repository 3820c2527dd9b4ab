"""A test helper: wait for a condition that another thread or session makes true."""

from __future__ import annotations

import time
from collections.abc import Callable


def wait_for(cond: Callable[[], bool], timeout: float = 30.0) -> bool:
    """Whether `cond()` became true within `timeout` [s] (wall time), polled every 5 ms. The default is
    generous: a 1 kHz loop on a loaded 2-core machine runs slower than the wall clock; a pass costs no
    more for it."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return False
