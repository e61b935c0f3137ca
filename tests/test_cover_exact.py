"""The set cover of the gain sets pinned by small tables whose answers are known (checked by brute force):
the fewest sets, the most pairs a few sets pass, which column stands for a pattern, dominated patterns, a
table no set passes (``make mutation``; ``docs/testing.md``)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pipeline.errors import ParameterError
from pipeline.tune.cover import _patterns, min_cover


def _most_covered(passes: np.ndarray, n: int) -> int:
    """The most rows ``n`` columns pass, by trying every combination."""
    best = 0
    for comb in itertools.combinations(range(passes.shape[1]), min(n, passes.shape[1])):
        best = max(best, int(passes[:, list(comb)].any(axis=1).sum()))
    return best


def test_the_fewest_sets_and_the_pairs_they_pass() -> None:
    passes = np.array([[1, 0, 0, 1],
                       [1, 0, 1, 0],
                       [0, 1, 0, 0],
                       [0, 0, 0, 0]], dtype=bool)          # pair 3: no set passes it
    c = min_cover(passes, 4)
    assert c.minimal == 2
    assert sorted(c.columns) == [0, 1]
    np.testing.assert_array_equal(c.covered, [True, True, True, False])
    assert c.method == "exact minimum set cover (integer program, HiGHS) over 2 distinct coverage patterns"
    c2 = min_cover(passes, 2)                               # the limit is the minimum: the same cover
    assert sorted(c2.columns) == [0, 1]
    assert c2.minimal == 2
    assert c2.method == c.method                            # a full cover, not a maximum coverage


def test_with_fewer_sets_than_a_cover_needs_the_most_pairs_are_passed() -> None:
    passes = np.array([[1, 0, 0],
                       [1, 0, 0],
                       [0, 1, 0],
                       [0, 0, 1],
                       [0, 1, 0]], dtype=bool)
    c = min_cover(passes, 1)
    assert c.minimal == 3
    assert len(c.columns) == 1
    assert int(c.covered.sum()) == 2 == _most_covered(passes, 1)
    assert c.method == ("exact maximum coverage with 1 set(s) (integer program, HiGHS); a full cover needs 3")
    c2 = min_cover(passes, 2)
    assert len(c2.columns) == 2
    assert int(c2.covered.sum()) == 4 == _most_covered(passes, 2)
    np.testing.assert_array_equal(c2.covered, passes[:, list(c2.columns)].any(axis=1))


def test_random_tables_against_brute_force() -> None:
    rng = np.random.default_rng(11)
    for _ in range(40):
        passes = rng.random((6, 7)) < 0.3
        for limit in (1, 2):
            c = min_cover(passes, limit)
            assert len(c.columns) <= limit
            assert int(c.covered.sum()) == _most_covered(passes, limit)
            np.testing.assert_array_equal(c.covered, passes[:, list(c.columns)].any(axis=1) if c.columns else
                                          np.zeros(6, dtype=bool))


def test_the_best_scoring_column_stands_for_its_pattern() -> None:
    passes = np.array([[1, 1, 1, 0],
                       [0, 0, 0, 1]], dtype=bool)            # columns 0-2 share one pattern
    assert sorted(min_cover(passes, 2, score=np.array([0.1, 0.5, 0.3, 0.0])).columns) == [1, 3]
    assert sorted(min_cover(passes, 2, score=np.array([0.9, 0.5, 0.3, 0.0])).columns) == [0, 3]
    assert sorted(min_cover(passes, 2, score=np.array([-1.0, -0.5, 0.2, 0.0])).columns) == [2, 3]
    assert sorted(min_cover(passes, 2).columns) == [0, 3]           # no score: the first of the pattern


def test_a_pattern_another_contains_is_dropped() -> None:
    passes = np.array([[1, 1, 0, 0],
                       [0, 1, 0, 1],
                       [0, 0, 1, 0]], dtype=bool)           # column 0 ({0}) and 3 ({1}) lie inside column 1
    P, rep = _patterns(passes, np.zeros(4))
    assert P.shape == (3, 2)
    assert sorted(rep.tolist()) == [1, 2]
    assert sorted(min_cover(passes, 3).columns) == [1, 2]
    # equal patterns are one, not two that contain each other
    same = np.array([[1, 1], [1, 1]], dtype=bool)
    P, rep = _patterns(same, np.zeros(2))
    assert P.shape == (2, 1)


def test_a_table_no_set_passes() -> None:
    c = min_cover(np.zeros((3, 5), dtype=bool), 2)
    assert c.columns == ()
    assert c.minimal == 0
    np.testing.assert_array_equal(c.covered, [False, False, False])
    assert c.covered.dtype == bool
    assert c.method == "no gear pair is passed by any gain set"
    P, rep = _patterns(np.zeros((3, 5), dtype=bool), np.zeros(5))
    assert P.shape == (3, 0)
    assert rep.size == 0


@pytest.mark.parametrize("limit", [0, -1])
def test_a_drive_holds_at_least_one_set(limit: int) -> None:
    with pytest.raises(ParameterError, match=rf"^max sets: expected at least 1 gain set, got {limit}$"):
        min_cover(np.ones((2, 2), dtype=bool), limit)


def test_one_set_may_be_enough() -> None:
    passes = np.array([[1, 0], [1, 1]], dtype=bool)
    c = min_cover(passes, 1)
    assert c.columns == (0,)
    assert c.minimal == 1
    assert c.covered.all()


def test_a_table_of_numbers_is_read_as_passes() -> None:
    """Any non-zero entry passes (the table as ``worst margin >= 0`` gives it, or as a user's 0/1 file)."""
    c = min_cover([[0.5, 0.0], [0.0, 2.0]], 2)
    assert sorted(c.columns) == [0, 1]
    assert c.covered.tolist() == [True, True]
    assert c.covered.dtype == bool
