"""A recording: the events plus everything else a file holds, kept beside (never inside) the events."""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from .events import EVENT_DTYPE

# IMU sample: accelerometer in g, gyroscope in deg/s, temperature in deg C, magnetometer in uT (NaN if absent).
IMU_DTYPE = np.dtype([
    ("t", "<i8"),
    ("ax", "<f4"), ("ay", "<f4"), ("az", "<f4"),
    ("gx", "<f4"), ("gy", "<f4"), ("gz", "<f4"),
    ("temp", "<f4"),
    ("mx", "<f4"), ("my", "<f4"), ("mz", "<f4"),
])

# External trigger / special event: ``kind`` is the source's own code (documented per format).
TRIGGER_DTYPE = np.dtype([("t", "<i8"), ("kind", "<i4"), ("value", "<i8")])


@dataclass
class Frame:
    """An intensity (APS) frame. ``image`` is HxW (grey) or HxWx3 (colour), uint8 or uint16."""
    t: int                      # representative timestamp (us): start of exposure when known
    image: np.ndarray
    t_exposure_start: int | None = None
    t_exposure_end: int | None = None
    x0: int = 0                 # position of a region-of-interest frame in the sensor
    y0: int = 0


_NO_IMU = np.zeros(0, dtype=IMU_DTYPE)


def empty_imu(n: int = 0) -> np.ndarray:
    if n == 0:
        return _NO_IMU.copy()
    a = np.zeros(n, dtype=IMU_DTYPE)
    for f in ("mx", "my", "mz"):
        a[f] = np.nan
    return a


@dataclass
class Recording:
    events: np.ndarray = field(default_factory=lambda: np.empty(0, EVENT_DTYPE))
    width: int | None = None
    height: int | None = None
    format: str = "unknown"
    imu: np.ndarray = field(default_factory=lambda: empty_imu(0))
    frames: list = field(default_factory=list)
    triggers: np.ndarray = field(default_factory=lambda: np.empty(0, TRIGGER_DTYPE))
    camera: str | None = None
    serial: str | None = None
    meta: dict = field(default_factory=dict)       # anything else (header lines, calibration, ground truth)
    skipped: Counter = field(default_factory=Counter)  # what the reader dropped, by reason
    path: str | None = None

    def __len__(self) -> int:
        return int(self.events.shape[0])

    @property
    def t_first(self):
        return int(self.events["t"][0]) if len(self) else None

    @property
    def t_last(self):
        return int(self.events["t"][-1]) if len(self) else None

    def summary(self) -> dict:
        """The figures ``snn info`` prints."""
        from .stats import summarize
        return summarize(self)
