"""HostReads sees each kind of read that makes a CUDA step wait, and nothing else."""

import pytest
import torch

from cpast_studio.testing.host_reads import HostReads

x = torch.arange(6.0)


@pytest.mark.parametrize("read, op", [
    (lambda: x.sum().item(), "_local_scalar_dense"),
    (lambda: float(x[0]), "_local_scalar_dense"),
    (lambda: bool(x.max() > 2), "_local_scalar_dense"),
    (lambda: x[x > 2], "index"),
    (lambda: torch.nonzero(x), "nonzero"),
    (lambda: x.tolist(), "tolist"),
    (lambda: x.numpy(), "numpy"),
    (lambda: x.cpu(), "cpu"),
])
def test_each_kind_of_read_is_counted_at_its_line(read, op):
    with HostReads(package_root="tests") as reads:
        read()
    assert list(reads.places.elements()) == [(op, f"{__file__}:{read.__code__.co_firstlineno}")]


def test_queued_work_is_no_read():
    with HostReads() as reads:
        y = (x * 2 + 1).exp().sum()
        torch.where(torch.isfinite(y), y, torch.zeros_like(y))
        x[torch.tensor([1])]  # an index tensor, not a mask
    assert not reads.places
