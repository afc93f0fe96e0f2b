"""The devices and processes of a run: the device of each process, and data-parallel training
over torch.distributed (start the processes, know the rank, average the gradients: NCCL on
GPUs, gloo on the CPU).

Gradients are averaged with one all-reduce over a flat buffer after the backward pass, the
reduction DDP performs, done explicitly because NeuS losses use the field outside the model's
forward (the geometry loss, the eikonal term), which DDP's per-parameter hooks do not expect.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import sys
import tempfile
from pathlib import Path
from typing import Callable, Iterable, Optional, Tuple

import torch
import torch.distributed as dist

from cpast_studio.utils.errors import CpastUserError
from cpast_studio.utils.stop_signals import STOP_SIGNALS, Terminated, exit_status, ignore_stop_signals, raise_on_sigterm

TORCHRUN_VARIABLES = ("RANK", "WORLD_SIZE", "LOCAL_RANK")
_control_group = None
"""A gloo group for the host-side agreements (stop or not, random states): no GPU work, no sync."""


def select_device(device_type: str, local_rank: int = 0) -> torch.device:
    """The device of this process; with several processes, GPU number `local_rank`."""
    if device_type == "auto":
        device_type = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device("cuda", local_rank) if device_type == "cuda" else torch.device(device_type)


def launched_by_torchrun() -> bool:
    return all(name in os.environ for name in TORCHRUN_VARIABLES)


def get_rank() -> int:
    return dist.get_rank() if dist.is_initialized() else 0


def get_world_size() -> int:
    return dist.get_world_size() if dist.is_initialized() else 1


def get_local_rank() -> int:
    return int(os.environ.get("LOCAL_RANK", get_rank()))


def launch(config, train_one: Callable) -> None:
    """Run `train_one(config)` in `config.machine.num_devices` processes: the ones torchrun
    started, or as many spawned here."""
    if launched_by_torchrun():
        _run_process(int(os.environ["LOCAL_RANK"]), int(os.environ["WORLD_SIZE"]), "env://", config, train_one)
        return
    import torch.multiprocessing as mp

    logging.getLogger("torch.multiprocessing.spawn").setLevel(logging.ERROR)  # "terminating process ..." after an error said here
    world_size = config.machine.num_devices
    init_method = f"tcp://127.0.0.1:{_free_port()}"
    with tempfile.TemporaryDirectory(prefix="cpast-errors-") as error_dir:
        context = mp.start_processes(_run_process, args=(world_size, init_method, config, train_one, error_dir),
                                     nprocs=world_size, join=False, start_method="spawn")
        _forward_stop_signals(context.processes)
        try:
            while not context.join():
                pass
        except mp.ProcessExitedException as error:
            # The first replica to exit gets the others terminated, perhaps before they print:
            # each one left its error in a file, and the command reports one of them.
            messages = [path.read_text(encoding="utf-8") for path in sorted(Path(error_dir).glob("rank-*.txt"))]
            if messages:
                raise CpastUserError(messages[0]) from None
            sys.exit(error.exit_code if error.exit_code and error.exit_code > 0 else 1)


def _forward_stop_signals(processes) -> None:
    """A stop signal to this process goes on to every replica (which saves and exits; this
    process then exits with their status)."""
    def forward(signum, frame) -> None:
        for process in processes:
            if process.is_alive():
                os.kill(process.pid, signum)

    for signum in STOP_SIGNALS:
        signal.signal(signum, forward)


def _run_process(local_rank: int, world_size: int, init_method: str, config, train_one: Callable,
                 error_dir: Optional[str] = None) -> None:
    """One replica. A user error goes to `error_dir` (spawned by `launch`, whose process says it)
    or, under torchrun, to rank 0's stderr. A stop signal ends it with 130 / 143."""
    global _control_group
    raise_on_sigterm()
    rank = int(os.environ.setdefault("RANK", str(local_rank)))  # progress bars show on rank 0 only
    use_cuda = select_device(config.machine.device_type, local_rank).type == "cuda"
    if use_cuda:
        torch.cuda.set_device(local_rank)
    else:  # share the cores instead of oversubscribing them
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // world_size))
    dist.init_process_group("nccl" if use_cuda else "gloo", init_method=init_method, rank=rank, world_size=world_size)
    _control_group = dist.new_group(backend="gloo") if use_cuda else dist.group.WORLD
    exit_code = 0
    try:
        config.timestamp = _broadcast(config.timestamp)  # one run folder, even under torchrun
        train_one(config)
    except CpastUserError as error:
        if os.environ.get("CPAST_DEBUG"):
            raise
        if error_dir is not None:
            (Path(error_dir) / f"rank-{rank:04d}.txt").write_text(str(error), encoding="utf-8")
        elif rank == 0:
            print(f"error: {' '.join(str(error).split())}", file=sys.stderr)
        exit_code = 2
    except KeyboardInterrupt:
        exit_code = exit_status(signal.SIGINT)
    except Terminated:
        exit_code = exit_status(signal.SIGTERM)
    finally:
        ignore_stop_signals()  # the launcher terminates replicas still alive once one has exited
        dist.destroy_process_group()
    _exit_without_finalizing(exit_code)


def _exit_without_finalizing(exit_code: int) -> None:
    """End the process without Python's interpreter shutdown. A gloo worker thread can still be
    releasing a finished collective's tensors, which takes the GIL; during shutdown that aborts
    the process (pytorch/pytorch#190489). Everything the run writes is already closed by now."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(exit_code)


def _broadcast(value):
    holder = [value]
    dist.broadcast_object_list(holder, src=0)
    return holder[0]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def agree_on_stop(code: int) -> int:
    """The largest of the replicas' stop codes (0: go on), the same on all of them."""
    if get_world_size() == 1:
        return code
    votes = torch.tensor([code], dtype=torch.int64)
    dist.all_reduce(votes, op=dist.ReduceOp.MAX, group=_control_group)
    return int(votes.item())


def gather_objects(value) -> list:
    """Every replica's `value` (picklable), in rank order, on every replica."""
    if get_world_size() == 1:
        return [value]
    gathered = [None] * get_world_size()
    dist.all_gather_object(gathered, value, group=_control_group)
    return gathered


def barrier() -> None:
    if get_world_size() > 1:
        dist.barrier(group=_control_group)


def broadcast_parameters(module: torch.nn.Module) -> None:
    """Every replica starts from rank 0's weights."""
    for tensor in list(module.parameters()) + list(module.buffers()):
        dist.broadcast(tensor.data, src=0)


def average_gradients(parameters: Iterable[torch.nn.Parameter], loss: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
    """Average the gradients over all replicas in place. Returns, as device scalars, 1.0 when any
    replica's loss or gradients were not finite (the same answer on all of them) and the mean loss."""
    parameters = [p for p in parameters if p.requires_grad]
    grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in parameters]
    flat = torch.cat([g.reshape(-1).float() for g in grads] + [loss.detach().reshape(1).float()])  # [num_values + 1]
    dist.all_reduce(flat)
    flat /= get_world_size()
    offset = 0
    for parameter, grad in zip(parameters, grads):
        count = grad.numel()
        parameter.grad = flat[offset : offset + count].view_as(grad).to(grad.dtype)
        offset += count
    return (~torch.isfinite(flat).all()).float(), flat[-1]


def replica_checksums(module: torch.nn.Module) -> list:
    """Each replica's sum of all weights (float64), gathered: equal when the replicas are in sync."""
    checksum = torch.stack([p.detach().double().sum() for p in module.parameters()]).sum().reshape(1)
    gathered = [torch.zeros_like(checksum) for _ in range(get_world_size())]
    dist.all_gather(gathered, checksum.to(next(module.parameters()).device))
    return [float(value) for value in gathered]
