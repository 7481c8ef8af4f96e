"""Event datasets for training: ``EventDataset`` (labelled samples on disk, decoded once into a
memory-mapped ``.npy`` cache, transformed per access), loaders for the published layouts (N-MNIST,
N-Caltech101, N-CARS, DVS128 Gesture), class-per-folder trees and "file label" lists, seeded stratified
splits, tonic-style transforms (``encoders.datasets.transforms``) and ``pad_collate`` for
``torch.utils.data.DataLoader``. numpy only: torch is imported by ``pad_collate`` when it makes a batch.

    from encoders import datasets
    from encoders.datasets import transforms as T
    ds = datasets.file_list("../shared/data/nmnist", cache=True,
                            transform=[T.RandomShift(2), T.ToFrame(dt_us=30_000, t_start=0, n_steps=10)])
    train, val = ds.split(0.2, seed=0)
    x, label = train[0]                       # [10, 2, 34, 34] float32, int; train[0].recording: metadata
    loader = torch.utils.data.DataLoader(train, batch_size=32, collate_fn=datasets.pad_collate)
"""
from .base import (DatasetError, EventDataset, Sample, SampleError, SampleRef, Skipped, relabel,
                   stratified_split)
from .cache import DecodeCache, default_cache_dir, reader_version
from .collate import Batch, pad_collate
from .loaders import (LOADERS, class_folders, dvs_gesture, file_list, find_list_file, ncaltech101, ncars, nmnist,
                      open_dataset)
from . import transforms  # noqa: E402

__all__ = [
    "EventDataset", "SampleRef", "Sample", "Skipped", "DatasetError", "SampleError", "stratified_split", "relabel",
    "DecodeCache", "default_cache_dir", "reader_version", "Batch", "pad_collate", "transforms",
    "nmnist", "ncaltech101", "ncars", "dvs_gesture", "class_folders", "file_list", "find_list_file", "LOADERS",
    "open_dataset",
]
