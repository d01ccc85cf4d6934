"""Where a run's code came from: the git commit of the checkout that holds `hgap_mj`, whether its tracked files
had changes, and the versions of the libraries that decide a run's numbers. Every run records them in its config
(`commit`, `dirty`, `versions`), so that a table can say which code made each of its cells."""

from __future__ import annotations

import platform
import subprocess
from pathlib import Path
from typing import Any

KEYS = ("commit", "dirty", "versions")
"""The keys `provenance` adds to a run's config: records, not settings (a saved config read back drops them)."""
CHECKOUT = Path(__file__).resolve().parents[1]
"""The folder above the package: a git checkout for an editable install, site-packages for a wheel."""


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(CHECKOUT), *args], capture_output=True, text=True, timeout=30,
                              check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip()


def source_state() -> tuple[str | None, bool | None]:
    """The checkout's commit and whether its tracked files differ from it; (None, None) outside a git checkout (an
    installed wheel), where the package's version stands for the code."""
    if not (CHECKOUT / ".git").exists():
        return None, None
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no")
    return commit or None, None if status is None else bool(status)


def versions() -> dict[str, str | None]:
    """The versions of Python and of the libraries whose kernels make a run's numbers."""
    from importlib.metadata import PackageNotFoundError, version

    import mujoco
    import numpy
    import torch

    try:
        own = version("hgap-mj")
    except PackageNotFoundError:  # run from a checkout that was never installed
        own = None
    return {"hgap_mj": own, "python": platform.python_version(), "torch": str(torch.__version__),  # a str subclass
            "mujoco": str(mujoco.__version__), "numpy": str(numpy.__version__)}


def provenance() -> dict[str, Any]:
    """``{"commit", "dirty", "versions"}`` of this process's code, for a run's config."""
    commit, dirty = source_state()
    return {"commit": commit, "dirty": dirty, "versions": versions()}
