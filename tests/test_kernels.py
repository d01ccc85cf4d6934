"""``import hgap_mj`` pins torch's, MKL's and oneDNN's CPU kernels, unless told not to (hgap_mj/kernels.py).

Each case runs in a fresh interpreter: a library reads its variable once, at its first kernel.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from hgap_mj.kernels import PINNED, SWITCH

PROBE = ("import json, hgap_mj, torch; from hgap_mj.kernels import kernel_settings; torch.ones(2) + 1; "
         "print(json.dumps(kernel_settings()))")


def _settings(**env: str) -> dict[str, str]:
    clean = {k: v for k, v in os.environ.items() if k not in (*PINNED, SWITCH)}
    out = subprocess.run([sys.executable, "-c", PROBE], env={**clean, **env}, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_importing_hgap_mj_pins_every_library_to_its_baseline_kernels() -> None:
    settings = _settings()
    assert {k: settings[k] for k in PINNED} == PINNED
    assert settings["torch_cpu_capability"] == "DEFAULT"


def test_a_variable_already_set_is_kept_and_native_pins_nothing() -> None:
    kept = _settings(ATEN_CPU_CAPABILITY="avx2")
    assert kept["ATEN_CPU_CAPABILITY"] == "avx2" and kept["MKL_CBWR"] == "COMPATIBLE"
    native = _settings(**{SWITCH: "native"})
    clean = {k: v for k, v in os.environ.items() if k not in (*PINNED, SWITCH)}
    torch_alone = subprocess.run([sys.executable, "-c", "import torch; print(torch.backends.cpu.get_cpu_capability())"],
                                 env=clean, capture_output=True, text=True, check=True).stdout.strip()
    assert all(native[k] == "native" for k in PINNED) and native["torch_cpu_capability"] == torch_alone


def test_an_unknown_switch_value_is_refused_with_the_choices() -> None:
    clean = {k: v for k, v in os.environ.items() if k not in (*PINNED, SWITCH)}
    out = subprocess.run([sys.executable, "-c", "import hgap_mj"], env={**clean, SWITCH: "fast"},
                         capture_output=True, text=True)
    assert out.returncode != 0
    assert "HGAP_CPU_KERNELS='fast'" in out.stderr and "'pinned'" in out.stderr and "'native'" in out.stderr


@pytest.mark.skipif(os.environ.get(SWITCH) == "native", reason="the suite runs with native kernels")
def test_this_test_process_runs_the_pinned_kernels() -> None:
    import torch

    assert torch.backends.cpu.get_cpu_capability() == os.environ["ATEN_CPU_CAPABILITY"].upper()
