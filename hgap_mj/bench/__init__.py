"""Benchmarks, one room: ``python -m hgap_mj.bench`` (env, physics and training throughput against raw MuJoCo
stepping; `cli`), ``python -m hgap_mj.bench.nets`` (the agent networks' forward and backward passes) and
``python -m hgap_mj.bench.recording`` (what a recording costs). Nothing here is imported by the library.
"""

from hgap_mj.bench.cli import main

__all__ = ["main"]
