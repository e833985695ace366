"""Argument checks for the public, checked entry points, and the compiled checks the
real-time fast paths use (:func:`all_within`, :func:`all_finite`).

A bad argument raises :class:`ValueError` naming it and saying what is wrong; bad
command-line input :class:`UsageError`, one.
"""

from __future__ import annotations

import sys
from typing import Any

import numba
import numpy as np

from cdpr.types import FloatArray

__all__ = ["EXIT_FAILED", "EXIT_USAGE", "UsageError", "all_finite", "all_within", "check_vector"]

#: Exit codes of the command lines (``cdpr``, ``cdpr-console``): a run that failed its
#: criterion or did not converge, and bad input (nothing ran)
EXIT_FAILED = 1
EXIT_USAGE = 2


class UsageError(ValueError):
    """Bad command-line input; the message says which argument and why.  Defined here, below
    every command line, so that one class is raised and caught however the command is
    started (``cdpr``, ``python -m server.cli``) and by whichever layer finds the fault."""


def check_vector(name: str, value: Any, n: int) -> FloatArray:
    """``value`` as a finite float array of shape ``(n,)``, or ``ValueError`` naming ``name``."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: must be a numeric array of shape ({n},)") from exc
    if a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite, got {a.tolist()}")
    return a


@numba.njit(cache=True)
def all_within(a: FloatArray, lo: float, hi: float) -> bool:
    """Every element of the 1-D array ``a`` in ``[lo, hi]`` (False for NaN): the bounds
    check of the 1 kHz paths, compiled (two numpy reductions on 8 numbers cost about
    5 us here, this call well under 1 us)."""
    for x in a:
        if not (x >= lo and x <= hi):
            return False
    return True


_FLOAT_MAX = sys.float_info.max


@numba.njit(cache=True)
def all_finite(a: FloatArray) -> bool:
    """No NaN and no infinity in the 1-D array ``a`` (:func:`all_within` the largest floats)."""
    return all_within(a, -_FLOAT_MAX, _FLOAT_MAX)
