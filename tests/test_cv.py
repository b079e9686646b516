"""Cross-validation over sequences: folds, selection on training folds only, the held-out score."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxsal.sweep import cross_validate, folds


@pytest.mark.parametrize("n, k", [(5, 2), (19, 5), (7, 7), (10, 3)])
def test_folds_partition_and_balance(n, k):
    parts = folds(n, k, seed=3)
    assert len(parts) == k
    np.testing.assert_array_equal(np.sort(np.concatenate(parts)), np.arange(n))
    sizes = [len(p) for p in parts]
    assert max(sizes) - min(sizes) <= 1
    assert [p.tolist() for p in folds(n, k, seed=3)] == [p.tolist() for p in parts]  # seeded
    assert folds(n, None)[0].shape == (1,)  # leave one out


def test_folds_errors():
    with pytest.raises(ValueError, match="at least 2 sequences"):
        folds(1, 2)
    with pytest.raises(ValueError, match="between 2 and"):
        folds(4, 5)


def test_selection_by_hand():
    # setting 0 is great on a, b and poor on c, d; setting 1 the reverse, setting 2 middling everywhere
    scores = np.array([[0.9, 0.9, 0.1, 0.1], [0.1, 0.1, 0.9, 0.9], [0.5, 0.5, 0.5, 0.5]])
    cv = cross_validate(scores, list("abcd"), fold_indices=[np.array([0, 1]), np.array([2, 3])])
    # fold {a, b} trains on {c, d}: picks 1, which scores 0.1 on a, b; and vice versa
    assert cv.chosen == [1, 0]
    assert cv.held_out == [pytest.approx(0.1), pytest.approx(0.1)]
    assert cv.score == pytest.approx(0.1) and cv.final_score == pytest.approx(0.5)
    assert cv.per_sequence == {"a": pytest.approx(0.1), "b": pytest.approx(0.1), "c": pytest.approx(0.1), "d": pytest.approx(0.1)}
    assert cv.folds == [["a", "b"], ["c", "d"]]
    # ties go to the lowest index; the final choice uses every sequence
    assert cv.final == 0  # 0, 1 and 2 all average 0.5


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 6), st.integers(3, 9), st.integers(0, 2**16), st.data())
def test_held_out_sequences_never_influence_their_folds_choice(p, n, seed, data):
    k = data.draw(st.integers(2, n))
    rng = np.random.default_rng(seed)
    scores = rng.uniform(size=(p, n))
    names = [f"s{i}" for i in range(n)]
    base = cross_validate(scores, names, k=k, seed=seed)
    parts = folds(n, k, seed)
    for f, test in enumerate(parts):
        changed = scores.copy()
        changed[:, test] = rng.uniform(size=(p, len(test)))  # anything at all on the held-out sequences
        again = cross_validate(changed, names, k=k, seed=seed)
        assert again.chosen[f] == base.chosen[f]
        assert again.train[f] == pytest.approx(base.train[f])
    # the CV score is the mean of each sequence's held-out score, each sequence once
    assert base.score == pytest.approx(np.mean(list(base.per_sequence.values())))
    assert set(base.per_sequence) == set(names)


def test_bad_tables():
    with pytest.raises(ValueError, match=r"\(P, S\)"):
        cross_validate(np.zeros((2, 3)), ["a", "b"], k=2)
    with pytest.raises(ValueError, match="partition"):
        cross_validate(np.zeros((2, 3)), ["a", "b", "c"], fold_indices=[np.array([0]), np.array([0, 1])])
