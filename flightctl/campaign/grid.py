"""The perturbation grid over P (11) and its split by the ellipsoid E_p (12).

P is the box |dp_i| <= dp_max_i; the grid takes `shape[i]` evenly spaced values per
parameter with both endpoints +-dp_max_i (a single value is the centre, 0). E_p is
dp' W^-1 dp <= 1 with W = diag(dp_max^2).

The paper's grid puts few points in E_p (38 of 450 with endpoints at +-dp_max), most of them
near its centre, although the tubes are sized for all of E_p. `inside:M` instead takes M
points uniformly distributed in E_p, for statistics on P_ie alone.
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
INSIDE_PREFIX = "inside:"
MAX_INSIDE_POINTS = 100_000


def parse_shape(text: str) -> tuple[int, int, int, int]:
    """'5x5x3x6' -> (5, 5, 3, 6)."""
    try:
        shape = tuple(int(v) for v in text.lower().split("x"))
    except ValueError:
        shape = ()
    if len(shape) != 4 or min(shape) < 1:
        raise ValueError(f"--grid: expected four positive counts like 5x5x3x6, got '{text}'")
    return shape  # type: ignore[return-value]


def parse_grid(text: str) -> tuple[int, int, int, int] | str:
    """'5x5x3x6' -> (5, 5, 3, 6); 'inside:200' -> 'inside:200' (M points in E_p)."""
    if text.lower().startswith(INSIDE_PREFIX):
        count_text = text[len(INSIDE_PREFIX):]
        if not count_text.isdigit() or not 1 <= int(count_text) <= MAX_INSIDE_POINTS:
            raise ValueError(f"--grid: expected inside:M with M in 1..{MAX_INSIDE_POINTS}, "
                             f"got '{text}'")
        return f"{INSIDE_PREFIX}{int(count_text)}"
    return parse_shape(text)


def _inside_count(grid) -> int | None:
    """M of a parsed 'inside:M' grid, None for a box grid."""
    return int(grid[len(INSIDE_PREFIX):]) if isinstance(grid, str) else None


def describe_grid(grid) -> str:
    """The grid as the summaries name it."""
    count = _inside_count(grid)
    if count is not None:
        return f"{count} points uniform in E_p (scrambled Sobol, seed 0)"
    return f"grid {'x'.join(map(str, grid))} over P"


def make_points(dp_max, grid) -> np.ndarray:
    """The perturbations (M, 4) of a parsed grid: the box grid, or the points in E_p."""
    count = _inside_count(grid)
    return make_grid(dp_max, grid) if count is None else ellipsoid_points(dp_max, count)


def ellipsoid_points(dp_max, count: int, seed: int = 0) -> np.ndarray:
    """`count` points uniform in E_p: a scrambled Sobol sequence in [-1, 1]^4 (seeded, so
    the same every time), the points outside the unit ball dropped, scaled by dp_max."""
    from scipy.stats import qmc

    sobol = qmc.Sobol(d=4, scramble=True, seed=seed)
    kept: list[np.ndarray] = []
    n = 0
    while n < count:
        cube = 2.0 * sobol.random(256) - 1.0   # powers of two keep the sequence balanced
        ball = cube[np.sum(cube**2, axis=1) <= 1.0]
        kept.append(ball)
        n += len(ball)
    return np.concatenate(kept)[:count] * np.asarray(dp_max, dtype=float)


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
