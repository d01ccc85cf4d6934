"""Every refusal of ``check_compatible`` and ``check_model_config``, one difference at a time.

A looser check (comparing sets instead of sequences, skipping the entity features, ignoring M for gru) would
run a policy on columns it was not trained on, silently; each test changes one thing and names the refusal.
"""

from __future__ import annotations

import pytest

from hgap_mj.algos.checkpoint import ENTITY_SET_MODELS, CheckpointError, check_compatible, check_model_config
from hgap_mj.env.sensing import ENTITY_FEATURES, OWN_FEATURES

OWN, ENTITIES = list(OWN_FEATURES), list(ENTITY_FEATURES)


def _ckpt(model: str = "hgap", own: list[str] = OWN, entities: list[str] = ENTITIES, m: int = 10) -> dict:
    return {"model": {"name": model, "config": {"embed_dim": 32, "hidden_dim": 32, "init_log_std": -0.5}},
            "feature_names": {"own": own, "entities": entities}, "obs_dims": {"num_entities": m},
            "task": {"name": "arena_5v5"}}


def _check(ckpt: dict, own: list[str] = OWN, entities: list[str] = ENTITIES, m: int = 10,
           model: str | None = None) -> None:
    check_compatible(ckpt, "run/last.pt", {"own": own, "entities": entities}, m, "target_task", model)


def test_the_same_layout_and_model_is_accepted() -> None:
    _check(_ckpt())
    _check(_ckpt(), model="hgap")


def test_another_model_is_refused_with_the_checkpoints_own() -> None:
    with pytest.raises(CheckpointError, match="holds a 'hgap' policy but model=gru.*pass model=hgap"):
        _check(_ckpt(), model="gru")


@pytest.mark.parametrize("key", ["own", "entities"])
def test_the_same_features_in_another_order_are_refused(key: str) -> None:
    names = OWN if key == "own" else ENTITIES
    swapped = [names[1], names[0], *names[2:]]
    with pytest.raises(CheckpointError, match=f"its '{key}' features differ .*same names in another order"):
        _check(_ckpt(), **{key: swapped})


@pytest.mark.parametrize("key", ["own", "entities"])
def test_another_kind_of_feature_is_refused_naming_both_sides(key: str) -> None:
    names = OWN if key == "own" else ENTITIES
    renamed = [*names[:-1], "something_else"]
    with pytest.raises(CheckpointError, match=f"its '{key}' features differ .*only in checkpoint: \\['{names[-1]}'\\], "
                                              "only in task: \\['something_else'\\]"):
        _check(_ckpt(), **{key: renamed})


def test_an_extra_feature_column_is_refused_with_both_counts() -> None:
    with pytest.raises(CheckpointError, match=f"\\({len(OWN) + 1} columns vs {len(OWN)} in the checkpoint.*"
                                              "trained on 'arena_5v5'"):
        _check(_ckpt(), own=[*OWN, "lidar_0"])


def test_gru_is_refused_on_another_entity_count_and_entity_set_nets_are_not() -> None:
    with pytest.raises(CheckpointError, match="'gru' policy built for M=10 .* has M=9"):
        _check(_ckpt(model="gru", m=10), m=9)
    _check(_ckpt(model="gru", m=10), m=10)
    for model in ENTITY_SET_MODELS:
        _check(_ckpt(model=model, m=10), m=17)


def test_a_different_architecture_is_refused_with_every_key_to_pass_and_init_keys_may_differ() -> None:
    ckpt = _ckpt()
    check_model_config(ckpt, "run/last.pt", {"embed_dim": 32, "hidden_dim": 32, "init_log_std": 0.0})
    with pytest.raises(CheckpointError, match="embed_dim=32 \\(this run: 16\\), hidden_dim=32 \\(this run: 64\\); "
                                              "pass model.embed_dim=32 model.hidden_dim=32"):
        check_model_config(ckpt, "run/last.pt", {"embed_dim": 16, "hidden_dim": 64})
