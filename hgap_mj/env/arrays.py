"""One code path for numpy arrays and torch tensors: the env's maths asks its inputs for their array namespace.

numpy arrays get numpy itself, whose main namespace holds the array-API names (``atan2``, ``concat``,
``linalg.vector_norm``, ``astype``) since 2.1, so the numpy path costs nothing extra; torch tensors (on any
device) get the array-API namespace from array-api-compat. What the standard lacks is here: a scatter-add.
"""

from __future__ import annotations

from typing import Any

import array_api_compat
import numpy as np


def namespace(*arrays: Any) -> Any:
    """The array namespace of `arrays`: numpy if they are all numpy arrays (or Python scalars), else theirs."""
    if all(isinstance(a, (np.ndarray, np.generic, bool, int, float)) for a in arrays):
        return np
    return array_api_compat.array_namespace(*(a for a in arrays if not isinstance(a, (bool, int, float))))


def device(x: Any) -> Any:
    """The device of array `x` ("cpu" for numpy)."""
    return "cpu" if isinstance(x, np.ndarray) else array_api_compat.device(x)


def add_at(xp: Any, target: Any, index: tuple[Any, ...], values: Any) -> None:
    """target[index] += values in place, with repeated indices accumulating (numpy's ``add.at``)."""
    if xp is np:
        np.add.at(target, index, values)
    else:
        target.index_put_(index, values, accumulate=True)
