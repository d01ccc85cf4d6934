"""Smoke test of ``python -m hgap_mj.bench.nets`` at toy sizes."""

from __future__ import annotations

import copy
import json

import pytest
import torch
from nets_helpers import (
    AGENT_NAMES,
)

from hgap_mj.bench import nets as bench_nets
from hgap_mj.nets import build_agent


def test_bench_prints_a_table_and_writes_json(tmp_path, capsys) -> None:
    path = tmp_path / "bench.json"
    argv = ["--batch", "4", "--entities", "3", "5", "--reps", "1", "--rounds", "1", "--threads", "1"]
    bench_nets.main([*argv, "--json", str(path)])
    table = capsys.readouterr().out
    assert "| net | M | params |" in table
    rows = json.loads(path.read_text())["rows"]
    assert {r["net"] for r in rows} >= {*AGENT_NAMES, "critic:hgap", "critic:mlp"}
    assert {r["entities"] for r in rows} == {3, 5}
    assert all(r["forward_ms"] > 0 and r["forward_backward_ms"] > 0 for r in rows)
    hgap = {r["entities"]: r["params"] for r in rows if r["net"] == "hgap"}
    assert hgap[3] == hgap[5]


def test_nets_picks_rows_and_an_unknown_label_is_refused(capsys) -> None:
    rows = bench_nets.run(4, [3], 0.7, reps=1, rounds=1, nets=["hgap", "hgap autograd-product"])
    assert [r.net for r in rows] == ["hgap", "hgap autograd-product"]
    assert rows[0].params == rows[1].params
    assert "| — |" in bench_nets.format_table(rows)  # no gru row to compare with
    with pytest.raises(SystemExit):
        bench_nets.main(["--nets", "hgpa", "--batch", "4", "--entities", "3"])
    assert "--nets hgpa: no such net" in capsys.readouterr().err


def test_the_autograd_product_variant_is_the_same_function_with_the_same_gradients() -> None:
    """The A/B row differs from HGAP only in how H_tran's product is differentiated."""
    torch.manual_seed(0)
    mine = build_agent("hgap", bench_nets.synthetic_space(6), feature_names=bench_nets.FEATURE_NAMES).double()
    plain = bench_nets.autograd_product(copy.deepcopy(mine))
    assert any(type(m) is bench_nets.AutogradProductHyperLinear for m in plain.modules())
    own, entities, mask = (x.double() if x.is_floating_point() else x for x in bench_nets.synthetic_inputs(8, 6, 0.6))
    results = []
    for net in (mine, plain):
        out = net(own, entities, mask, net.initial_state(8).double())
        loss = out.move_mean.square().sum() + out.engage_logits.sum() + out.hidden.sum()
        grads = torch.autograd.grad(loss, list(net.parameters()), materialize_grads=True)
        results.append((out.move_mean.detach(), *grads))
    for a, b in zip(*results, strict=True):
        torch.testing.assert_close(a, b)
