"""Lifetime-rendered edge images (Mueggler et al., ICRA 2015): at any instant ``t``, every pixel shows its
latest event that is still *alive* (``t_e <= t < t_e + tau_e``), so a moving edge is drawn one pixel wide
whatever its speed - where a fixed-window count frame is thin for slow edges and smeared for fast ones
(the 1 ms and 30 ms frames beside it in ``lifetime_figure``).
"""
from __future__ import annotations

import numba
import numpy as np

from encoders.geometry import sensor_size
from encoders.representations import OFF_COLOR, ON_COLOR, count_frame, require_events


@numba.njit(cache=True)
def _lifetime_kernel(t_ev, x, y, p, tau_us, t, img):
    for k in range(t_ev.shape[0]):
        te = t_ev[k]
        if te > t:
            break
        if tau_us[k] > 0 and t < te + tau_us[k]:
            img[y[k], x[k]] = 1 if p[k] > 0 else -1


def render_lifetime(events, tau, t, width: int | None = None, height: int | None = None) -> np.ndarray:
    """The sharp edge image at instant ``t`` (us): int8 ``(height, width)``, +1 where the pixel's latest
    alive event is ON, -1 OFF, 0 where none is alive. ``tau``: per-event lifetimes in seconds (0: dead on
    arrival, e.g. noise), as ``FLOW_DTYPE["lifetime"]`` or after ``apply_thinning``. Events must be
    time-ordered; the sensor size defaults to the events' extent."""
    ev = require_events(events)
    tau = np.asarray(tau, np.float64)
    if tau.shape != (len(ev),):
        raise ValueError(f"tau has shape {tau.shape}, expected ({len(ev)},)")
    if width is None or height is None:
        if not len(ev):
            raise ValueError("no events and no sensor size: give width and height")
        width, height = sensor_size(ev, width, height)
    img = np.zeros((int(height), int(width)), np.int8)
    if len(ev):
        if int(ev["x"].max()) >= width or int(ev["y"].max()) >= height:
            raise ValueError(f"event coordinates outside {width}x{height}")
        tau_us = np.where(np.isfinite(tau), np.ceil(np.minimum(tau, 1e6) * 1e6), 0).astype(np.int64)
        _lifetime_kernel(np.ascontiguousarray(ev["t"]), np.ascontiguousarray(ev["x"]), np.ascontiguousarray(ev["y"]),
                         np.ascontiguousarray(ev["p"]), tau_us, int(t), img)
    return img


def window_frame(events, t, window_us: int, width: int, height: int) -> np.ndarray:
    """Signed event counts (ON - OFF) of the events in ``(t - window_us, t]``, int32 ``(height, width)``."""
    ev = require_events(events)
    a = int(np.searchsorted(ev["t"], int(t) - int(window_us), side="right"))
    b = int(np.searchsorted(ev["t"], int(t), side="right"))
    return count_frame(ev[a:b], width, height, polarity="signed").astype(np.int32)


def _colour(signed, scale=1):
    img = np.full(signed.shape + (3,), 255, np.uint8)
    img[signed > 0] = ON_COLOR
    img[signed < 0] = OFF_COLOR
    if scale > 1:
        img = np.repeat(np.repeat(img, scale, 0), scale, 1)
    return img


def lifetime_figure(events, tau, t, width: int, height: int, windows_us=(1000, 30000), title: str = "") -> np.ndarray:
    """RGB picture (uint8): the lifetime image at ``t`` beside fixed-window frames of ``windows_us``
    (default 1 ms and 30 ms), each labelled with its kind and the time; blue ON, red OFF (the project's
    event colours, ``encoders.representations``)."""
    import cv2
    scale = max(1, int(round(320 / max(width, height))))
    panels = [("lifetime", _colour(render_lifetime(events, tau, t, width, height), scale))]
    for w in windows_us:
        panels.append((f"{w / 1000:g} ms window", _colour(np.sign(window_frame(events, t, w, width, height)), scale)))
    out = []
    for label, img in panels:
        img = cv2.copyMakeBorder(img, 22, 2, 2, 2, cv2.BORDER_CONSTANT, value=(255, 255, 255))
        cv2.putText(img, label, (4, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        out.append(img)
    fig = np.concatenate(out, axis=1)
    head = f"{title}  t = {t / 1e6:.4f} s   blue ON, red OFF events".strip()
    fig = cv2.copyMakeBorder(fig, 20, 0, 0, 0, cv2.BORDER_CONSTANT, value=(255, 255, 255))
    cv2.putText(fig, head, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    return fig


def edge_sharpness(img) -> float:
    """How smeared the drawn edges are: drawn pixels per boundary pixel (a drawn pixel with an undrawn
    4-neighbour). 1 for lines one pixel wide, about w / 2 for bands w pixels wide; NaN for an empty image."""
    on = np.asarray(img) != 0
    if not on.any():
        return float("nan")
    pad = np.pad(on, 1)
    interior = pad[1:-1, 1:-1] & pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]
    boundary = on & ~interior
    return float(on.sum() / max(boundary.sum(), 1))
