"""granpore._numba: the borrowed (reference-count-free) array view used by the kernels."""

import numpy as np
import pytest

from granpore._numba import borrowed, njit


@njit(cache=True)
def _fill_through_view(a, value):
    v = borrowed(a)
    for i in range(v.shape[0]):
        for j in range(v.shape[1]):
            v[i, j] = value * (i * v.shape[1] + j)
    return v.sum()


def test_borrowed_view_reads_and_writes_the_owner():
    a = np.zeros((3, 4))
    total = _fill_through_view(a, 2.0)
    assert np.array_equal(a, 2.0 * np.arange(12).reshape(3, 4))     # writes reach the owner
    assert total == pytest.approx(2.0 * 66)                         # reads see them


def test_borrowed_refuses_a_strided_array():
    a = np.zeros((4, 6))[:, ::2]
    with pytest.raises(ValueError, match="C-contiguous"):
        _fill_through_view(a, 1.0)
