"""Results packed in one array: a compiled kernel returns one array, not one per field (each array
it returns costs a Python object and numba's boxing, about 1 us a step in the loop), and the
result's array fields are views of it, made when first read (the loop reads a few of them every
step; the logs read the rest at their rate)."""

from __future__ import annotations

import numpy as np


def packed_layout(sizes: tuple[tuple[str, int | tuple[int, ...]], ...]) -> dict[str, tuple[slice, tuple]]:
    """Field name to (its slice of the packed array, its shape) for fields of these sizes (an
    entry count, or a shape) laid out one after the other in this order."""
    layout, start = {}, 0
    for name, size in sizes:
        shape = (size,) if isinstance(size, int) else tuple(size)
        count = int(np.prod(shape))
        layout[name] = (slice(start, start + count), shape)
        start += count
    return layout


class PackedArray:
    """An array field of a result class whose instances either hold each field (set as an array)
    or share one packed array: then the field is the view of its slice in the instance's
    ``_layout`` (packed_layout), reshaped, made on first read and kept. The instance's ``_packed``
    holds the array; a result made so is read-only by contract (its fields share memory).

    A non-data descriptor: a field set, or made on first read, lives in the instance's
    ``__dict__`` under its own name, so every later read is a plain attribute lookup that does
    not call the descriptor."""

    def __set_name__(self, owner, name: str) -> None:
        self._name = name

    def __get__(self, instance, owner=None):
        if instance is None:
            return self
        part, shape = instance._layout[self._name]
        view = instance._packed[part]
        if len(shape) > 1:
            view = view.reshape(shape)
        instance.__dict__[self._name] = view
        return view


class PackedResult:
    """A result class whose PackedArray fields may be views of one packed array:
    :meth:`packed` makes such a result."""

    @classmethod
    def packed(cls, packed: np.ndarray, layout: dict[str, tuple[slice, tuple]], **values):
        """The result whose PackedArray fields are the slices ``layout`` gives (packed_layout) of
        ``packed``, made on first read, and whose other fields are ``values``."""
        result = cls.__new__(cls)
        result.__dict__.update(values, _packed=packed, _layout=layout)
        return result
