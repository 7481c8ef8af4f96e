"""mahowald ``encoders``: the event record, streams, every file format, the DVS simulator, scenes with
ground truth, event representations and noise filters. Imports nothing of ``snn``, ``tasks`` or ``hw``."""
from . import _numba_cache  # noqa: F401  (must precede any numba import)
from .errors import EventIOError, FormatError, TimeOrderError, TruncatedFileError, UnknownFormatError
from .events import EVENT_DTYPE, as_events, concat_events, empty, is_time_ordered, make_events
from .geometry import sensor_size
from .io import open, read, write  # noqa: A004
from .recording import IMU_DTYPE, TRIGGER_DTYPE, Frame, Recording
from .slicing import crop, merge, merge_streams, split_polarity, time_window
from .stats import summarize
from .stream import EventStream

__all__ = [
    "EVENT_DTYPE", "IMU_DTYPE", "TRIGGER_DTYPE", "Frame", "Recording", "EventStream",
    "open", "read", "write", "summarize", "empty", "make_events", "as_events", "concat_events", "is_time_ordered",
    "time_window", "crop", "split_polarity", "merge", "merge_streams", "sensor_size",
    "EventIOError", "FormatError", "TruncatedFileError", "TimeOrderError", "UnknownFormatError",
]
