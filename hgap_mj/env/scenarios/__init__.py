"""Scenarios: the game a task plays in the shared world, picked by `TaskSpec.scenario`.

A scenario is one module of this package: a `Scenario` subclass with a `name` (its state, rows, engage rule,
reward, termination and built-in controller; `base.py` gives the interface and what it may use of the env,
`Arena`) and a frozen `Rules` dataclass of its task keys (`task.rules`). The modules are found here, so a new
scenario is that module plus a preset in `tasks/`.
"""

from __future__ import annotations

import importlib
import pkgutil

from hgap_mj.env.scenarios.base import Arena, NoRules, Scenario


def _find_scenarios() -> dict[str, type[Scenario]]:
    """Every named `Scenario` subclass defined in a module of this package, by name, in name order."""
    found: dict[str, type[Scenario]] = {}
    for module in pkgutil.iter_modules(__path__):
        if module.name == "base":
            continue
        namespace = vars(importlib.import_module(f"{__name__}.{module.name}"))
        for obj in namespace.values():
            if isinstance(obj, type) and issubclass(obj, Scenario) and obj.__module__ == f"{__name__}.{module.name}" \
                    and obj.name:
                if obj.name in found:
                    raise RuntimeError(f"two scenarios are called {obj.name!r}: {found[obj.name]} and {obj}")
                found[obj.name] = obj
    return dict(sorted(found.items()))


SCENARIOS: dict[str, type[Scenario]] = _find_scenarios()
"""Every scenario by its `TaskSpec.scenario` name."""


def scenario_class(name: str) -> type[Scenario]:
    """The scenario called `name`.

    Raises:
        ValueError: an unknown name (lists the scenarios).
    """
    if name not in SCENARIOS:
        raise ValueError(f"scenario={name!r} is not valid; choose one of: {', '.join(SCENARIOS)}")
    return SCENARIOS[name]


def make_scenario(env: Arena) -> Scenario:
    """The scenario object of `env.task.scenario`."""
    return scenario_class(env.task.scenario)(env)


__all__ = ["Arena", "NoRules", "SCENARIOS", "Scenario", "make_scenario", "scenario_class"]
