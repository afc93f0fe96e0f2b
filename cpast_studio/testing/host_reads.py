"""Find where code reads tensor values back to the host: on CUDA each such read waits for the
device to finish its queued work (torch.cuda.set_sync_debug_mode catches them there; this also
works on the CPU, so tests can hold a training step to it)."""

from __future__ import annotations

import traceback
from collections import Counter
from typing import Callable, Tuple

import torch
from torch.overrides import TorchFunctionMode
from torch.utils._python_dispatch import TorchDispatchMode

# ops whose result on the host depends on tensor values: .item() / int() / float() / bool() /
# `if tensor`, and ops whose output size does (the host must know it to allocate)
READING_OPS = frozenset({
    "_local_scalar_dense", "nonzero", "masked_select", "unique_consecutive", "_unique2", "unique_dim", "repeat_interleave",
})


def _indexes_with_a_mask(name: str, args) -> bool:  # tensor[bool_mask] finds the mask's True entries first
    if name not in ("index", "index_put", "index_put_") or len(args) < 2:
        return False
    return any(isinstance(index, torch.Tensor) and index.dtype == torch.bool for index in args[1] or ())


# copies to the host that never reach the dispatcher as a reading op (on a CPU run they copy
# nothing); `.to("cpu")` is left out: on a CPU run it cannot be told from moving a batch to the device
COPYING_METHODS = frozenset({"tolist", "numpy", "cpu"})


class HostReads:
    """Counts host reads of tensor values in its `with` block, by the line of our code that made
    them.

        with HostReads() as reads:
            step()
        assert not reads.places, reads.places
    """

    def __init__(self, package_root: str = "cpast") -> None:
        self.package_root = package_root
        self.places: Counter[Tuple[str, str]] = Counter()  # (op, "file:line") -> count
        self._modes = (_ReadingOps(self.count), _CopyingMethods(self.count))

    def __enter__(self) -> "HostReads":
        for mode in self._modes:
            mode.__enter__()
        return self

    def __exit__(self, *exc_info) -> None:
        for mode in reversed(self._modes):
            mode.__exit__(*exc_info)

    def count(self, name: str) -> None:
        self.places[(name, self._caller(traceback.extract_stack()[:-1]))] += 1

    def _caller(self, stack) -> str:
        ours = [frame for frame in stack if self.package_root in frame.filename and frame.filename != __file__]
        return f"{ours[-1].filename}:{ours[-1].lineno}" if ours else "?"


class _ReadingOps(TorchDispatchMode):
    def __init__(self, count: Callable[[str], None]) -> None:
        super().__init__()
        self.count = count

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        name = func.overloadpacket.__name__
        if name in READING_OPS or _indexes_with_a_mask(name, args):
            self.count(name)
        return func(*args, **(kwargs or {}))


class _CopyingMethods(TorchFunctionMode):
    def __init__(self, count: Callable[[str], None]) -> None:
        super().__init__()
        self.count = count

    def __torch_function__(self, func, types, args=(), kwargs=None):
        name = getattr(func, "__name__", "")
        if name in COPYING_METHODS:
            self.count(name)
        return func(*args, **(kwargs or {}))
