"""Loaders for the published event datasets' own folder layouts, for any class-per-folder tree and for
"file label" list files. Nothing is downloaded: each loader reads a folder the user has, and a missing or
misshapen folder raises one ``DatasetError`` saying what was expected there.

==============  =====================================================  ======================================
loader          layout                                                 published
==============  =====================================================  ======================================
``nmnist``      ``ROOT/Train|Test/<digit>/*.bin``                      Orchard et al. 2015, Mendeley Data
``ncaltech101`` ``ROOT/[Caltech101/]<class>/*.bin``                    Orchard et al. 2015, Mendeley Data
``ncars``       ``ROOT/[n-cars_]train|test/{cars,background}/*.dat``   Sironi et al. 2018, Prophesee
``dvs_gesture`` ``ROOT/user*.aedat`` + ``user*_labels.csv``            Amir et al. 2017, IBM Research
``class_folders`` ``ROOT/<class>/<sample file>``                       -
``file_list``   a text file of ``sample class`` lines                  -
==============  =====================================================  ======================================

``open_dataset(kind, root, split)`` picks one by name (what ``snn train --dataset`` does). Every loader takes
the ``EventDataset`` keywords (``transform``, ``cache``, ``seed``, ...).
"""
from __future__ import annotations

import csv
import os
import re
from pathlib import Path

from ..formats import READERS, _load_all
from .base import DatasetError, EventDataset, SampleRef

NMNIST_SIZE = (34, 34)
DVS128_SIZE = (128, 128)
NCARS_SIZE = (120, 100)
GESTURE_CLASSES = ("hand_clapping", "right_hand_wave", "left_hand_wave", "right_arm_clockwise",
                   "right_arm_counter_clockwise", "left_arm_clockwise", "left_arm_counter_clockwise", "arm_roll",
                   "air_drums", "air_guitar", "other_gestures")


def _readable_extensions() -> set[str]:
    _load_all()
    return {e for c in READERS for e in c.extensions if e.startswith(".")}


def _files(folder: Path, extensions) -> list[Path]:
    exts = {e.lower() for e in extensions}
    return sorted(p for p in folder.iterdir()
                  if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in exts)


def _subdir(root: Path, names, what: str) -> Path:
    """The first of ``names`` (case-insensitive) under ``root``."""
    if not root.is_dir():
        raise DatasetError(f"{root}: no such folder (expected {what})")
    have = {p.name.lower(): p for p in root.iterdir() if p.is_dir()}
    for n in names:
        if n.lower() in have:
            return have[n.lower()]
    raise DatasetError(f"{root}: no {' or '.join(repr(n) for n in names)} folder (expected {what}); "
                       f"found {sorted(p for p in have) or 'no folders'}")


def _class_tree(root: Path, extensions, what: str, classes=None) -> tuple[list[SampleRef], list[str]]:
    """Samples of a ``root/<class>/<file>`` tree; ``classes`` fixes the class list (and order)."""
    if not root.is_dir():
        raise DatasetError(f"{root}: no such folder (expected {what})")
    dirs = {p.name: p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")}
    names = list(classes) if classes is not None else sorted(dirs)
    if classes is not None:
        missing = [c for c in names if c not in dirs]
        if missing:
            raise DatasetError(f"{root}: class folders {missing} are missing (expected {what})")
    samples = []
    for k, c in enumerate(names):
        samples += [SampleRef(str(f), k, name=f"{c}/{f.name}") for f in _files(dirs[c], extensions)]
    if not samples:
        raise DatasetError(f"{root}: no sample files (expected {what}; readable extensions: "
                           f"{sorted(extensions)})")
    return samples, names


def nmnist(root, split: str = "train", **kw) -> EventDataset:
    """N-MNIST (Orchard, Jayawant, Cohen & Thakor, "Converting static image datasets to spiking neuromorphic
    datasets using saccades", Front. Neurosci. 2015): MNIST digits seen by an ATIS camera making three
    saccades, 34x34 pixels, about 300 ms each; 60,000 training and 10,000 test samples. Published at
    https://www.garrickorchard.com/datasets/n-mnist (Mendeley Data, doi:10.17632/468j46mzdv.1) as
    ``Train.zip`` / ``Test.zip``.

    Layout: ``ROOT/Train/<digit>/<n>.bin`` and ``ROOT/Test/<digit>/<n>.bin`` (digits ``0``..``9``; folder
    names in any case), or ``ROOT`` itself being one of those folders. Files are the 5-byte ATIS records
    (``encoders.formats.atis``). Geometry 34x34, exact: a sample with events outside it is skipped."""
    root = Path(root)
    what = "N-MNIST: ROOT/Train|Test/<digit>/*.bin"
    digits = [str(d) for d in range(10)]
    if root.is_dir() and all((root / d).is_dir() for d in digits):
        folder = root
    else:
        folder = _subdir(root, [split, split.capitalize()], what)
    samples, classes = _class_tree(folder, {".bin"}, what, classes=digits)
    kw.setdefault("sensor_size", NMNIST_SIZE)
    kw.setdefault("strict_geometry", True)
    kw.setdefault("reader_options", {"width": 34, "height": 34})
    return EventDataset(samples, classes, name=f"nmnist-{split}", root=folder, **kw)


def ncaltech101(root, **kw) -> EventDataset:
    """N-Caltech101 (Orchard et al. 2015, as N-MNIST): the Caltech101 images seen by an ATIS camera making
    saccades; 8,709 samples of 101 object classes plus ``BACKGROUND_Google``, each image scaled to fit
    240x180 pixels. Published at https://www.garrickorchard.com/datasets/n-caltech101 (Mendeley Data,
    doi:10.17632/cy6cvx3ryv.1) as ``Caltech101.zip``; there is no official train/test split (use
    ``ds.split``).

    Layout: ``ROOT/Caltech101/<class>/image_<n>.bin`` or ``ROOT/<class>/*.bin``. Geometry: each file's own
    (its largest x, y + 1); give ``sensor_size=(240, 180)`` with a ``SpatialCrop``/``Downsample`` for one size."""
    root = Path(root)
    what = "N-Caltech101: ROOT/[Caltech101/]<class>/*.bin"
    if root.is_dir() and (root / "Caltech101").is_dir():
        root = root / "Caltech101"
    samples, classes = _class_tree(root, {".bin"}, what)
    return EventDataset(samples, classes, name="ncaltech101", root=root, **kw)


def ncars(root, split: str = "train", **kw) -> EventDataset:
    """N-CARS (Sironi, Brambilla, Bourdis, Lagorce & Benosman, "HATS: Histograms of averaged time surfaces
    for robust event-based object classification", CVPR 2018): 100 ms samples of cars and of background
    from an ATIS camera on a car, cropped to at most 120x100 pixels; 7,940 + 7,482 training and 4,396 +
    4,211 test samples. Published by Prophesee (https://www.prophesee.ai/2018/03/13/dataset-n-cars/) as
    ``Prophesee_Dataset_n_cars.zip``.

    Layout: ``ROOT/train|test/{cars,background}/*.dat`` (``n-cars_train`` / ``n-cars_test`` as unpacked also
    work). Files are Prophesee DAT (``encoders.formats.prophesee``). Classes ``background`` = 0, ``cars`` = 1.
    Geometry: each file's own; ``sensor_size`` defaults to 120x100 (the largest crop) for the transforms."""
    root = Path(root)
    what = "N-CARS: ROOT/train|test/{cars,background}/*.dat"
    if root.is_dir() and {p.name for p in root.iterdir() if p.is_dir()} >= {"cars", "background"}:
        folder = root
    else:
        folder = _subdir(root, [split, f"n-cars_{split}"], what)
    samples, classes = _class_tree(folder, {".dat"}, what, classes=["background", "cars"])
    kw.setdefault("sensor_size", NCARS_SIZE)
    return EventDataset(samples, classes, name=f"ncars-{split}", root=folder, **kw)


def _gesture_split(root: Path, split: str | None) -> set[str] | None:
    if split is None:
        return None
    if split not in ("train", "test"):
        raise DatasetError(f"DVS Gesture split must be 'train', 'test' or None, not {split!r}")
    lst = root / f"trials_to_{split}.txt"
    if lst.is_file():
        return {Path(line.strip()).stem for line in lst.read_text().splitlines() if line.strip()}
    return None


def dvs_gesture(root, split: str | None = "train", **kw) -> EventDataset:
    """DVS128 Gesture (Amir et al., "A low power, fully event-based gesture recognition system", CVPR 2017):
    29 people making 11 hand and arm gestures under 3 lightings, seen by a DVS128 (128x128); 122 recordings,
    each cut into its gesture segments by a label file. Published by IBM Research
    (https://research.ibm.com/interactive/dvsgesture/) as ``DvsGesture.tar.gz``.

    Layout: ``ROOT/user<NN>_<lighting>.aedat`` (AEDAT 3.1 as published; AEDAT 2 also reads) each with
    ``ROOT/user<NN>_<lighting>_labels.csv`` (header ``class,startTime_usec,endTime_usec``, classes 1..11, times
    on the recording's clock); optional ``trials_to_train.txt`` / ``trials_to_test.txt`` (the official split:
    users 1-23 train, 24-29 test, used by number when the lists are absent). One sample per label row: the
    events ``start <= t < end``, times re-based to start at 0. ``split=None``: every recording. Geometry
    128x128, exact."""
    root = Path(root)
    what = "DVS Gesture: ROOT/user*.aedat with ROOT/user*_labels.csv"
    if not root.is_dir():
        raise DatasetError(f"{root}: no such folder (expected {what})")
    if (root / "DvsGesture").is_dir() and not list(root.glob("user*.aedat")):
        root = root / "DvsGesture"
    listed = _gesture_split(root, split)
    recordings = sorted(root.glob("user*.aedat"))
    if not recordings:
        raise DatasetError(f"{root}: no user*.aedat recordings (expected {what})")
    samples = []
    for rec in recordings:
        m = re.match(r"user(\d+)", rec.stem)
        if listed is not None and rec.stem not in listed:
            continue
        if listed is None and split is not None and m:
            user = int(m.group(1))
            if (split == "train") != (user <= 23):
                continue
        labels = rec.with_name(rec.stem + "_labels.csv")
        if not labels.is_file():
            raise DatasetError(f"{rec}: no label file {labels.name} beside it (expected {what})")
        for k, row in enumerate(_gesture_rows(labels)):
            cls, t0, t1 = row
            samples.append(SampleRef(str(rec), cls - 1, segment=(t0, t1), name=f"{rec.stem}#{k}"))
    if not samples:
        raise DatasetError(f"{root}: no labelled segments for split {split!r} (expected {what})")
    kw.setdefault("sensor_size", DVS128_SIZE)
    kw.setdefault("strict_geometry", True)
    return EventDataset(samples, GESTURE_CLASSES, name=f"gesture-{split or 'all'}", root=root, **kw)


def _gesture_rows(path: Path):
    rows = []
    with open(path, newline="") as f:
        for n, row in enumerate(csv.reader(f), 1):
            if not row or not "".join(row).strip():
                continue
            if n == 1 and not row[0].strip().lstrip("-").isdigit():
                continue                                         # the header line
            try:
                cls, t0, t1 = (int(float(v)) for v in row[:3])
            except ValueError:
                raise DatasetError(f"{path} line {n}: expected class,startTime_usec,endTime_usec, got {row}") from None
            if not 1 <= cls <= len(GESTURE_CLASSES) or t1 <= t0:
                raise DatasetError(f"{path} line {n}: class {cls} (1..{len(GESTURE_CLASSES)}) or times "
                                   f"{t0}..{t1} out of range")
            rows.append((cls, t0, t1))
    return rows


def class_folders(root, extensions=None, **kw) -> EventDataset:
    """Any tree ``ROOT/<class>/<file>`` of event files a reader of ``encoders`` accepts (by extension; pass
    ``extensions={".npy"}`` to narrow it). Classes are the folder names, sorted."""
    root = Path(root)
    exts = set(extensions) if extensions is not None else _readable_extensions()
    samples, classes = _class_tree(root, exts, "ROOT/<class>/<event file>")
    return EventDataset(samples, classes, name=root.name or "folder", root=root, **kw)


# --- "file label" lists ------------------------------------------------------------------------------
LIST_NAMES = ("labels.txt", "labels.csv")


def find_list_file(root, split: str | None = None) -> Path:
    """The list file of a folder: ``labels.txt`` / ``labels.csv``, else ``<split>_labels.txt`` (e.g.
    ``train_labels.txt``), else the only ``*labels*.txt`` / ``*labels*.csv`` there."""
    root = Path(root)
    if root.is_file():
        return root
    if not root.is_dir():
        raise DatasetError(f"{root}: no such file or folder (expected a list of 'sample class' lines, or a "
                           "folder holding labels.txt)")
    names = list(LIST_NAMES) + ([f"{split}_labels.txt", f"{split}_labels.csv"] if split else [])
    for n in names:
        if (root / n).is_file():
            return root / n
    found = sorted(p for p in root.iterdir() if p.is_file() and "label" in p.name.lower()
                   and p.suffix.lower() in (".txt", ".csv"))
    if len(found) == 1:
        return found[0]
    if not found:
        raise DatasetError(f"{root}: no list file (expected labels.txt, or <split>_labels.txt, with one "
                           "'sample class' line per sample)")
    raise DatasetError(f"{root}: several list files {[p.name for p in found]}; name one (or give split=)")


def _parse_list(path: Path) -> list[tuple[str, str, int]]:
    """``(sample, class, line)`` of a list file: ``#`` comments, blank lines skipped; whitespace or comma
    separated; the sample column first."""
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        parts = [p for p in re.split(r"[,\s]+", s) if p]
        if len(parts) < 2:
            raise DatasetError(f"{path} line {n}: expected 'sample class', got {line.strip()!r}")
        rows.append((parts[0], parts[1], n))
    if not rows:
        raise DatasetError(f"{path}: no 'sample class' lines")
    return rows


def _stem_index(folder: Path, exts: set[str]) -> dict[str, list[Path]]:
    """Files of ``folder`` by stem; numeric stems also by their number (``00042`` -> ``42``)."""
    idx: dict[str, list[Path]] = {}
    if folder.is_dir():
        for p in folder.iterdir():
            if p.is_file() and p.suffix.lower() in exts:
                idx.setdefault(p.stem, []).append(p)
                if p.stem.isdigit() and str(int(p.stem)) != p.stem:
                    idx.setdefault(str(int(p.stem)), []).append(p)
    return idx


def file_list(root, list_file=None, split: str | None = None, classes=None, extensions=None,
              **kw) -> EventDataset:
    """Samples named by a list file of ``sample class`` lines (``#`` starts a comment, e.g. the header
    ``#sample #class``; columns split by spaces, tabs or commas).

    ``root`` is the list file or the folder holding it (``find_list_file``: ``labels.txt``, else
    ``<split>_labels.txt``, else the only ``*labels*`` file). A sample names a file relative to the list's
    folder (``train/1.bin``), or just a file name or stem (``1.bin``, ``1``; a number also matches a
    zero-padded name, ``1`` -> ``00001.bin``) found in the list's folder or in the folder named like the
    list's prefix (``train_labels.txt`` -> ``train/``). So both
    ``DIR/labels.txt`` + ``DIR/<n>.bin`` and ``DIR/train_labels.txt`` + ``DIR/train/<n>.bin`` (the layout of
    ``../shared/data/nmnist``) work.

    Classes: when every class is an integer, class ``k`` is named ``str(k)`` and the classes are
    ``0..max`` (so a folder holding only some digits keeps their numbers); otherwise the sorted names.
    ``classes`` fixes the list."""
    path = find_list_file(root, split)
    base = path.parent
    rows = _parse_list(path)
    exts = {e.lower() for e in (extensions or _readable_extensions())}
    prefix = re.sub(r"[_\-.]?labels?$", "", path.stem, flags=re.I)
    dirs = [base] + ([base / prefix] if prefix and (base / prefix).is_dir() else [])
    index = {d: _stem_index(d, exts) for d in dirs}
    names = [c for _, c, _ in rows]
    if classes is None:
        if all(re.fullmatch(r"\d+", c) for c in names):
            classes = [str(k) for k in range(max(int(c) for c in names) + 1)]
            names = [str(int(c)) for c in names]
        else:
            classes = sorted(set(names))
    pos = {str(c): k for k, c in enumerate(classes)}
    samples, problems = [], []
    for (sample, _, n), c in zip(rows, names):
        f = _resolve(sample, dirs, index)
        if isinstance(f, str):
            problems.append(f"line {n}: {f}")
            continue
        if c not in pos:
            problems.append(f"line {n}: class {c!r} not in {classes}")
            continue
        samples.append(SampleRef(str(f), pos[c], name=sample))
    if problems:
        more = f" (and {len(problems) - 5} more)" if len(problems) > 5 else ""
        raise DatasetError(f"{path}: " + "; ".join(problems[:5]) + more)
    return EventDataset(samples, classes, name=path.stem, root=base, **kw)


def _resolve(sample: str, dirs, index):
    for d in dirs:
        p = d / sample
        if p.is_file():
            return p
    stem = Path(sample).stem if Path(sample).suffix else sample
    if stem.isdigit():
        stem = str(int(stem))
    hits = list(dict.fromkeys(p for d in dirs for p in index[d].get(stem, [])))
    if len(hits) == 1:
        return hits[0]
    if len(hits) > 1:
        return f"{sample!r} is ambiguous: {sorted(str(h) for h in hits)}"
    return f"no file for sample {sample!r} in {[str(d) for d in dirs]}"


LOADERS = {"nmnist": nmnist, "ncaltech101": ncaltech101, "ncars": ncars, "gesture": dvs_gesture,
           "folder": class_folders, "list": file_list}


def open_dataset(kind: str, root, split: str | None = None, **kw) -> EventDataset:
    """The loader ``kind`` (one of ``LOADERS``: nmnist, ncaltech101, ncars, gesture, folder, list) on ``root``;
    ``split`` goes to the loaders that have one."""
    if kind not in LOADERS:
        raise DatasetError(f"unknown dataset kind {kind!r} (one of {', '.join(LOADERS)})")
    if kind in ("nmnist", "ncars"):
        return LOADERS[kind](root, split or "train", **kw)
    if kind in ("gesture", "list"):
        return LOADERS[kind](root, split=split, **kw)
    return LOADERS[kind](root, **kw)
