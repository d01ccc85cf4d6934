"""The MAPPO full check's run (``tests/test_mappo_learning.py``'s ``FULL_CONFIG``, or its ``CONFIG`` without the
move-std bound) at another budget, for docs/reproducibility.md:

    python docs/mappo_check_curve.py SEED [--steps 96000] [--ray] [--no-cap] [--run-dir DIR]

Prints the kernel setting, the deterministic evaluation curve (env steps, win rate) and the final win rate the
check asserts on; the run directory keeps metrics.csv and checkpoints/last.pt (for docs/action_split.py).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_mappo_learning import CONFIG, FULL_CONFIG, learning_curve  # noqa: E402

from hgap_mj.algos.experiment import train  # noqa: E402
from hgap_mj.algos.mappo import MAPPO  # noqa: E402
from hgap_mj.kernels import kernel_settings  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(prog="python docs/mappo_check_curve.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("seed", type=int)
    parser.add_argument("--steps", type=int, default=96_000, help="total env steps (the check's budget: 57600)")
    parser.add_argument("--ray", action="store_true", help="two Ray workers, as the Ray check")
    parser.add_argument("--no-cap", action="store_true", help="without the move-std bound (the runs before it)")
    parser.add_argument("--run-dir", help="where the run goes (default: a new temporary folder)")
    args = parser.parse_args()
    extra = {"distributed": "ray", "num_workers": 2} if args.ray else {}
    run_dir = args.run_dir or tempfile.mkdtemp(prefix="mappo-check-")
    out = train(MAPPO, {**(CONFIG if args.no_cap else FULL_CONFIG), **extra, "seed": args.seed, "total_steps": args.steps, "run_dir": run_dir})
    curve, _ = learning_curve(Path(out["run_dir"]))
    print("kernels:", kernel_settings())
    print("env steps, deterministic win rate:", [(c[0], round(c[1], 2)) for c in curve])
    print(f"final win rate {out['eval']['win_rate']:.2f}; run directory {out['run_dir']}")


if __name__ == "__main__":
    main()
