"""The perturbation grid over P (11) and its split by the ellipsoid E_p (12).

P is the box |dp_i| <= dp_max_i; the grid takes `shape[i]` evenly spaced values per
parameter with both endpoints +-dp_max_i (a single value is the centre, 0). E_p is
dp' W^-1 dp <= 1 with W = diag(dp_max^2).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

PARAMS = ("gx", "gy", "gz", "mp")
DEFAULT_SHAPE = (5, 5, 3, 6)
# Points on the ellipsoid's surface (e.g. (dp_max_x, 0, 0, 0)) count as inside despite the
# rounding of dp_i^2 / dp_max_i^2.
INSIDE_TOLERANCE = 1e-9


def parse_shape(text: str) -> tuple[int, int, int, int]:
    """'5x5x3x6' -> (5, 5, 3, 6)."""
    try:
        shape = tuple(int(v) for v in text.lower().split("x"))
    except ValueError:
        shape = ()
    if len(shape) != 4 or min(shape) < 1:
        raise ValueError(f"--grid: expected four positive counts like 5x5x3x6, got '{text}'")
    return shape  # type: ignore[return-value]


def axis_values(dp_max: float, count: int) -> np.ndarray:
    """`count` evenly spaced values in [-dp_max, dp_max], endpoints included (0 if count 1)."""
    if count == 1:
        return np.zeros(1)
    return np.linspace(-dp_max, dp_max, count)


def make_grid(dp_max, shape=DEFAULT_SHAPE) -> np.ndarray:
    """The grid points (prod(shape), 4), the last parameter varying fastest."""
    dp_max = np.asarray(dp_max, dtype=float)
    axes = [axis_values(m, n) for m, n in zip(dp_max, shape, strict=True)]
    return np.array(list(itertools.product(*axes)), dtype=float).reshape(-1, 4)


def ellipsoid_value(dp, dp_max) -> np.ndarray:
    """dp' W^-1 dp per row of dp (M, 4); a parameter with dp_max 0 counts only if dp != 0
    (then the point is outside: inf)."""
    dp = np.atleast_2d(np.asarray(dp, dtype=float))
    dp_max = np.asarray(dp_max, dtype=float)
    out = np.empty(len(dp))
    for k, row in enumerate(dp):
        terms = []
        for d, m in zip(row, dp_max, strict=True):
            if m > 0:
                terms.append((d / m) ** 2)
            elif d != 0:
                terms.append(math.inf)
        out[k] = math.fsum(terms)
    return out


def inside_ellipsoid(dp, dp_max) -> np.ndarray:
    """Whether each row of dp lies in E_p (P_ie) rather than outside it (P_nie)."""
    return ellipsoid_value(dp, dp_max) <= 1.0 + INSIDE_TOLERANCE
