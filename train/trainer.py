"""What every ``python -m train.<algo>`` shares: resuming from the command line, recording, errors, exit codes.

A trainer is one small file: its ``@hydra.main`` on ``train/conf/<algo>.yaml`` (the algorithm's schema plus
``trainer.yaml``: the task/model/critic groups and Hydra's settings) calling ``run_trainer(<Algorithm>, cfg)``.
So every trainer takes the same groups and overrides (run_dir, eval.*, record.*, checkpoint_every,
init_from, resume), and its own hyperparameters.
"""

from __future__ import annotations

import sys
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from hgap_mj.algos.config import Algorithm

from hgap_mj.algos.experiment import DivergedError, train

from hgap_mj.algos.runs import find_run_to_resume
from train.config import GROUPS
from viz.hooks import EvalRecorder


def resume_config(cfg: DictConfig, algorithm: type[Algorithm]) -> DictConfig:
    """The config of the run to resume: its saved config.yaml plus this command line's explicit overrides.

    Raises:
        ValueError: A group (task/model/critic) choice that differs from the run's, or a ``+``/``~`` override.
    """
    run_dir = (Path(cfg.run_dir) if cfg.run_dir
               else find_run_to_resume(cfg.task.name, algorithm.name, cfg.model.name, cfg.seed))
    saved_path = run_dir / "config.yaml"
    if not saved_path.is_file():
        raise ValueError(f"resume=true: {str(saved_path)!r} does not exist; run_dir must be a run directory")
    saved = OmegaConf.load(saved_path)
    from hydra.core.override_parser.overrides_parser import OverridesParser

    for o in OverridesParser.create().parse_overrides(list(HydraConfig.get().overrides.task)):
        key = o.key_or_group
        if key in ("resume", "run_dir") or key.startswith("hydra"):
            continue
        if o.is_add() or o.is_delete() or o.is_force_add():
            raise ValueError(f"resume=true does not take '+'/'~' overrides ({o.input_line})")
        if key in GROUPS:
            if o.value() != saved[key]["name"]:
                raise ValueError(f"resume=true continues {run_dir} with {key}={saved[key]['name']}; drop {key}={o.value()}")
            continue
        OmegaConf.update(saved, key, o.value(), merge=False)
    saved.resume = True
    saved.run_dir = str(run_dir)
    return saved


def run_trainer(algorithm: type[Algorithm], cfg: DictConfig) -> float | None:
    """Trains ``algorithm`` on the composed ``cfg``; returns the final evaluation win rate (for sweepers).

    A bad config, task override or checkpoint, and a divergence, end the process with one ``error:`` line
    (exit 2, no traceback); Ctrl-C with exit 130, after the trainer saved last.pt.
    """
    try:
        if cfg.resume:
            cfg = resume_config(cfg, algorithm)
        recorder = EvalRecorder.from_config(cfg.record) if cfg.record.every else None
        result = train(algorithm, cfg, eval_observer=recorder.evaluation if recorder else None)
    except (ValueError, DivergedError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        sys.exit(130)
    return result["eval"]["win_rate"] if result["eval"] else None
