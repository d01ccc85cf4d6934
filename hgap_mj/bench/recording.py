"""Recording cost and size: ``python -m hgap_mj.bench.recording [task=arena_5v5] [episodes=50] [num_envs=50] [repeats=3]``.

Measures, on one machine in one run:

* capture: the `EpisodeRecorder`'s cost per env step (as `evaluate_policy`'s ``observer``), as the
  difference of an evaluation with and without it, and per recorded step;
* write: `write_recording`'s fixed cost per file and marginal cost per recorded step;
* size: bytes per recorded step, with attention (hgap) and without (scripted);
* the whole hook (capture + write) as a fraction of one evaluation.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def _cut(ep, n):
    f = {}
    for field in dataclasses.fields(ep):
        v = getattr(ep, field.name)
        f[field.name] = v[:n] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == ep.poses.shape[0] else v
    return type(ep)(**f)


def main(argv: list[str] | None = None) -> int:
    import hgap_mj
    from hgap_mj.algos.evaluation import evaluate_policy
    from viz.episode import EpisodeRecorder
    from viz.policies import Policy, untrained
    from viz.record import record_episodes
    from viz.scene import SceneInfo
    from viz.writer import write_recording

    items = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help") for a in items):
        print(__doc__)
        return 0
    bad = [a for a in items if "=" not in a]
    if bad:
        raise SystemExit(f"python -m hgap_mj.bench.recording takes key=value arguments, got {bad}; see --help")
    args = dict(a.split("=", 1) for a in items)
    task = args.get("task", "arena_5v5")
    episodes, num_envs, repeats = int(args.get("episodes", 50)), int(args.get("num_envs", 50)), int(args.get("repeats", 3))
    torch.set_num_threads(int(args.get("threads", 1)))
    out: dict[str, float | str] = {"task": task}
    tmp = Path(tempfile.mkdtemp(prefix="viz-bench-"))

    # ---- an evaluation with and without the recorder (interleaved, best of `repeats`)
    env = hgap_mj.make_vec_env(task, num_envs, nthread=int(args.get("env_threads", 0)))
    actor = untrained("hgap", env, seed=0).actor
    evaluate_policy(actor, env, episodes=min(episodes, num_envs), seed=0)  # warm up
    plain, watched, rec_steps = [], [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        evaluate_policy(actor, env, episodes=episodes, seed=1)
        plain.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        rec = EpisodeRecorder(env, episodes=1, actor=actor)
        evaluate_policy(actor, env, episodes=episodes, seed=1, observer=rec)
        rec.close()
        watched.append(time.perf_counter() - t0)
        eps = rec.episodes
        rec_steps = sum(e.length for e in eps)
    scene = SceneInfo.from_env(env)
    t_plain, t_watched = min(plain), min(watched)
    out["eval_s"] = t_plain
    out["eval_with_capture_s"] = t_watched
    out["capture_us_per_recorded_step"] = 1e6 * max(t_watched - t_plain, 0.0) / max(rec_steps, 1)

    # ---- write: fixed + marginal, size per step (hgap, with attention)
    write_recording(tmp / "warm.rrd", scene, eps)
    one = [_cut(eps[0], 2)]
    fixed, full = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        write_recording(tmp / "one.rrd", scene, one)
        fixed.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        write_recording(tmp / "full.rrd", scene, eps)
        full.append(time.perf_counter() - t0)
    out["recorded_steps"] = rec_steps
    out["write_fixed_ms"] = 1e3 * min(fixed)
    out["write_us_per_step"] = 1e6 * (min(full) - min(fixed)) / max(rec_steps - 1, 1)
    out["write_total_s"] = min(full)
    size_one = (tmp / "one.rrd").stat().st_size
    out["bytes_per_step_hgap"] = ((tmp / "full.rrd").stat().st_size - size_one) / max(rec_steps - 1, 1)
    out["bytes_fixed"] = size_one
    out["hook_fraction_of_eval"] = (max(t_watched - t_plain, 0.0) + min(full)) / t_plain

    # ---- size per step without attention (scripted learners)
    env1 = hgap_mj.make_vec_env(task, 1, nthread=1, seed=0)
    eps1 = record_episodes(env1, Policy(name="scripted", controller="scripted"), 1, seed=0)
    write_recording(tmp / "scripted.rrd", SceneInfo.from_env(env1), eps1)
    write_recording(tmp / "scripted1.rrd", SceneInfo.from_env(env1), [_cut(eps1[0], 2)])
    n1 = eps1[0].length
    out["bytes_per_step_scripted"] = ((tmp / "scripted.rrd").stat().st_size - (tmp / "scripted1.rrd").stat().st_size) / max(n1 - 1, 1)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
