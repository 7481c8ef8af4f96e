"""Pictures of a mapping (OpenCV, PNG): core placement on the mesh, a link-load heat map and per-layer
utilisation bars, each with a title, axis labels, units and a legend or colour bar."""
from __future__ import annotations

import cv2
import numpy as np

FONT = cv2.FONT_HERSHEY_SIMPLEX
PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]


def _bgr(rgb):
    return (int(rgb[2]), int(rgb[1]), int(rgb[0]))


def _text(img, s, org, scale=0.45, color=(0, 0, 0), thick=1):
    cv2.putText(img, str(s), (int(org[0]), int(org[1])), FONT, scale, color, thick, cv2.LINE_AA)


def _save(img, path):
    import os
    tmp = str(path) + ".tmp.png"
    if not cv2.imwrite(tmp, img):
        raise OSError(f"{path}: cannot write PNG")
    os.replace(tmp, path)
    return path


def _viridis(values: np.ndarray, vmax: float) -> np.ndarray:
    v = np.clip(values / vmax if vmax > 0 else values * 0, 0, 1)
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8).reshape(-1, 1), cv2.COLORMAP_VIRIDIS)[:, 0]
    return lut[(v * 255).astype(np.int64)]


def _colorbar(img, x, y, h, vmax, label):
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8).reshape(-1, 1), cv2.COLORMAP_VIRIDIS)[:, 0]
    for i in range(h):
        c = lut[int(255 * (1 - i / max(h - 1, 1)))]
        cv2.line(img, (x, y + i), (x + 14, y + i), tuple(int(a) for a in c), 1)
    cv2.rectangle(img, (x, y), (x + 14, y + h), (0, 0, 0), 1)
    _text(img, f"{vmax:.3g}", (x + 18, y + 10))
    _text(img, "0", (x + 18, y + h))
    _text(img, label, (x - 10, y + h + 18))


def _cells(mapping):
    """(cell x, y) of every core and the grid size, for drawing."""
    pl = mapping.placement
    if mapping.target.family == "truenorth":
        return pl.core_xy, pl.machine
    return pl.core_xy, pl.machine


def placement_png(mapping, path, title=None):
    pl = mapping.placement
    xy, (W, H) = _cells(mapping)
    hexa = pl.topology == "hex_torus"
    cell = int(np.clip(560 / max(W, H), 3, 40))
    pops = [p for p in dict.fromkeys(pl.core_pop)]
    colour = {p: _bgr(PALETTE[i % len(PALETTE)]) for i, p in enumerate(pops)}
    left, top = 60, 50
    width = left + int((W + (H / 2 if hexa else 0)) * cell) + 220
    height = top + H * cell + 60
    img = np.full((height, width, 3), 255, np.uint8)
    # dominant population per cell and number of cores
    n = len(pl.core_pop)
    cell_id = xy[:, 0] + xy[:, 1] * W
    for c in np.unique(cell_id):
        idx = np.nonzero(cell_id == c)[0]
        names, cnt = np.unique([pl.core_pop[i] for i in idx], return_counts=True)
        p = names[np.argmax(cnt)]
        x, y = int(c % W), int(c // W)
        px = left + int((x + (y / 2 if hexa else 0)) * cell)
        py = top + (H - 1 - y) * cell
        frac = min(1.0, idx.size / max(mapping.target.cores_per_chip if mapping.target.family != "truenorth" else 1, 1))
        col = tuple(int(255 - (255 - v) * (0.35 + 0.65 * frac)) for v in colour[p])
        cv2.rectangle(img, (px + 1, py + 1), (px + cell - 1, py + cell - 1), col, -1)
    # grid outline
    for y in range(H):
        for x in range(W):
            px = left + int((x + (y / 2 if hexa else 0)) * cell)
            py = top + (H - 1 - y) * cell
            if cell >= 6:
                cv2.rectangle(img, (px, py), (px + cell, py + cell), (210, 210, 210), 1)
    what = "chips (hexagonal torus, rows sheared)" if hexa else ("cores" if mapping.target.family == "truenorth" else "chips")
    _text(img, title or f"{mapping.target.name}: {n} cores on {mapping.n_chips} chip(s) - colour = layer with most "
                        f"cores in the cell, shade = cores used", (10, 22), 0.5)
    _text(img, f"x ({what})", (left, top + H * cell + 30))
    _text(img, "y", (20, top + H * cell // 2))
    lx = width - 200
    for i, p in enumerate(pops):
        cv2.rectangle(img, (lx, top + i * 20), (lx + 14, top + i * 20 + 14), colour[p], -1)
        _text(img, f"{p} ({sum(1 for q in pl.core_pop if q == p)} cores)", (lx + 20, top + i * 20 + 12), 0.42)
    return _save(img, path)


def link_load_png(mapping, loads: dict, path, unit="packets / step"):
    pl = mapping.placement
    xy, (W, H) = _cells(mapping)
    hexa = pl.topology == "hex_torus"
    cell = int(np.clip(560 / max(W, H), 3, 40))
    left, top = 60, 50
    width = left + int((W + (H / 2 if hexa else 0)) * cell) + 140
    height = top + H * cell + 70
    img = np.full((height, width, 3), 255, np.uint8)
    load = np.zeros(W * H)
    if mapping.target.family == "spinnaker":
        for (chip, _link), v in loads.items():
            load[chip] += v
        what = "packets sent on the chip's links"
    else:
        cxy = pl.core_xy
        for (a, b), v in loads.items():
            load[cxy[b, 0] + cxy[b, 1] * W] += v
        what = "spikes arriving at the core"
    vmax = float(load.max()) if load.size else 0.0
    cols = _viridis(load, vmax)
    used = np.zeros(W * H, bool)
    used[xy[:, 0] + xy[:, 1] * W] = True
    for c in range(W * H):
        x, y = c % W, c // W
        px = left + int((x + (y / 2 if hexa else 0)) * cell)
        py = top + (H - 1 - y) * cell
        col = tuple(int(v) for v in cols[c]) if (load[c] > 0 or used[c]) else (245, 245, 245)
        cv2.rectangle(img, (px, py), (px + cell - 1, py + cell - 1), col, -1)
    _text(img, f"{mapping.target.name}: link load - {what} ({unit})", (10, 22), 0.5)
    _text(img, "x", (left, top + H * cell + 30))
    _text(img, "y", (20, top + H * cell // 2))
    _colorbar(img, width - 90, top, min(200, H * cell), vmax, unit)
    return _save(img, path)


def utilisation_png(mapping, path):
    fit = mapping.fit
    rows = []
    for name, pf in fit.pops.items():
        if pf.n_cores == 0:
            continue
        cnt = np.bincount(pf.core_of, minlength=pf.n_cores)
        slots = np.bincount(pf.core_of, weights=pf.copies, minlength=pf.n_cores) if pf.copies is not None else cnt
        lim = mapping.target.neuron_limit if mapping.target.family != "dynapcnn" else max(1, pf.capacity)
        rows.append((name, pf.n_cores, 100.0 * slots.mean() / lim, 100.0 * slots.max() / lim, pf.bound))
    bar_h, left, top = 22, 170, 60
    width = left + 520
    height = top + bar_h * len(rows) + 80
    img = np.full((height, width, 3), 255, np.uint8)
    scale = 4.0  # px per %
    for i, (name, n, mean, mx, bound) in enumerate(rows):
        y = top + i * bar_h
        _text(img, f"{name} ({n})", (8, y + 15), 0.42)
        cv2.rectangle(img, (left, y + 3), (left + int(mean * scale), y + bar_h - 3), _bgr(PALETTE[0]), -1)
        cv2.line(img, (left + int(mx * scale), y + 2), (left + int(mx * scale), y + bar_h - 2), _bgr(PALETTE[3]), 2)
        _text(img, f"{mean:.0f}% ({bound})", (left + int(max(mean, mx) * scale) + 6, y + 15), 0.38)
    for pct in (0, 25, 50, 75, 100):
        x = left + int(pct * scale)
        cv2.line(img, (x, top - 4), (x, top + bar_h * len(rows)), (200, 200, 200), 1)
        _text(img, f"{pct}%", (x - 10, top + bar_h * len(rows) + 16), 0.38)
    _text(img, f"{mapping.target.name}: neurons per core as % of the core's {mapping.target.neuron_limit} "
               f"(bar: mean, red: fullest core)", (8, 22), 0.45)
    _text(img, "layer (cores)", (8, 46), 0.42)
    _text(img, "utilisation of the core's neurons (%; TrueNorth: including splitter copies)", (left - 60,
          top + bar_h * len(rows) + 40), 0.4)
    return _save(img, path)
