"""What the trainers call: record an evaluation episode every K evaluations, stream training scalars.

Recording an evaluation episode observes the evaluation that runs anyway: `EvalRecorder.evaluation` yields
an `EpisodeRecorder`, which `evaluate_policy` calls after its reset and every step (its ``observer``); nothing
is patched and no extra episode is simulated. Off, it costs one integer comparison per evaluation; on, a few
microseconds per env step to copy arena 0's state, plus writing the `.rrd` once at the end
(``python -m hgap_mj.bench.recording`` measures both).

    recorder = EvalRecorder.from_config(cfg.record)                    # once (train/trainer.py)
    ...
    with recorder.evaluation(actor, eval_env, env_steps, critic=critic, value_norm=value_norm,
                             run_dir=run_dir) as observer:
        res = evaluate_policy(actor, eval_env, episodes, seed, observer=observer)
    # -> run_dir/recordings/eval_<env_steps>.rrd on every `every`-th evaluation

    stream = ScalarStream(run_dir)                                     # optional, once
    stream.log(metrics)                                                # each iteration's row (e.g. from
    stream.close()                                                     #   train()'s callback) -> run_dir/metrics.rrd

`EvalRecorder.evaluation` has the signature of the trainer's evaluation observer
(``train(MAPPO, config, eval_observer=recorder.evaluation)``), so `hgap_mj.algos` never imports viz.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
import uuid
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from hgap_mj.atomic import atomic_path
from viz.episode import EpisodeRecorder


def should_record(eval_index: int, every: int) -> bool:
    """Whether evaluation number ``eval_index`` (0, 1, 2, ...) is recorded when recording ``every`` evaluations."""
    return every > 0 and eval_index % every == 0


class EvalRecorder:
    """Records an episode of every ``every``-th evaluation into ``run_dir/recordings/``.

    Args:
        run_dir: the run directory (or pass it to each `evaluation()`).
        every: record every this many evaluations (0: never; `evaluation()` then does nothing).
        episodes: episodes of arena 0 to record each time.
        trail_stride: see `write_recording`.
    """

    def __init__(self, run_dir: str | os.PathLike | None = None, every: int = 0, episodes: int = 1,
                 trail_stride: int = 5) -> None:
        if every < 0 or episodes < 1:
            raise ValueError(f"record.every must be >= 0 and record.episodes >= 1, got {every}, {episodes}")
        self.run_dir = None if run_dir is None else Path(run_dir)
        self.every, self.episodes, self.trail_stride = every, episodes, trail_stride
        self.evaluations = 0
        self.last_path: Path | None = None
        self.last_write_s = math.nan

    @classmethod
    def from_config(cls, cfg: Any, run_dir: str | os.PathLike | None = None) -> EvalRecorder:
        """From the trainers' ``record`` keys (`hgap_mj.algos.experiment.RecordConfig`, or its composed node)."""
        return cls(run_dir, cfg.every, cfg.episodes)

    @contextlib.contextmanager
    def evaluation(self, actor: Any, env: Any, env_steps: int, critic: Any = None, value_norm: Any = None,
                   run_dir: str | os.PathLike | None = None) -> Iterator[EpisodeRecorder | None]:
        """Wrap one evaluation: records it when it is the ``every``-th, then writes the file.

        Args:
            actor: the agent network the evaluation runs (its attention is recorded).
            env: the evaluation VecEnv (arena 0 is recorded, from the evaluation's reset).
            env_steps: training progress, for the file name and title.
            critic: the value critic (optional): its values of the recorded states are plotted.
            value_norm: the trainer's `ValueNorm` (optional), to plot values in return units.
            run_dir: the run directory (default: the one given at construction).

        Yields:
            The `EpisodeRecorder` to pass to `evaluate_policy` as its ``observer``, or None when this
            evaluation is not recorded.
        """
        index, self.evaluations = self.evaluations, self.evaluations + 1
        if not should_record(index, self.every):
            yield None
            return
        folder = Path(run_dir) if run_dir is not None else self.run_dir
        if folder is None:
            raise ValueError("EvalRecorder needs a run_dir (at construction or in evaluation())")
        denorm = value_norm.denormalize if value_norm is not None else None
        rec = EpisodeRecorder(env, arena=0, episodes=self.episodes, actor=actor, critic=critic, value_denorm=denorm)
        yield rec
        rec.close()  # an episode still under way is kept as a cut one
        if rec.episodes:
            self.last_path = self._write(folder / "recordings", env, rec, env_steps, index)

    def _write(self, folder: Path, env: Any, rec: EpisodeRecorder, env_steps: int, index: int) -> Path | None:
        from viz.scene import SceneInfo
        from viz.writer import write_recording

        t0 = time.perf_counter()
        path = folder / f"eval_{env_steps:012d}.rrd"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            write_recording(path, SceneInfo.from_env(env), rec.episodes, trail_stride=self.trail_stride,
                            title=f"{env.task.name} eval @ {env_steps:,} env steps",
                            description=f"Evaluation {index} at {env_steps:,} env steps: arena 0 of the evaluation env, "
                                        "deterministic policy as evaluated.")
        except Exception as err:  # noqa: BLE001 - a failed recording must not end a training run
            warnings.warn(f"could not write the evaluation recording {path}: {err}", stacklevel=3)
            return None
        finally:
            self.last_write_s = time.perf_counter() - t0
        return path


class ScalarStream:
    """Streams training scalars (each iteration's metrics row) to rerun, against ``env_steps``.

    To a file ``run_dir/metrics.rrd`` (written to a temporary file and renamed on `close()`, ``atomic.atomic_path``,
    so a crash leaves no truncated file under the final name), or live to a viewer at ``url``.

    Args:
        run_dir: the run directory (file mode).
        url: a viewer's gRPC address instead of a file, e.g. ``rerun+http://127.0.0.1:9876/proxy``.
        application_id: the rerun application id (recordings of one id share a layout).
    """

    def __init__(self, run_dir: str | os.PathLike | None = None, url: str | None = None,
                 application_id: str = "hgap_mj_train") -> None:
        import rerun as rr
        import rerun.blueprint as rrb

        if (run_dir is None) == (url is None):
            raise ValueError("ScalarStream needs exactly one of run_dir (file) and url (live viewer)")
        self.rec = rr.RecordingStream(application_id, recording_id=uuid.uuid4())
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        bp = rrb.Blueprint(rrb.Grid(*[rrb.TimeSeriesView(origin=f"/{g}", name=g) for g in
                                      ("train", "eval", "loss", "stats", "perf")]), collapse_panels=True)
        self.path = None
        self._file = contextlib.ExitStack()  # holds the atomic write of metrics.rrd until close()
        if url is not None:
            self.rec.connect_grpc(url, default_blueprint=bp)
        else:
            self.path = Path(run_dir) / "metrics.rrd"
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(self._file.enter_context(atomic_path(self.path)), default_blueprint=bp)

    def log(self, row: Mapping[str, Any]) -> None:
        """Logs every finite number of ``row`` (``group/name`` keys) at ``row["env_steps"]``."""
        import rerun as rr

        self.rec.set_time("env_steps", sequence=int(row["env_steps"]))
        for key, value in row.items():
            if key in ("iteration", "env_steps", "agent_steps") or isinstance(value, bool):
                continue
            if isinstance(value, (int, float)) and math.isfinite(value):
                self.rec.log(key if "/" in key else f"misc/{key}", rr.Scalars(float(value)))

    def close(self) -> None:
        """Finish the file (``metrics.rrd``) or disconnect from the viewer."""
        self.rec.flush()
        self.rec.disconnect()
        self._file.close()
