"""Small helpers that build rerun component data as Arrow arrays directly, in bulk.

rerun's converters handle one batch at a time well but turn a Python list of variable-length
strips or tensors into one Arrow conversion per item. Here a whole episode's worth of strips
(or matrices) becomes one Arrow array built from flat numpy buffers and offsets; rerun passes
arrays of the exact component type straight through (`BaseBatch.__init__`).
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun._unions import build_dense_union
from rerun.encodings import TensorBufferBatch, TensorDataBatch, Utf8PairBatch

_STRIP3D = rr.components.LineStrip3DBatch._ARROW_DATATYPE
_VEC3 = _STRIP3D.value_type


def rgba(colors: np.ndarray) -> pa.Array:
    """``(n, 4)`` uint8 RGBA to rerun's packed ``uint32`` colour array."""
    c = np.asarray(colors, dtype=np.uint32).reshape(-1, 4)
    return pa.array((c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | c[:, 3], type=pa.uint32())


def strips3d(points: np.ndarray, counts: np.ndarray) -> pa.Array:
    """Line strips from flat ``points (P, 3)`` and the number of points of each strip ``counts (n,)``."""
    pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    flat = pa.FixedSizeListArray.from_arrays(pa.array(pts, type=pa.float32()), 3)
    return pa.ListArray.from_arrays(pa.array(offsets, type=pa.int32()), flat.cast(_VEC3), type=_STRIP3D)


def segments3d(a: np.ndarray, b: np.ndarray) -> pa.Array:
    """Two-point strips from ``a (n, 3)`` to ``b (n, 3)``."""
    n = len(a)
    pts = np.stack([a, b], axis=1).reshape(-1, 3) if n else np.zeros((0, 3))
    return strips3d(pts, np.full(n, 2))


def take_strings(table: pa.Array, index: np.ndarray) -> pa.Array:
    """``table[index]`` as a utf8 array, in C (no Python string per element)."""
    return table.take(pa.array(np.asarray(index, dtype=np.int64)))


def utf8_pairs(table: pa.Array, first: np.ndarray, second: np.ndarray) -> pa.Array:
    """``Utf8Pair`` array (graph edges) of ``(table[first[k]], table[second[k]])``."""
    t = Utf8PairBatch._ARROW_DATATYPE
    return pa.StructArray.from_arrays([take_strings(table, first), take_strings(table, second)], fields=list(t))


def tensors(data: np.ndarray, names: list[str] | None = None) -> pa.Array:
    """A column of float32 tensors: ``data (n, *shape)`` becomes ``n`` tensors of shape ``shape``."""
    t = TensorDataBatch._ARROW_DATATYPE
    n, shape = data.shape[0], data.shape[1:]
    size = int(np.prod(shape))
    shape_col = pa.ListArray.from_arrays(
        pa.array(np.arange(n + 1, dtype=np.int32) * len(shape)),
        pa.array(np.tile(np.asarray(shape, dtype=np.uint64), n), type=pa.uint64()),
    ).cast(t.field("shape").type)
    if names is None:
        names_col = pa.nulls(n, type=t.field("names").type)
    else:
        names_col = pa.ListArray.from_arrays(
            pa.array(np.arange(n + 1, dtype=np.int32) * len(names)), pa.array(names * n, pa.utf8())
        ).cast(t.field("names").type)
    flat = np.ascontiguousarray(data, dtype=np.float32).reshape(-1)
    inner = pa.ListArray.from_arrays(pa.array(np.arange(n + 1, dtype=np.int32) * size), pa.array(flat, pa.float32()))
    buffer = build_dense_union(TensorBufferBatch._ARROW_DATATYPE, discriminant="F32", child=inner)
    return pa.StructArray.from_arrays([shape_col, names_col, buffer], fields=list(t))
