"""synth samples streamed into PyTorch: :class:`SyntheticDataset`, an ``IterableDataset`` that
renders on the fly, and :func:`collate`, which batches its samples.

    >>> from torch.utils.data import DataLoader
    >>> from synth.torch import SyntheticDataset, collate
    >>> ds = SyntheticDataset(10000, category="chair", seed=7, size=(512, 512))
    >>> loader = DataLoader(ds, batch_size=8, num_workers=2, collate_fn=collate)

The run's ``n`` samples are split the way ``synth generate --shard K/N`` splits them:
contiguous blocks, one per (rank, worker) pair, shard ``rank * num_workers + worker_id`` of
``world_size * num_workers``. Every index is yielded exactly once per epoch over all ranks and
workers, and sample ``i`` depends only on the settings and ``i``, so the set is the same
whatever the worker count, start method (``fork``, ``spawn``) or epoch.

Each worker opens its own graphics device, lazily, when it starts iterating; nothing is opened
in the process that builds the dataset, so forking it is safe.

This module imports PyTorch; ``import synth`` alone does not.
"""

from __future__ import annotations

import os

try:
    import torch
    from torch.utils.data import IterableDataset, get_worker_info
except ImportError as e:  # pragma: no cover - depends on the environment
    raise ImportError(
        "synth.torch needs PyTorch (`pip install torch`); synth.Generator works without it"
    ) from e

import synth as _synth

__all__ = ["SyntheticDataset", "collate", "shard_of_this_worker"]


def _distributed() -> tuple:
    """``(rank, world_size)`` of ``torch.distributed``, ``(0, 1)`` when it is not in use."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def shard_of_this_worker(rank=None, world_size=None) -> tuple:
    """``(index, count)``: the shard the calling DataLoader worker of this rank renders."""
    if rank is None or world_size is None:
        found_rank, found_world = _distributed()
        rank = found_rank if rank is None else rank
        world_size = found_world if world_size is None else world_size
    info = get_worker_info()
    workers, worker = (info.num_workers, info.id) if info is not None else (1, 0)
    return rank * workers + worker, world_size * workers


class SyntheticDataset(IterableDataset):
    """The ``n`` samples of a run, rendered on the fly, as a ``torch.utils.data.IterableDataset``.

    ``n`` is the run's sample count; the keywords are :class:`synth.Generator`'s (``category``,
    ``scene``, ``seed``, ``size``, ``objects``, ``models``, ``backgrounds``, ``backend``, ...)
    and are checked here, in the calling process, without opening a device. ``rank`` and
    ``world_size`` override what ``torch.distributed`` says. ``transform``, if given, maps each
    sample dict (as :meth:`synth.Generator.sample` returns it) to the item yielded.

    Items are dicts of numpy arrays (``rgb``, ``location_field``, ``mask``, ``depth``) and the
    ``annotation`` dict; pass ``collate_fn=synth.torch.collate`` to batch them.
    """

    def __init__(self, n: int, *, transform=None, rank=None, world_size=None, **settings):
        super().__init__()
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"n {n!r}: the run needs at least one sample")
        self.n = n
        self.settings = settings
        self.transform = transform
        self.rank = rank
        self.world_size = world_size
        # The CLI's checks, without a device or threads: safe before DataLoader forks.
        _synth._load_native().check_generate(_synth._generate_argv(**settings))

    def shard(self) -> tuple:
        """``(index, count)`` of the calling worker (see :func:`shard_of_this_worker`)."""
        return shard_of_this_worker(self.rank, self.world_size)

    def indices(self) -> range:
        """The sample indices the calling worker yields, in order."""
        index, count = self.shard()
        start, end = _synth.shard_range(self.n, index, count)
        return range(start, end)

    def __iter__(self):
        index, count = self.shard()
        start, end = _synth.shard_range(self.n, index, count)
        if start == end:
            return
        generator = _synth.Generator(**_worker_settings(self.settings))
        with generator.stream(self.n, (index, count)) as stream:
            for sample in stream:
                yield self.transform(sample) if self.transform is not None else sample


def _worker_settings(settings: dict) -> dict:
    """``settings`` for the calling DataLoader worker: unless they name ``threads``, each of
    ``num_workers`` workers assembles on its share of the cores (at least one thread), so that
    the workers' pipelines together use the cores once rather than each all of them. The
    bytes do not depend on it."""
    if settings.get("threads") is not None:
        return settings
    import torch.utils.data

    info = torch.utils.data.get_worker_info()
    if info is None:
        return settings
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 1
    return {**settings, "threads": max(1, cores // info.num_workers)}


def collate(batch: list) -> dict:
    """Batches sample dicts: ``rgb``, ``location_field``, ``mask`` and ``depth`` stacked into
    tensors (uint8, float32, uint8 or int32 for 16-bit masks, float32), ``annotation`` a list
    of the records (their object lists differ in length)."""
    import numpy as np

    out = {}
    for key in ("rgb", "location_field", "mask", "depth"):
        arrays = [sample[key] for sample in batch]
        if arrays[0].dtype == np.uint16:
            arrays = [a.astype(np.int32) for a in arrays]
        out[key] = torch.from_numpy(np.stack(arrays))
    out["annotation"] = [sample["annotation"] for sample in batch]
    return out
