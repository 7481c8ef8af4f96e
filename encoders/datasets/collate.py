"""Batching dataset samples for torch: ``pad_collate`` stacks ``[T, ...]`` arrays of different lengths into
one zero-padded tensor (``encoders.representations.to_sequence_tensor``), drops skipped samples and says
which they were. torch is imported when a batch is made, never when this module loads."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..representations import to_sequence_tensor
from .base import Skipped


class Batch(NamedTuple):
    """``x``: ``[T, B, ...]`` float32 (``time_first=False``: ``[B, T, ...]``), zero-padded at the end;
    ``y``: ``[B]`` int64 labels; ``lengths``: ``[B]`` int64 valid steps of each sample; ``indices``: the
    dataset positions of the samples; ``skipped``: the ``Skipped`` records of samples left out."""
    x: object
    y: object
    lengths: object
    indices: list
    skipped: list


def pad_collate(batch, time_first: bool = True) -> Batch:
    """``collate_fn`` for ``torch.utils.data.DataLoader`` over an ``EventDataset`` whose transform ends in an
    array (``ToFrame``, ``ToVoxelGrid``). An all-skipped batch gives ``x`` with ``B = 0``."""
    import torch
    good = [s for s in batch if not isinstance(s, Skipped)]
    skipped = [s for s in batch if isinstance(s, Skipped)]
    if not good:
        return Batch(torch.zeros((0, 0)), torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long),
                     [], skipped)
    arrays = [np.asarray(s[0]) for s in good]
    if arrays[0].dtype.names is not None:
        raise TypeError("pad_collate batches arrays [T, ...]; end the transform with ToFrame or ToVoxelGrid")
    x = to_sequence_tensor(arrays, dtype=torch.float32)
    if not time_first:
        x = x.transpose(0, 1).contiguous()
    y = torch.as_tensor([int(s[1]) for s in good], dtype=torch.long)
    lengths = torch.as_tensor([a.shape[0] for a in arrays], dtype=torch.long)
    return Batch(x, y, lengths, [getattr(s, "index", None) for s in good], skipped)
