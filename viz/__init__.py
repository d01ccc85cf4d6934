"""Rerun recordings of hgap-mj episodes: 3D scene, sensing, engagements, attention graphs, plots.

* ``python -m viz.record key=value ...``: run a policy and write episodes to one ``.rrd``.
* ``python -m viz.play episode.rrd``: open a recording (web viewer when there is no display).
* `viz.hooks`: what the trainer calls to record evaluation episodes into its run directory.

Episodes are buffered as numpy arrays while the env runs (`EpisodeRecorder`) and written in bulk
with ``send_columns`` (`write_recording`), atomically (temporary file, then ``os.replace``).
Names are imported lazily, so importing `viz.hooks` does not load rerun until a file is written.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Episode": "viz.episode", "EpisodeRecorder": "viz.episode", "SceneInfo": "viz.scene",
    "RecordingError": "viz.writer", "write_recording": "viz.writer", "EvalRecorder": "viz.hooks",
    "ScalarStream": "viz.hooks", "Readback": "viz.readback",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'viz' has no attribute {name!r}")
