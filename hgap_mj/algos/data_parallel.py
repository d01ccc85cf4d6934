"""Data-parallel gradients on the CPU: helper processes that each take a slice of every minibatch.

PyTorch's intra-op threads scale poorly on the small, many-op graphs of a recurrent entity-set policy (a second
thread gains far less than a second process; docs/training_defaults.md), and Python threads would share the GIL.
``GradientHelpers`` starts ``P - 1`` processes (``torch.multiprocessing``, spawned) that hold the same modules, with
their parameters in shared memory: for every minibatch the main process sends each helper the indices of its slice,
computes its own slice meanwhile, then adds the helpers' gradients to its own in a fixed order (so a seed still
fixes every bit) and steps the optimiser, which updates the parameters every process reads.

A loss that is a sum over samples divided by the whole minibatch's count (``loss_fn`` gets that count) gives
slices whose gradients add up to the whole minibatch's gradient.
"""

from __future__ import annotations

import contextlib
import signal
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

LossFn = Callable[..., tuple[Tensor, dict[str, Tensor]]]
"""``loss_fn(modules, minibatch, *args, denom) -> (loss, terms)``: a module-level function (the helpers import
it by name); ``terms`` are scalar statistics, summed over the slices like the loss."""


def _serve(conn: Any, modules: tuple[nn.Module, ...], grads: list[Tensor], loss_fn: LossFn, args: tuple,
           threads: int) -> None:
    """A helper's loop: ``("data", fields)`` replaces the fields minibatches are drawn from; ``("slice", index,
    denom)`` computes the loss of ``fields[index]``, writes its gradient into ``grads`` and answers the terms."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's to handle: it saves, then closes us
    torch.set_num_threads(threads)
    for m in modules:
        m.train()
    params = [p for m in modules for p in m.parameters()]
    fields: dict[str, Tensor] = {}
    while True:
        try:
            msg = conn.recv()
        except EOFError:  # the main process is gone
            return
        if msg[0] == "close":
            return
        if msg[0] == "data":
            fields = msg[1]
            continue
        try:
            index = torch.as_tensor(msg[1])
            loss, terms = loss_fn(modules, {k: v[index] for k, v in fields.items()}, *args, msg[2])
            for p in params:
                p.grad = None
            loss.backward()
            for g, p in zip(grads, params, strict=True):
                g.copy_(p.grad) if p.grad is not None else g.zero_()
            conn.send(("ok", float(loss.detach()), {k: float(v.detach()) for k, v in terms.items()}))
        except Exception:  # noqa: BLE001 - the main process re-raises it with the helper's traceback
            conn.send(("error", traceback.format_exc()))


class GradientHelpers:
    """``num_helpers`` processes computing the gradient of ``loss_fn`` with respect to the parameters of
    ``modules`` on slices of each minibatch, with ``threads`` torch threads each.

    Call ``set_data`` once per update with the fields minibatches index, then per minibatch ``start(k, index,
    denom)`` for helpers ``0..k``, compute the main process's own slice, and ``add_gradients(k + 1)``.
    """

    def __init__(self, modules: tuple[nn.Module, ...], loss_fn: LossFn, args: tuple, num_helpers: int,
                 threads: int) -> None:
        ctx = torch.multiprocessing.get_context("spawn")  # a forked child would inherit torch's OpenMP pool
        for m in modules:
            m.share_memory()
        self.params = [p for m in modules for p in m.parameters()]
        self.grads = [[torch.zeros_like(p).share_memory_() for p in self.params] for _ in range(num_helpers)]
        self.shared: dict[str, Tensor] = {}
        self.conns, self.procs = [], []
        for grads in self.grads:
            mine, theirs = ctx.Pipe()
            proc = ctx.Process(target=_serve, args=(theirs, modules, grads, loss_fn, args, threads), daemon=True)
            proc.start()
            theirs.close()
            self.conns.append(mine)
            self.procs.append(proc)

    def __len__(self) -> int:
        return len(self.procs)

    def set_data(self, fields: dict[str, Tensor]) -> None:
        """The fields the next minibatches index: copied into shared tensors the helpers already hold when the
        layout is unchanged (every update of a run), else moved into new ones and sent."""
        same = self.shared.keys() == fields.keys() and all(
            (v.shape, v.dtype) == (self.shared[k].shape, self.shared[k].dtype) for k, v in fields.items())
        if same:
            for k, v in fields.items():
                self.shared[k].copy_(v)
            return
        self.shared = {k: v.clone().share_memory_() for k, v in fields.items()}
        for conn in self.conns:
            conn.send(("data", self.shared))

    def start(self, k: int, index: np.ndarray, denom: Tensor) -> None:
        """Helper ``k`` starts on the minibatch slice ``fields[index]``.

        Raises:
            RuntimeError: The helper has died.
        """
        try:
            self.conns[k].send(("slice", index, denom))
        except (BrokenPipeError, ConnectionResetError):
            raise self._died(k) from None

    def _died(self, k: int) -> RuntimeError:
        self.procs[k].join(timeout=1)
        return RuntimeError(f"data-parallel helper {k} died (exit code {self.procs[k].exitcode}). A helper imports "
                            "the script that started training: if its traceback above says the process was started "
                            "before bootstrapping finished, guard the script's top level with "
                            "`if __name__ == \"__main__\":`; or run with learn_processes=1 to learn in this "
                            "process only")

    def add_gradients(self, started: int | None = None) -> list[tuple[float, dict[str, float]]]:
        """Waits for the helpers started on this minibatch (the first ``started``, default all) and adds their
        gradients to the modules' (helper 0 first); returns each one's loss and terms.

        Raises:
            RuntimeError: A helper failed (with its traceback) or died.
        """
        out = []
        for k, conn in enumerate(self.conns[:started]):
            try:
                msg = conn.recv()
            except (EOFError, ConnectionResetError):
                raise self._died(k) from None
            if msg[0] == "error":
                raise RuntimeError(f"data-parallel helper {k} failed:\n{msg[1]}")
            for p, g in zip(self.params, self.grads[k], strict=True):
                if p.grad is None:
                    p.grad = g.clone()
                else:
                    p.grad += g
            out.append((msg[1], msg[2]))
        return out

    def close(self) -> None:
        """Stops the helpers (idempotent)."""
        for conn, proc in zip(self.conns, self.procs, strict=True):
            with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                conn.send(("close",))
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
            conn.close()
        self.conns, self.procs = [], []
