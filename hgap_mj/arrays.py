"""One code path for numpy arrays and torch tensors: the env's and the worlds' maths asks its inputs for their
array namespace.

numpy arrays get numpy itself, whose main namespace holds the array-API names (``atan2``, ``concat``,
``linalg.vector_norm``, ``astype``) since 2.1, so the numpy path costs nothing extra; torch tensors (on any
device) get the array-API namespace from array-api-compat. What the standard lacks is here: a scatter-add, a scatter
along an axis, copies, and the way back to the host.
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


def put_along_axis(xp: Any, target: Any, index: Any, values: Any, axis: int) -> None:
    """target[..., index, ...] = values along `axis`, in place (numpy's ``put_along_axis``)."""
    if xp is np:
        np.put_along_axis(target, index, values, axis=axis)
    else:
        target.scatter_(axis, index, values)


def copy(x: Any) -> Any:
    """A copy of array `x` on its device."""
    return x.copy() if isinstance(x, np.ndarray) else x.clone()


def host(x: Any) -> np.ndarray:
    """`x` as a numpy array: itself if it is one, else copied from its device."""
    if isinstance(x, np.ndarray):
        return x
    return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)


def on_host(tree: Any) -> Any:
    """`tree` (an array, or dicts, tuples and lists of them, nested) with every array as a numpy array (`host`)."""
    if isinstance(tree, dict):
        return {k: on_host(v) for k, v in tree.items()}
    if isinstance(tree, (tuple, list)):
        return type(tree)(on_host(v) for v in tree)
    return host(tree) if hasattr(tree, "shape") else tree
