"""Training on several processes: ``torchrun --nproc-per-node N -m anomon_forensics train ...``.

torchrun sets ``WORLD_SIZE``, ``RANK`` and ``LOCAL_RANK`` in each process; with a world of
more than one, every process joins one process group (NCCL on GPUs, gloo on CPUs), loads
the same drives, and takes its share of each batch: the ranks' gradients are averaged by
DistributedDataParallel, so a step over N shards of a batch is the step one process takes
over the whole batch (up to batch-norm statistics, which each rank takes over its shard,
and random draws, which each rank makes from its own stream). Rank 0 alone prints, writes
the resume file and writes the model.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch
from torch import nn


@dataclass(frozen=True)
class Ranks:
    """This process's place among the training processes."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        """Whether this process prints and writes (rank 0)."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world > 1

    def device(self, device: str) -> str:
        """The device of this rank: on GPUs, the one of its local rank."""
        if self.distributed and device == "cuda":
            return f"cuda:{self.local_rank}"
        return device

    def shard(self, index: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
        """This rank's share of one batch's ``index (B,)``: every world-th sample."""
        return index[self.rank :: self.world]

    def wrap(self, module: nn.Module) -> nn.Module:
        """``module`` for training steps: under DistributedDataParallel when distributed.

        Buffers (batch-norm statistics) are not broadcast: the discriminator is run several
        times per step, and a broadcast between those runs would change a buffer autograd
        still needs."""
        if not self.distributed:
            return module
        on_gpu = next(module.parameters()).device.type == "cuda"
        return nn.parallel.DistributedDataParallel(
            module,
            device_ids=[self.local_rank] if on_gpu else None,
            broadcast_buffers=False,
        )

    def mean(self, values: dict[str, float]) -> dict[str, float]:
        """``values`` averaged over the ranks (each rank's own when not distributed)."""
        if not self.distributed or not values:
            return values
        keys = sorted(values)
        tensor = torch.tensor([values[k] for k in keys], dtype=torch.float64)
        torch.distributed.all_reduce(tensor)
        return {k: float(v) / self.world for k, v in zip(keys, tensor.tolist(), strict=True)}


def join_process_group(device: str) -> Ranks:
    """This process's :class:`Ranks`, joining the process group torchrun prepared (a world of
    one, without a group, when not started by torchrun)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Ranks()
    import torch.distributed as dist

    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if not dist.is_initialized():
        backend = "nccl" if device.startswith("cuda") else "gloo"
        if backend == "nccl":
            torch.cuda.set_device(local_rank)
        dist.init_process_group(backend)
    return Ranks(dist.get_rank(), dist.get_world_size(), local_rank)
