"""Reading a recording back (rerun 0.41 has no `rerun.dataframe`): entity → rows of one component.

    rb = Readback("episode.rrd")
    steps, poses = rb.rows("/world/robots/L0", "Transform3D:translation")

Used by the round-trip tests; handy for checking what a file holds.
"""

from __future__ import annotations

import os
from collections import defaultdict
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr


class Readback:
    """All chunks of the first recording of an `.rrd`, indexed by entity path.

    Args:
        path: the `.rrd`.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        reader = rr.chunk.RrdReader(path)
        self.chunks: dict[str, list[Any]] = defaultdict(list)
        for chunk in reader.stream().to_chunks():
            self.chunks[chunk.entity_path].append(chunk)

    @property
    def entities(self) -> list[str]:
        return sorted(self.chunks)

    def rows(self, entity: str, component: str, timeline: str = "step") -> tuple[np.ndarray, list[Any]]:
        """The temporal rows of ``entity`` that hold ``component``, sorted by ``timeline``.

        Returns:
            ``steps (n,)`` and the ``n`` values (each a list of the row's instances, as Python objects).
        """
        steps: list[np.ndarray] = []
        values: list[Any] = []
        for chunk in self.chunks.get(entity, []):
            if chunk.is_static:
                continue
            batch: pa.RecordBatch = chunk.to_record_batch()
            if component not in batch.schema.names or timeline not in batch.schema.names:
                continue
            col = batch.column(component)
            valid = np.asarray(col.is_valid())
            steps.append(np.asarray(batch.column(timeline))[valid])
            values.extend(v for v, ok in zip(col.to_pylist(), valid) if ok)
        if not steps:
            return np.zeros(0, dtype=np.int64), []
        s = np.concatenate(steps)
        order = np.argsort(s, kind="stable")
        return s[order], [values[k] for k in order]

    def static(self, entity: str, component: str) -> Any:
        """The static value of ``component`` on ``entity`` (a list of instances), or None."""
        for chunk in self.chunks.get(entity, []):
            if chunk.is_static:
                batch = chunk.to_record_batch()
                if component in batch.schema.names:
                    return batch.column(component).to_pylist()[-1]
        return None


def tensor_values(value: Any) -> np.ndarray:
    """A `Tensor:data` row value (a list with one tensor struct) as a numpy array of its shape."""
    t = value[0]
    return np.asarray(t["buffer"], dtype=np.float64).reshape([int(d) for d in t["shape"]])
