"""Component columns for `send_columns`, built in bulk from numpy through rerun's public API.

Most fields take numpy input that rerun converts in one vectorised call: packed colours (`rgba`),
string arrays (`take_strings`, `utf8_pairs`). Two do not: line strips are converted one strip at a
time, and `Tensor` data one tensor per call (a list of tensors is refused: "Tensors do not support
batches"). For those, rerun converts one item and pyarrow repeats that item's Arrow layout for the
whole column (`strips3d`, `segments3d`, `tensors`); `bulk_columns` sends the result as a
`rr.ComponentColumn` under the archetype's own descriptor. No private rerun name is used; what
is assumed is the Arrow layout of those components, and tests/test_viz.py compares every helper
here with rerun's item-by-item conversion, so a rerun release that changes a layout fails there.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr


class Arrow:
    """Component data already in rerun's Arrow layout: a `rr.ComponentBatchLike` for `rr.ComponentColumn`."""

    def __init__(self, array: pa.Array) -> None:
        self.array = array

    def as_arrow_array(self) -> pa.Array:
        return self.array


def bulk_columns(archetype: Any, **fields: Any) -> rr.ComponentColumnList:
    """``archetype.columns(**fields)``, where a field given as `Arrow` goes in as it is.

    Each `Arrow` field becomes a `rr.ComponentColumn` with the archetype's descriptor for it
    (``archetype.descriptor_<field>()``); like ``.columns``, every column is one instance per row
    until ``.partition(lengths)``.
    """
    bulk = {k: v for k, v in fields.items() if isinstance(v, Arrow)}
    cols = list(archetype.columns(**{k: v for k, v in fields.items() if k not in bulk}))
    cols += [rr.ComponentColumn(getattr(archetype, f"descriptor_{k}")(), v) for k, v in bulk.items()]
    return rr.ComponentColumnList(cols)


def rgba(colors: np.ndarray) -> np.ndarray:
    """``(n, 4)`` uint8 RGBA to packed ``0xRRGGBBAA`` ``uint32 (n,)`` (rerun's documented packed-colour input)."""
    c = np.asarray(colors, dtype=np.uint32).reshape(-1, 4)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | c[:, 3]


def _converted(item: Any, descriptor: Any) -> pa.Array:
    """rerun's own Arrow conversion of the ``descriptor`` component of archetype instance ``item``."""
    for batch in item.as_component_batches():
        if batch.component_descriptor() == descriptor:
            return batch.as_arrow_array()
    raise LookupError(f"{type(item).__name__} has no {descriptor} component")


def strips3d(points: np.ndarray, counts: np.ndarray) -> Arrow:
    """Line strips from flat ``points (P, 3)`` and the number of points of each strip ``counts (n,)``.

    rerun converts all points as one strip; the strips are that strip's points re-cut at ``counts``.
    """
    pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
    offsets = np.concatenate([[0], np.cumsum(counts, dtype=np.int64)]).astype(np.int32)
    if offsets[-1] != len(pts):
        raise ValueError(f"strip counts sum to {offsets[-1]}, but there are {len(pts)} points")
    one = _converted(rr.LineStrips3D([pts]), rr.LineStrips3D.descriptor_strips())
    return Arrow(pa.ListArray.from_arrays(pa.array(offsets, pa.int32()), one.values, type=one.type))


def segments3d(a: np.ndarray, b: np.ndarray) -> Arrow:
    """Two-point strips from ``a (n, 3)`` to ``b (n, 3)``."""
    n = len(a)
    pts = np.stack([a, b], axis=1).reshape(-1, 3) if n else np.zeros((0, 3))
    return strips3d(pts, np.full(n, 2))


def take_strings(table: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``table[index]`` for a ``table`` of str in a numpy object array (no new Python string per element)."""
    return table[np.asarray(index, dtype=np.int64)]


def utf8_pairs(table: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """``Utf8Pair`` rows (graph edges) ``(table[first[k]], table[second[k]])`` as a ``(n, 2)`` string array."""
    return np.stack([take_strings(table, first), take_strings(table, second)], axis=1)


def tensors(data: np.ndarray, names: list[str] | None = None) -> Arrow:
    """A column of float32 tensors: ``data (n, *shape)`` becomes ``n`` tensors of shape ``shape``.

    rerun converts the first tensor; every other field of it (shape, dimension names) is the same
    for all ``n``, and its ``buffer`` union gets all ``n`` value lists under the variant rerun chose.
    """
    n, shape = data.shape[0], data.shape[1:]
    flat = np.ascontiguousarray(data, dtype=np.float32).reshape(n, -1)
    first = flat[0].reshape(shape) if n else np.zeros(shape, dtype=np.float32)
    one = _converted(rr.Tensor(first, dim_names=names), rr.Tensor.descriptor_data())
    buf = one.field("buffer")
    utype = buf.type
    code = buf.type_codes[0].as_py()
    child = utype.type_codes.index(code)
    values = pa.ListArray.from_arrays(pa.array(np.arange(n + 1, dtype=np.int32) * flat.shape[1]),
                                      pa.array(flat.reshape(-1), pa.float32()), type=utype.field(child).type)
    children = [values if k == child else pa.array([], type=utype.field(k).type) for k in range(utype.num_fields)]
    ids, offsets = pa.array(np.full(n, code, dtype=np.int8)), pa.array(np.arange(n, dtype=np.int32))
    buffer = pa.Array.from_buffers(utype, n, [None, ids.buffers()[1], offsets.buffers()[1]], children=children)
    same = pa.array(np.zeros(n, dtype=np.int64))
    arrays = [buffer if f.name == "buffer" else one.field(i).take(same) for i, f in enumerate(one.type)]
    return Arrow(pa.StructArray.from_arrays(arrays, fields=list(one.type)))
