"""Episodes as MP4: ``VideoWriter`` (OpenCV's MPEG-4 writer, RGB frames in) and ``record_episode``."""
from __future__ import annotations

import os

import numpy as np


class VideoWriter:
    """Write RGB uint8 frames (all of one size) to ``path`` (.mp4: MPEG-4 part 2, .avi: MJPG). Written under
    ``encoders._atomic``'s partial name and moved into place on ``close``; ``abort`` (or an exception in a
    ``with`` block) leaves nothing. The folder must exist."""

    def __init__(self, path: str, fps: float = 50.0):
        if not str(path).lower().endswith((".mp4", ".avi")):
            raise ValueError(f"{path}: a video needs the extension .mp4 or .avi")
        if not fps > 0:
            raise ValueError("fps must be positive")
        from encoders import _atomic
        self.path = _atomic.check_target(str(path))
        self.fps = float(fps)
        # encoders._atomic's partial name, plus the extension OpenCV picks the container from
        self._tmp = _atomic.partial_path(self.path) + os.path.splitext(self.path)[1]
        self._writer = None
        self.frames = 0

    def write(self, frame: np.ndarray) -> None:
        import cv2
        f = np.ascontiguousarray(frame)
        if f.ndim != 3 or f.shape[2] != 3 or f.dtype != np.uint8:
            raise ValueError(f"a video frame must be uint8 (H, W, 3), not {f.dtype} {f.shape}")
        if self._writer is None:
            fourcc = cv2.VideoWriter_fourcc(*("mp4v" if self.path.lower().endswith(".mp4") else "MJPG"))
            self._size = (f.shape[1], f.shape[0])
            self._writer = cv2.VideoWriter(self._tmp, fourcc, self.fps, self._size)
            if not self._writer.isOpened():
                raise OSError(f"{self.path}: OpenCV cannot open a video writer here")
        if (f.shape[1], f.shape[0]) != self._size:
            raise ValueError(f"frame size {f.shape[1]}x{f.shape[0]} differs from the first {self._size}")
        self._writer.write(f[:, :, ::-1].copy())
        self.frames += 1

    def close(self) -> None:
        """Finish the file and move it into place."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
            os.replace(self._tmp, self.path)

    def abort(self) -> None:
        """Drop what was written (nothing is left at ``path``)."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        if os.path.exists(self._tmp):
            os.remove(self._tmp)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if exc[0] is not None:
            self.abort()
        else:
            self.close()
        return False


def record_episode(env, controller, path: str, seed: int | None = None, fps: float = 50.0):
    """Run one episode of ``controller`` in ``env`` (made with ``render_mode="rgb_array"``) and write it to
    ``path`` (MP4); returns the ``EpisodeRecord``."""
    from .runner import run_episode
    if getattr(env.unwrapped, "render_mode", None) != "rgb_array":
        raise ValueError("record_episode needs an env made with render_mode='rgb_array'")
    return run_episode(env, controller, seed=seed, video=path, fps=fps)


__all__ = ["VideoWriter", "record_episode"]
