"""Typed Hydra nodes generated from the library's dataclasses, shared by every command that composes a config.

``task_node`` gives one preset's full resolved `TaskSpec` as a typed node (so every task key can be overridden and
an unknown one fails); ``net_node`` gives an agent net's or critic's config. The nodes are generated from the
dataclasses the code uses, so a field added there appears on the command line with its default and type, and
there is no second copy of any default.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from typing import Any, Literal, Optional

from hgap_mj.algos.config import to_plain
from hgap_mj.env import TaskSpec, load_task
from hgap_mj.env.task import legacy_keys
from hgap_mj.nets import AGENTS, CRITICS


def omegaconf_type(hint: Any) -> Any:
    """An OmegaConf-supported annotation for a dataclass field annotation."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is Literal:
        return type(args[0])
    if origin in (typing.Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        inner = omegaconf_type(rest[0]) if len(rest) == 1 else Any
        return Optional[inner] if type(None) in args else inner
    if origin in (tuple, list):
        item = args[0] if args else Any
        item = Any if item in (dict, Ellipsis) or typing.get_origin(item) is dict else omegaconf_type(item)
        return list[item]
    if origin is dict or hint is dict or dataclasses.is_dataclass(hint):  # nested configs: checked by their class
        return dict[str, Any]
    if hint in (int, float, bool, str):
        return hint
    return Any


def schema(cls_name: str, source: type, values: dict[str, Any], skip: tuple[str, ...] = (),
           name: str | None = None) -> Any:
    """An instance of a generated dataclass with ``source``'s fields (types mapped), defaulting to ``values``.

    With ``name``, a leading ``name: str`` field holds it (the group choice, e.g. ``model.name``).
    """
    hints = typing.get_type_hints(source)
    specs: list[tuple[str, Any, Any]] = [("name", str, dataclasses.field(default=name))] if name is not None else []
    for f in dataclasses.fields(source):
        if f.name in skip:
            continue
        v = values[f.name]
        default = dataclasses.field(default_factory=functools.partial(to_plain, v)) if isinstance(v, (list, dict)) \
            else dataclasses.field(default=v)
        specs.append((f.name, omegaconf_type(hints[f.name]), default))
    return dataclasses.make_dataclass(cls_name, specs)()


def task_node(name: str) -> Any:
    """The typed node of preset ``name``: its full TaskSpec as defaults (``name`` included), and its scenario's flat
    keys of earlier versions at null (``task.spread_radius=0.3`` still sets ``task.rules.radius``)."""
    task = load_task(name)
    node = schema(f"Task_{name}", TaskSpec, to_plain(dataclasses.asdict(task)))
    legacy = [(key, Optional[Any], dataclasses.field(default=None)) for key in legacy_keys(task.scenario)]
    return dataclasses.make_dataclass(f"Task_{name}", legacy, bases=(type(node),))()


def net_node(kind: str, name: str) -> Any:
    """The typed node of agent net (``kind="model"``) or critic (``"critic"``) ``name``: ``name`` plus its config fields."""
    cls = (AGENTS if kind == "model" else CRITICS)[name].config_cls
    defaults = to_plain(dataclasses.asdict(cls()))
    return schema(f"{kind.capitalize()}_{name}", cls, defaults, skip=("feature_names",), name=name)
