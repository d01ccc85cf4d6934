"""Smoke test of ``python -m hgap_mj.nets.bench_nets`` at toy sizes."""

from __future__ import annotations

import json

from nets_helpers import (
    AGENT_NAMES,
)

from hgap_mj.nets import bench_nets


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
