"""Tests of teleop_drake.common.packed: results whose array fields share one packed array."""

import numpy as np

from teleop_drake.common.packed import PackedArray, PackedResult, packed_layout


class _Result(PackedResult):
    vector = PackedArray()
    matrix = PackedArray()

    def __init__(self, vector, matrix, label):
        self.vector, self.matrix, self.label = vector, matrix, label


_LAYOUT = packed_layout((("vector", 3), ("matrix", (2, 4))))


def test_packed_layout_lays_fields_end_to_end():
    """Each field's slice starts where the one before it ends and holds its shape's entry count."""
    assert _LAYOUT == {"vector": (slice(0, 3), (3,)), "matrix": (slice(3, 11), (2, 4))}


def test_packed_fields_are_views_of_their_slices():
    """A packed result's field is its slice of the packed array, reshaped, sharing its memory;
    the other fields are the keywords given."""
    packed = np.arange(11.0)
    result = _Result.packed(packed, _LAYOUT, label="step")
    np.testing.assert_array_equal(result.vector, [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(result.matrix, np.arange(3.0, 11.0).reshape(2, 4))
    assert np.shares_memory(result.matrix, packed)
    assert result.label == "step"
    packed[3] = -1.0
    assert result.matrix[0, 0] == -1.0


def test_a_field_read_twice_is_the_same_array():
    """The view is made on first read and kept: a second read gives the same object."""
    result = _Result.packed(np.zeros(11), _LAYOUT)
    assert result.matrix is result.matrix


def test_fields_set_one_by_one_read_back_as_set():
    """A result made field by field holds its arrays (no packed array), and a field set on a
    packed result replaces its view."""
    vector, matrix = np.ones(3), np.eye(2, 4)
    result = _Result(vector, matrix, "fields")
    assert result.vector is vector and result.matrix is matrix
    packed = _Result.packed(np.zeros(11), _LAYOUT)
    packed.vector = vector
    assert packed.vector is vector
    np.testing.assert_array_equal(packed.matrix, np.zeros((2, 4)))


def test_the_descriptor_reads_from_the_class():
    """On the class the field is the descriptor itself."""
    assert isinstance(_Result.vector, PackedArray)
