"""Shared test settings and fixtures."""

import importlib.util

import pytest
import torch

import hgap_mj  # noqa: F401  pins the CPU kernels before any test runs a torch op (hgap_mj/kernels.py)

HAS_WARP = importlib.util.find_spec("mujoco_warp") is not None
needs_warp = pytest.mark.skipif(not HAS_WARP, reason="MuJoCo Warp is not installed: pip install -e '.[warp]'")


def _warp_device() -> str:
    """Where the warp backend's tests run: the GPU when there is one, else Warp's CPU device."""
    if not HAS_WARP:
        return "cpu"
    import warp

    return "cuda" if warp.is_cuda_available() else "cpu"


WARP_DEVICE = _warp_device()


@pytest.fixture(params=["batch", pytest.param("warp", marks=needs_warp)])
def backend(request) -> dict[str, str]:
    """Each physics backend in turn, as ``task.sim`` (backend and device): the env and world contract holds on
    both. Warp runs on the GPU when there is one, else on its CPU device, so the suite needs no GPU."""
    return {"backend": request.param, "device": WARP_DEVICE if request.param == "warp" else "cpu"}


@pytest.fixture(autouse=True, scope="module")
def single_torch_thread():
    """Runs every test module on one torch thread.

    The test tensors are tiny, so intra-op threads gain nothing, while on a shared 2-core machine
    a descheduled OpenMP thread stalls its partner: the suite ran 10x slower on two threads.
    """
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
