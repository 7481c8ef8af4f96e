"""Bridge sources: a USB camera (real or emulated), a UDP receiver, a file replayed as live, the DVS simulator.

Each iterates ``Batch``es (``hw/bridge/core.py``) and yields None about every 0.1 s while nothing arrives, so
the bridge can stop on time. Files and simulations are released in ``slice_us`` slices of sensor time at
``speed`` x real time (None: as fast as possible); each slice is one packet whose arrival is its release.
"""
from __future__ import annotations

import time

import numpy as np

from encoders.events import EVENT_DTYPE

from .core import Batch


class UsbSource:
    def __init__(self, camera, preset: str | None = "default"):
        self.camera = camera
        self.width, self.height = camera.info.width, camera.info.height
        self.camera_name, self.serial = camera.info.model, camera.info.serial
        if preset is not None and preset not in camera.device.presets:
            camera.close()
            raise KeyError(f"{camera.model.name} has no bias preset {preset!r} "
                           f"(presets: {', '.join(sorted(camera.device.presets))})")
        self.preset = preset

    def start(self):
        """Run the camera's start sequence (``run_bridge`` calls it once the sinks are ready)."""
        if not self.camera._started:
            self.camera.start(preset=self.preset)

    def describe(self):
        return f"{self.camera.info.model} {self.camera.info.serial}" + (" (emulated)" if self.camera.info.emulated
                                                                       else "")

    def __iter__(self):
        self.start()
        while True:
            try:
                c = self.camera.read(0.1)
            except EOFError:
                return
            yield None if c is None else Batch(c.events, c.packets)

    def stats(self):
        s = self.camera.stats
        return {"events": s.events, "dropped_events": s.dropped_events, "dropped_packets": s.dropped_packets,
                "usb_packets": s.usb_packets, "unplugged": s.unplugged,
                "device_dropped_events": s.device_dropped_events}

    def close(self):
        self.camera.close()


class UdpSource:
    def __init__(self, receiver, width=None, height=None):
        self.rx = receiver
        self.width, self.height = width, height
        self.camera_name, self.serial = f"udp/{receiver.protocol}", None

    def describe(self):
        return f"UDP {self.rx.protocol} on {self.rx.address[0]}:{self.rx.address[1]}"

    def __iter__(self):
        while True:
            yield self.rx.batches(0.1)

    def stats(self):
        r = self.rx
        return {"datagrams": r.datagrams, "bytes": r.bytes, "lost_datagrams": r.lost_datagrams,
                "overruns": r.overruns, "dropped_packets": r.overruns + r.lost_datagrams}

    def close(self):
        self.rx.close()


class _Paced:
    """Release event chunks at ``speed`` x their own time."""

    def __init__(self, chunks, speed, slice_us):
        if speed is not None and speed <= 0:
            raise ValueError("speed must be positive (or None: as fast as possible)")
        self._chunks, self.speed, self.slice_us = chunks, speed, int(slice_us)
        self.released = 0

    def __iter__(self):
        t_host0 = t_ev0 = None
        for chunk in self._chunks:
            ev = np.ascontiguousarray(chunk, EVENT_DTYPE)
            if not len(ev):
                continue
            if t_ev0 is None:
                t_host0, t_ev0 = time.perf_counter(), int(ev["t"][0])
            k = (ev["t"] - t_ev0) // self.slice_us
            cuts = np.concatenate([[0], np.flatnonzero(np.diff(k)) + 1, [len(ev)]])
            for lo, hi in zip(cuts[:-1], cuts[1:]):
                part = ev[lo:hi]
                if self.speed is not None:   # a slice is released when its sensor time is over
                    due = t_host0 + (int(k[lo]) + 1) * self.slice_us / 1e6 / self.speed
                    while True:
                        d = due - time.perf_counter()
                        if d <= 0:
                            break
                        if d > 0.1:
                            time.sleep(0.1)
                            yield None
                        else:
                            time.sleep(d)
                self.released += len(part)
                yield Batch.single(part)


class FileSource:
    def __init__(self, path, speed: float | None = 1.0, slice_us: int = 1000):
        import encoders
        self.stream = encoders.open(path)
        self.width, self.height = self.stream.width, self.stream.height
        self.camera_name, self.serial = self.stream.camera, self.stream.serial
        self.path = path
        self._paced = _Paced(self.stream, speed, slice_us)

    def describe(self):
        sp = "as fast as possible" if self._paced.speed is None else f"at {self._paced.speed:g}x"
        return f"file {self.path} ({self.stream.format}, {sp})"

    def __iter__(self):
        return iter(self._paced)

    def stats(self):
        return {"events": self._paced.released, "skipped": dict(self.stream.skipped)}

    def close(self):
        self.stream.close()


class SimSource:
    """A scene of ``encoders.scenes`` through the DVS simulator (``sensor`` preset), released as live."""

    def __init__(self, scene: str, speed: float | None = 1.0, slice_us: int = 1000, sensor: str = "davis240",
                 seed: int = 0, **params):
        from encoders import scenes
        from encoders.simulator import get_sensor
        s = get_sensor(sensor)
        if s.width is not None:
            params.setdefault("width", s.width)
            params.setdefault("height", s.height)
        self.scene = scenes.get(scene, **params)
        self.stream = self.scene.events(seed=seed, sensor=s)
        self.width, self.height = self.stream.width, self.stream.height
        self.camera_name, self.serial = f"simulated {sensor}", None
        self.name = scene
        self._paced = _Paced(self.stream, speed, slice_us)

    def describe(self):
        return f"simulated scene {self.name} ({self.width}x{self.height})"

    def __iter__(self):
        return iter(self._paced)

    def stats(self):
        return {"events": self._paced.released, "simulator": dict(self.stream.meta.get("simulator", {}))}

    def close(self):
        pass
