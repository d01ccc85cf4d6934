"""What every scenario module shares: it is found by name, and it uses the env only through `Arena`."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest

from hgap_mj.env.scenarios import SCENARIOS, base
from hgap_mj.env import VecEnv, load_task

SCENARIO_DIR = Path(base.__file__).parent
MODULES = sorted(p for p in SCENARIO_DIR.glob("*.py") if p.name != "__init__.py")


def arena_members() -> set[str]:
    """The names the `Arena` protocol declares: annotations, properties and methods."""
    return set(base.Arena.__annotations__) | {name for name, _ in inspect.getmembers(base.Arena)
                                              if not name.startswith("_")}


def env_attributes(tree: ast.AST) -> dict[str, int]:
    """Attribute names read or written on the env in a module (`env.x`, `self.env.x`), with a line of each."""
    used: dict[str, int] = {}
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute):
            continue
        owner = node.value
        if (isinstance(owner, ast.Name) and owner.id == "env") or (
                isinstance(owner, ast.Attribute) and owner.attr == "env" and isinstance(owner.value, ast.Name)
                and owner.value.id == "self"):
            used.setdefault(node.attr, node.lineno)
    return used


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.stem)
def test_a_scenario_uses_the_env_only_through_the_arena_interface(path: Path) -> None:
    """No private env field and nothing `Arena` does not declare (a scenario that needs more widens `Arena`)."""
    used = env_attributes(ast.parse(path.read_text()))
    outside = {name: line for name, line in used.items() if name not in arena_members()}
    assert not outside, f"{path.name} uses env attributes outside Arena: {outside}"


@pytest.mark.parametrize("task", ["arena_3v3", "spread_3", "hill_3v3"])
def test_the_env_provides_every_arena_member(task: str) -> None:
    env = VecEnv(load_task(task), 2, 1, seed=0)
    env.reset(0)
    missing = {name for name in arena_members() if not hasattr(env, name)}
    assert not missing, f"VecEnv lacks Arena members {missing}"


def test_the_scenarios_are_found_by_name() -> None:
    assert {"battle", "hill", "spread"} <= set(SCENARIOS)
    for name, cls in SCENARIOS.items():
        assert cls.name == name and cls.__module__.startswith("hgap_mj.env.scenarios.")
