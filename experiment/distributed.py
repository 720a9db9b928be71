"""Data parallelism for `train_toy.py` under torchrun: the process group, shards, global usage.

Reading order: plumbing, read with `train_toy.py`. The one piece of the method here is how the
balance loss (arXiv 2511.19433, Eq. 14-16) sees the batch when each rank holds a shard of it:

- "local": each rank computes the horizons' usage on its own shard, as plain DDP gives for free.
  With R ranks that is R balance losses on batches R times smaller, averaged through the
  gradients: a noisier, and not the same, objective as one process on the global batch.
- "global" (the default): the per-interval usage (N x N numbers) is averaged over all ranks with
  a differentiable all-reduce before CV^2, so every rank computes the global batch's L_bal and
  the averaged gradients equal those of one process on the whole batch. It costs one all-reduce
  of N^2 floats per step.

`torchrun --standalone --nproc_per_node=2 train_toy.py` sets RANK, WORLD_SIZE and the rendezvous
variables; plain `python train_toy.py` runs as a world of one and never touches torch.distributed.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import Tensor


@dataclass
class World:
    rank: int = 0
    size: int = 1

    @property
    def main(self) -> bool:
        """Rank 0 alone evaluates, logs and writes files."""
        return self.rank == 0

    def shard(self, batch: int) -> slice:
        """This rank's rows of a global batch of `batch` rows (equal shards)."""
        if batch % self.size:
            raise ValueError(f"--batch-size: expected a multiple of the world size {self.size}, got {batch}")
        per = batch // self.size
        return slice(self.rank * per, (self.rank + 1) * per)

    def barrier(self) -> None:
        if self.size > 1:
            dist.barrier()


def init_from_env() -> World:
    """Join the process group torchrun describes (gloo on CPU, nccl with CUDA), or a world of one."""
    size = int(os.environ.get("WORLD_SIZE", "1"))
    if size == 1:
        return World()
    if not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return World(rank=dist.get_rank(), size=dist.get_world_size())


class _SumOverRanks(torch.autograd.Function):
    """y = sum over ranks of x. Every rank's loss depends on every rank's x, so the gradient of x
    is the sum over ranks of the gradients of y: the backward pass all-reduces too."""

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:
        y = x.clone()
        dist.all_reduce(y)
        return y

    @staticmethod
    def backward(ctx, grad: Tensor) -> Tensor:
        grad = grad.clone()
        dist.all_reduce(grad)
        return grad


def mean_over_ranks(usage: Tensor) -> Tensor:
    """The average of `usage` over all ranks (equal shards), differentiable."""
    return _SumOverRanks.apply(usage) / dist.get_world_size()


def close(world: World) -> None:
    """Leave the process group together: without the barrier a rank that tears gloo down while
    a peer is still finishing can abort ("terminate called without an active exception"; seen
    about once in 20 runs of tests/test_distributed.py)."""
    if world.size > 1 and dist.is_initialized():
        dist.barrier()
        dist.destroy_process_group()
