"""The fewest gain sets that pass every gear pair: set cover on the grid's feasibility table, solved exactly.

A drive holds a few parameter sets; each gear pair is assigned one.  Given the table ``passes[p, s]`` (gain
set ``s`` meets every requirement on pair ``p``), the fewest sets that pass every coverable pair is the
minimum set cover

    minimise sum_s x_s  subject to  sum_s passes[p, s] x_s >= 1 for every pair p,  x_s in {0, 1},

and, when a drive holds fewer sets than that, the most pairs that ``n`` sets can pass is the maximum
coverage problem

    maximise sum_p y_p  subject to  y_p <= sum_s passes[p, s] x_s,  sum_s x_s <= n,  x, y in {0, 1}.

Both are solved exactly as integer programs by HiGHS (:func:`scipy.optimize.milp`) after the columns are
reduced to their distinct coverage patterns, and with the patterns that another pattern contains removed
(a cover never needs them): the table of 36 pairs and tens of thousands of grid sets becomes a few dozen
columns, solved in milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp

from pipeline.errors import ParameterError


@dataclass(frozen=True)
class Cover:
    """The chosen columns of a feasibility table and the pairs they pass.

    Attributes
    ----------
    columns : tuple of int
        Chosen column indices into the table (gain sets), at most the limit asked for.
    covered : (n_pairs,) bool ndarray
        The pairs that one of the chosen columns passes.
    minimal : int
        The fewest columns that pass every coverable pair (0 if no pair is coverable).
    method : str
        How it was solved.
    """

    columns: tuple[int, ...]
    covered: np.ndarray
    minimal: int
    method: str


def _patterns(passes: np.ndarray, score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct, undominated coverage patterns (n_pairs, k) and the best-scoring column of each."""
    cols = passes.T
    keep = cols.any(axis=1)
    if not keep.any():
        return np.zeros((passes.shape[0], 0), dtype=bool), np.zeros(0, dtype=np.intp)
    idx = np.flatnonzero(keep)
    uniq, inverse = np.unique(cols[idx], axis=0, return_inverse=True)
    inverse = np.asarray(inverse).ravel()
    # the best column of each pattern: the highest score
    order = np.lexsort((-score[idx], inverse))
    first = np.searchsorted(inverse[order], np.arange(uniq.shape[0]))
    rep = idx[order[first]]
    # drop a pattern that another (different) pattern contains
    u = uniq.astype(np.int32)
    inter = u @ u.T                                   # |A and B|
    size = u.sum(axis=1)
    contained = (inter == size[:, None]) & (size[None, :] > size[:, None])
    undominated = ~contained.any(axis=1)
    return uniq[undominated].T, rep[undominated]


def _solve(c: np.ndarray, constraints: list[LinearConstraint], n: int) -> np.ndarray:
    res = milp(c, constraints=constraints, integrality=np.ones(n), bounds=Bounds(0, 1))
    if res.x is None:
        msg = f"set cover: the integer program found no solution ({res.message})"
        raise ParameterError(msg)
    return np.round(res.x).astype(bool)


def min_cover(passes: np.ndarray, limit: int, score: np.ndarray | None = None) -> Cover:
    """The fewest columns of ``passes`` (n_pairs, n_sets) passing every coverable pair, at most ``limit`` of them.

    A pair that no column passes is left out.  With ``limit`` below the minimum, the ``limit`` columns that
    pass the most pairs.  ``score`` (n_sets,) picks the column that stands for a coverage pattern (higher
    is better: the worst margin over the pairs it passes, say).

    Parameters
    ----------
    passes : (n_pairs, n_sets) bool ndarray
        Whether each set passes each pair.
    limit : int
        The most columns wanted.
    score : (n_sets,) ndarray, optional
        Which of equivalent columns to prefer.

    Returns
    -------
    Cover
        The columns chosen, the pairs each serves, and whether the cover is exact or greedy.
    """
    if limit < 1:
        msg = f"max sets: expected at least 1 gain set, got {limit}"
        raise ParameterError(msg)
    passes = np.asarray(passes, dtype=bool)
    sc = np.zeros(passes.shape[1]) if score is None else np.asarray(score, dtype=float)
    P, rep = _patterns(passes, sc)
    coverable = P.any(axis=1)
    if not coverable.any():
        return Cover((), np.zeros(passes.shape[0], dtype=bool), 0, "no gear pair is passed by any gain set")
    A = P[coverable].astype(float)                       # (n_cov, k)
    k = A.shape[1]
    x = _solve(np.ones(k), [LinearConstraint(A, lb=1.0)], k)
    minimal = int(x.sum())
    method = f"exact minimum set cover (integer program, HiGHS) over {k} distinct coverage patterns"
    if minimal > limit:
        n_cov = A.shape[0]
        # variables [x (k), y (n_cov)]: maximise sum y
        c = np.concatenate([np.zeros(k), -np.ones(n_cov)])
        link = LinearConstraint(np.hstack([-A, np.eye(n_cov)]), ub=0.0)
        budget = LinearConstraint(np.concatenate([np.ones(k), np.zeros(n_cov)])[None, :], ub=float(limit))
        x = _solve(c, [link, budget], k + n_cov)[:k]
        method = (f"exact maximum coverage with {limit} set(s) (integer program, HiGHS); a full cover needs "
                  f"{minimal}")
    chosen = tuple(int(rep[j]) for j in np.flatnonzero(x))
    covered = np.asarray(passes[:, list(chosen)].any(axis=1))
    return Cover(chosen, covered, minimal, method)
