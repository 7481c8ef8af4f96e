"""Bridges between live event sources and sinks (``snn bridge`` is a thin layer over this).

Sources (``open_source``): ``usb`` / ``usb:SERIAL`` (a camera), ``emulate:REC[?model=..&speed=..]`` (the
emulated camera), ``udp://HOST:PORT[?format=spif|aeunicast|faery|faery-t32]`` (also ``spif://``,
``aeunicast://``, ``faery-udp://``), ``file:REC`` (replayed at ``speed``), ``sim:SCENE`` (the DVS
simulator). Sinks (``open_sink``): ``mcap:OUT.mcap``, ``net:MODEL.h5``, ``spif://HOST:PORT``,
``aeunicast://HOST:PORT``, ``faery-udp://HOST:PORT[?format=t32]``, ``udp://HOST:PORT?format=...``.
See docs/live.md for the wire formats and figures.
"""
from __future__ import annotations

from urllib.parse import parse_qs, urlsplit

from .core import PACKET_DTYPE, Batch, arrival_of, run_bridge
from .latency import LatencyRecorder, frame_phase_model
from .sinks import McapSink, NetworkSink, UdpSink, spike_times_us
from .sources import FileSource, SimSource, UdpSource, UsbSource
from .udp import DEFAULT_PORTS, PROTOCOLS, UdpReceiver, UdpSender

_SCHEMES = {"spif": "spif", "aeunicast": "aeunicast", "faery-udp": "faery", "udp": None}


def _udp(spec, default_protocol="spif"):
    u = urlsplit(spec)
    q = {k: v[-1] for k, v in parse_qs(u.query).items()}
    fmt = q.pop("format", None)
    proto = _SCHEMES[u.scheme]
    if proto is None:                    # udp://: the format names the protocol
        proto, fmt = fmt or default_protocol, None
    if proto == "faery" and fmt in ("t32", "t32_x16_y15_on1"):
        proto = "faery-t32"
    if proto not in PROTOCOLS:
        raise ValueError(f"{spec}: unknown UDP format {proto!r} (known: {', '.join(PROTOCOLS)})")
    host = u.hostname or "127.0.0.1"
    try:
        port = u.port
    except ValueError:
        raise ValueError(f"{spec}: bad port") from None
    return host, port or DEFAULT_PORTS[proto], proto, q


def is_udp(spec: str) -> bool:
    return spec.split("://", 1)[0] in _SCHEMES and "://" in spec


def open_source(spec: str, speed: float | None = 1.0, preset: str | None = "default", width=None, height=None,
                slice_us: int = 1000):
    """A bridge source from its spec (see the module docstring)."""
    from hw.usb import EMULATE, open_camera
    if spec == "usb" or spec.startswith("usb:"):
        rest = spec[4:] if spec.startswith("usb:") else "auto"
        return UsbSource(open_camera(rest or "auto"), preset)
    if spec.startswith(EMULATE):
        return UsbSource(open_camera(spec), preset)
    if is_udp(spec):
        host, port, proto, q = _udp(spec)
        w = int(q.get("width", width or 0)) or None
        h = int(q.get("height", height or 0)) or None
        return UdpSource(UdpReceiver(host, port, proto, w, h), w, h)
    if spec.startswith("file:"):
        return FileSource(spec[5:], speed, slice_us)
    if spec.startswith("sim:"):
        name, _, query = spec[4:].partition("?")
        q = {k: v[-1] for k, v in parse_qs(query).items()}
        params = {}
        for k, v in q.items():
            try:
                params[k] = float(v) if "." in v or "e" in v else int(v)
            except ValueError:
                params[k] = v
        sensor = params.pop("sensor", "davis240")
        seed = int(params.pop("seed", 0))
        return SimSource(name, speed, slice_us, sensor=sensor, seed=seed, **params)
    raise ValueError(f"unknown source {spec!r} (usb, usb:SERIAL, emulate:REC, udp://HOST:PORT, file:REC, sim:SCENE)")


def open_sink(spec: str, width=None, height=None, meta=None, flush_s: float = 1.0, latency: bool = False,
              batch_s: float = 0.0, rate: float | None = None):
    """A bridge sink from its spec (see the module docstring)."""
    if spec.startswith("mcap:"):
        return McapSink(spec[5:], width, height, flush_s, meta)
    if spec.startswith("net:"):
        return NetworkSink(spec[4:], width, height, latency=latency, batch_s=batch_s)
    if is_udp(spec):
        host, port, proto, q = _udp(spec)
        n = int(q["events_per_datagram"]) if "events_per_datagram" in q else None
        return UdpSink(host, port, proto, width, height, n, rate)
    raise ValueError(f"unknown sink {spec!r} (mcap:OUT, net:MODEL.h5, spif://, aeunicast://, faery-udp://, udp://)")


__all__ = ["Batch", "PACKET_DTYPE", "run_bridge", "open_source", "open_sink", "arrival_of", "LatencyRecorder",
           "frame_phase_model", "McapSink", "NetworkSink", "UdpSink", "UsbSource", "UdpSource", "FileSource",
           "SimSource", "UdpSender", "UdpReceiver", "spike_times_us"]
