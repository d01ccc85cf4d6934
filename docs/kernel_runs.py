"""Hashes of two short seeded training runs, for docs/reproducibility.md: run it under each kernel setting.

    HGAP_CPU_KERNELS=native python docs/kernel_runs.py                              # each library's own choice
    HGAP_CPU_KERNELS=native ATEN_CPU_CAPABILITY=avx2 python docs/kernel_runs.py     # one variable at a time
    python docs/kernel_runs.py                                                      # pinned (the default)

Prints, per run, a hash of its metrics.csv without the wall-clock columns (equal hashes: bit-identical curves),
a hash of the final actor weights, and the wall time.
"""

from __future__ import annotations

import hashlib
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import torch  # noqa: E402
from test_maddpg import LEARNING_CONFIG  # noqa: E402
from test_mappo_learning import CONFIG  # noqa: E402

from hgap_mj.algos.experiment import train  # noqa: E402
from hgap_mj.algos.maddpg import MADDPG  # noqa: E402
from hgap_mj.algos.mappo import MAPPO  # noqa: E402
from hgap_mj.kernels import kernel_settings  # noqa: E402

RUNS = {
    "mappo": (MAPPO, {**CONFIG, "total_steps": 9_600, "eval": {"every": 9_600, "episodes": 10}}),
    "maddpg": (MADDPG, {**LEARNING_CONFIG, "total_steps": 3_200, "eval": {"every": 3_200, "episodes": 10, "num_envs": 10}}),
}
WALL_CLOCK = ("wall", "sps", "time", "perf/")


def curve_hash(metrics_csv: Path) -> str:
    header, *rows = [line.split(",") for line in metrics_csv.read_text().splitlines()]
    keep = [i for i, name in enumerate(header) if not any(s in name for s in WALL_CLOCK)]
    return hashlib.sha256("\n".join(",".join(row[i] for i in keep) for row in rows).encode()).hexdigest()[:12]


def main() -> None:
    result = {"kernels": kernel_settings()}
    for name, (algo, config) in RUNS.items():
        start = time.perf_counter()
        out = train(algo, {**config, "run_dir": tempfile.mkdtemp(prefix=f"kernels-{name}-")})
        run_dir = Path(out["run_dir"])
        actor = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)["actor"]
        weights = hashlib.sha256(b"".join(v.numpy().tobytes() for k, v in actor.items()  # not the std cap, a setting
                                          if not k.endswith("max_move_log_std"))).hexdigest()[:12]
        result[name] = {"curve": curve_hash(run_dir / "metrics.csv"), "actor": weights,
                        "wall_s": round(time.perf_counter() - start, 1)}
    print("RESULT", json.dumps(result))


if __name__ == "__main__":
    main()
