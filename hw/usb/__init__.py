"""Live iniVation cameras over USB (DVS128, DAVIS FX2 / FX3, DVXplorer) and an in-process emulator.

::

    from hw.usb import open_camera, discover
    print([d.line() for d in discover()])                 # needs pip install 'mahowald[usb]'
    with open_camera("auto") as cam:                      # or a serial, or "emulate:REC?model=DAVIS346"
        cam.start()
        for chunk in cam:
            chunk.events                                  # encoders.EVENT_DTYPE, device time in us
        print(cam.stats)

Pieces: ``protocol`` (identifiers, vendor requests, configuration addresses, start / stop sequences),
``biases`` (named biases and the vendor's presets), ``transport`` (libusb, loaded lazily: the core install
does not need it), ``ring`` (the bounded queues), ``camera`` (the decode thread and the consumer side),
``emulator`` (the emulated camera), ``discover``. The word formats are pure codecs in
``encoders.codecs.inivation_usb``. See docs/live.md.
"""
from __future__ import annotations

import math
from urllib.parse import parse_qs

from .camera import Camera, LiveChunk, Stats
from .protocol import MODELS, DeviceInfo

EMULATE = "emulate:"


def parse_emulate(spec: str) -> dict:
    """``emulate:PATH[?model=NAME&speed=S&end=stop|silent]`` -> keyword arguments (speed ``inf``: as fast as
    possible)."""
    body = spec[len(EMULATE):]
    path, _, query = body.partition("?")
    if not path:
        raise ValueError(f"{spec!r}: give a recording, e.g. emulate:walking.aedat?model=DVS128")
    q = {k: v[-1] for k, v in parse_qs(query, strict_parsing=bool(query)).items()} if query else {}
    unknown = set(q) - {"model", "speed", "end"}
    if unknown:
        raise ValueError(f"{spec!r}: unknown option(s) {sorted(unknown)} (model, speed, end)")
    speed = q.get("speed", "1")
    speed = None if speed in ("inf", "max", "0") else float(speed)
    if speed is not None and not math.isfinite(speed):
        speed = None
    return {"path": path, "model": q.get("model"), "speed": speed, "end": q.get("end", "stop")}


def open_camera(spec: str = "auto", **camera_options) -> Camera:
    """``auto`` (the first camera attached), a serial number, or ``emulate:REC?...`` (``parse_emulate``)."""
    if spec.startswith(EMULATE):
        from .emulator import EmulatedTransport
        kw = parse_emulate(spec)
        t = EmulatedTransport.from_file(kw["path"], kw["model"], kw["speed"], end=kw["end"])
        return Camera(t, **camera_options)
    from .discovery import open_transport
    return Camera(open_transport(None if spec in ("auto", "", None) else spec), **camera_options)


def discover(emulate: bool = False) -> list[DeviceInfo]:
    """Attached cameras (and the emulated models with ``emulate``); without the ``usb`` extra and with
    ``emulate``, only the emulated ones."""
    from .discovery import NoBackend, discover as _discover
    found = []
    try:
        found = _discover()
    except NoBackend:
        if not emulate:
            raise
    if emulate:
        from .emulator import emulated_infos
        found += emulated_infos()
    return found


__all__ = ["Camera", "LiveChunk", "Stats", "DeviceInfo", "MODELS", "open_camera", "discover", "parse_emulate"]
