"""One set of CPU kernels on every x86 host, so that a seed fixes a run's result on any machine.

torch, MKL and oneDNN each pick their kernels by the CPU they find: AVX-512 on one host, AVX2 on another. The
kernels round differently in the last bits, and a seeded training run that crosses a jump in its learning curve
can end at 95% wins on one host and 81% on another. Pinning each library to its baseline kernels makes the same
seed give the same bits everywhere, at some cost in speed (docs/reproducibility.md has the figures):

    ATEN_CPU_CAPABILITY=default   torch's own kernels: the generic build, no AVX2 / AVX-512 variants
    MKL_CBWR=COMPATIBLE           MKL's conditional numerical reproducibility: one code path on Intel and AMD
    ONEDNN_MAX_CPU_ISA=SSE41      oneDNN's kernels capped at SSE4.1

Each is read when its library first runs a kernel, so ``pin_cpu_kernels`` must run before the first torch op:
``import hgap_mj`` does it. A variable already set in the environment is left as it is, and
``HGAP_CPU_KERNELS=native`` leaves all three to the libraries (fastest, but the bits then depend on the host).
The same bits also need the same thread counts (``torch_threads``, ``env_threads``): a reduction split over
more threads adds in another order.
"""

from __future__ import annotations

import os

PINNED = {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "COMPATIBLE", "ONEDNN_MAX_CPU_ISA": "SSE41"}
"""The environment variables that pin each library's kernels, and the baseline value of each."""
SWITCH = "HGAP_CPU_KERNELS"
"""``pinned`` (the default) or ``native``."""


def pin_cpu_kernels() -> None:
    """Sets each of ``PINNED`` that is not set yet, unless ``HGAP_CPU_KERNELS=native``.

    Raises:
        ValueError: ``HGAP_CPU_KERNELS`` is neither ``pinned`` nor ``native``.
    """
    mode = os.environ.get(SWITCH, "pinned")
    if mode not in ("pinned", "native"):
        raise ValueError(f"{SWITCH}={mode!r}: use 'pinned' (one set of kernels on every host, the default) or "
                         "'native' (each library's fastest kernels for this CPU; results then differ by host)")
    if mode == "pinned":
        for name, value in PINNED.items():
            os.environ.setdefault(name, value)


def kernel_settings() -> dict[str, str]:
    """What this process runs: the switch, each variable (``native`` where unset) and torch's kernel level."""
    import torch

    settings = {SWITCH: os.environ.get(SWITCH, "pinned")}
    settings.update({name: os.environ.get(name, "native") for name in PINNED})
    settings["torch_cpu_capability"] = torch.backends.cpu.get_cpu_capability()
    return settings
