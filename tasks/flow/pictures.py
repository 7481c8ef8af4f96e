"""Pictures of flow: arrows over event frames, coloured by direction, with a legend, a scale and the time."""
from __future__ import annotations

import numpy as np

from encoders.representations import render_events, require_events

from .base import has_flow


def direction_colour(vx, vy) -> np.ndarray:
    """RGB (uint8, (N, 3)) of flow directions on the HSV hue circle: right red, down yellow-green, left cyan,
    up blue-violet (image y points down)."""
    import cv2
    ang = (np.degrees(np.arctan2(np.asarray(vy, float), np.asarray(vx, float))) % 360.0) / 2.0   # OpenCV hue 0..180
    hsv = np.stack([ang, np.full_like(ang, 255), np.full_like(ang, 230)], -1).astype(np.uint8)[None]
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0]


def _wheel(size: int) -> np.ndarray:
    ys, xs = np.mgrid[0:size, 0:size] - (size - 1) / 2
    col = direction_colour(xs.ravel(), ys.ravel()).reshape(size, size, 3)
    col[np.hypot(xs, ys) > size / 2 - 0.5] = 255
    return col


def flow_arrows(events, flow, t, width: int, height: int, window_us: int = 10_000, cell: int = 6,
                arrow_s: float = 0.05, title: str = "") -> np.ndarray:
    """RGB picture (uint8): the events of ``(t - window_us, t]`` (blue ON, red OFF, on white) and, per
    ``cell`` x ``cell`` block, the flow of its latest event with one as an arrow of length ``flow * arrow_s``
    (px), coloured by direction; a colour wheel, the arrow scale and the time are drawn on it."""
    import cv2
    ev = require_events(events)
    a = int(np.searchsorted(ev["t"], int(t) - int(window_us), side="right"))
    b = int(np.searchsorted(ev["t"], int(t), side="right"))
    sl = slice(a, b)
    scale = max(1, int(round(480 / max(width, height))))
    img = render_events(ev[sl], width, height, scale=scale)
    img = (255 - (255 - img.astype(np.int32)) * 0.45).astype(np.uint8)            # fade the events under the arrows
    e, f = ev[sl], flow[sl]
    ok = has_flow(f)
    e, f = e[ok], f[ok]
    if len(e):
        key = (e["y"].astype(np.int64) // cell) * (width // cell + 1) + e["x"].astype(np.int64) // cell
        _, last = np.unique(key[::-1], return_index=True)
        pick = len(e) - 1 - last
        cols = direction_colour(f["vx"][pick], f["vy"][pick])
        for i, c in zip(pick, cols):
            x0, y0 = (e["x"][i] + 0.5) * scale, (e["y"][i] + 0.5) * scale
            dx, dy = float(f["vx"][i]) * arrow_s * scale, float(f["vy"][i]) * arrow_s * scale
            n = np.hypot(dx, dy)
            if n > 4 * cell * scale:                      # keep wild outliers from covering the picture
                dx, dy = dx / n * 4 * cell * scale, dy / n * 4 * cell * scale
            cv2.arrowedLine(img, (int(x0), int(y0)), (int(x0 + dx), int(y0 + dy)), tuple(int(v) for v in c), 1,
                            cv2.LINE_AA, tipLength=0.3)
    wheel = _wheel(48)
    img = cv2.copyMakeBorder(img, 36, 0, 0, 0, cv2.BORDER_CONSTANT, value=(255, 255, 255))
    img[40:88, -52:-4] = wheel
    lines = (f"{title}  t = {t / 1e6:.4f} s".strip(),
             f"events of the last {window_us / 1000:g} ms; arrow = flow x {arrow_s * 1000:g} ms")
    for i, line in enumerate(lines):
        cv2.putText(img, line, (4, 14 + 15 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "direction", (img.shape[1] - 66, 100), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def write_png(path, rgb) -> str:
    """Write an RGB uint8 picture as PNG, atomically (``encoders``' ``<name>.partial``, renamed when whole)."""
    import os

    import cv2

    from encoders._atomic import atomic_output
    path = os.fspath(path)
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[:, :, ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise OSError(f"{path}: could not encode PNG")
    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        f.write(buf.tobytes())
    return path
