"""``snn devices``, ``snn record``, ``snn bridge``: live cameras, recording and bridges (thin layer over
``hw.usb`` and ``hw.bridge``; see docs/live.md)."""
from __future__ import annotations

import json
import sys

from . import CLIError
from ._args import duration as _duration

def _speed(text):
    import argparse
    if text in ("inf", "max"):
        return None
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"speed must be a number or 'inf', not {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError("speed must be positive (or 'inf')")
    return v


def register(sub):
    p = sub.add_parser("devices", help="list attached iniVation cameras (and the emulated ones with --emulate)")
    p.add_argument("--emulate", action="store_true", help="also list the emulated cameras")
    p.add_argument("--json", action="store_true", help="one JSON object per camera")
    p.set_defaults(func=cmd_devices)

    p = sub.add_parser("record", help="record a live camera to MCAP (event_camera_msgs/EventPacket)")
    p.add_argument("--device", default="auto", help="auto, a serial number, or emulate:REC[?model=..&speed=..]")
    p.add_argument("--out", required=True, help="output .mcap")
    p.add_argument("--duration", type=_duration, default=None, help="seconds (or 10ms, 250us); default: until "
                                                                    "the stream ends or Ctrl-C")
    p.add_argument("--biases", default="default", help="bias preset (DVXplorer: very_low .. very_high)")
    p.add_argument("--flush", type=_duration, default=1.0, help="flush a chunk this often (s): at most this much "
                                                                "is lost if the process is killed (default 1 s)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("bridge", help="stream events from a live source to sinks (network, MCAP, SPIF, jAER, faery)")
    p.add_argument("--from", dest="source", required=True,
                   help="usb | usb:SERIAL | emulate:REC | udp://HOST:PORT[?format=..] | file:REC | sim:SCENE")
    p.add_argument("--to", dest="sinks", action="append", required=True,
                   help="mcap:OUT | spif://HOST:PORT | aeunicast://HOST:PORT | faery-udp://HOST:PORT | net:MODEL.h5 "
                        "(repeatable)")
    p.add_argument("--duration", type=_duration, default=None, help="stop after this long (s)")
    p.add_argument("--speed", type=_speed, default=1.0, help="replay speed of file: and sim: sources (inf: "
                                                            "as fast as possible)")
    p.add_argument("--batch", type=_duration, default=0.0, help="gather input this long before feeding the sinks "
                                                                "(s; the frame period of the latency model)")
    p.add_argument("--latency", action="store_true", help="histogram of the latency from packet arrival to "
                                                          "output spike (net: sinks)")
    p.add_argument("--latency-png", default=None, help="also draw it to this PNG")
    p.add_argument("--flush", type=_duration, default=1.0, help="MCAP flush interval (s)")
    p.add_argument("--rate", type=float, default=None, help="pace UDP sinks to this many events/s")
    p.add_argument("--width", type=int, default=None, help="geometry of a UDP source")
    p.add_argument("--height", type=int, default=None)
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_bridge)


def _usb_errors():
    from hw.usb.discovery import NoBackend, NoDevice
    return NoBackend, NoDevice


def cmd_devices(args):
    from hw.usb import discover
    NoBackend, NoDevice = _usb_errors()
    try:
        found = discover(emulate=args.emulate)
    except NoBackend as e:
        raise CLIError(str(e)) from None
    if not found:
        raise CLIError("no iniVation camera attached (check the cable and permissions: docs/live.md; "
                       "--emulate lists the emulated cameras)")
    for d in found:
        if args.json:
            print(json.dumps({k: v for k, v in vars(d).items()}))
        else:
            print(d.line() + (f"  -> --device emulate:REC?model={d.extra['emulate']}" if d.emulated else ""))
    return 0


class _Status:
    """One status line on a terminal (rewritten in place); nothing when not attached to one."""

    def __init__(self, enabled):
        self.enabled = enabled and sys.stderr.isatty()
        self.shown = False

    def __call__(self, n, secs, stats):
        if not self.enabled:
            return
        rate = n / secs / 1e6 if secs > 0 else 0.0
        dropped = stats.get("dropped_events", 0) or 0
        extra = stats.get("dropped_packets", 0) or 0
        sys.stderr.write(f"\r{secs:7.1f} s  {n:>12,} events  {rate:6.2f} M ev/s  dropped {dropped:,} events "
                         f"/ {extra:,} packets   ")
        sys.stderr.flush()
        self.shown = True

    def done(self):
        if self.shown:
            sys.stderr.write("\n")


def _open_source(spec, **kw):
    from hw.bridge import open_source
    NoBackend, NoDevice = _usb_errors()
    try:
        return open_source(spec, **kw)
    except (NoBackend, NoDevice) as e:
        raise CLIError(str(e)) from None
    except KeyError as e:           # an unknown bias preset or scene
        raise CLIError(e.args[0] if e.args else str(e)) from None
    except OSError as e:
        if not isinstance(e, (FileNotFoundError, PermissionError)):
            raise CLIError(f"{spec}: {e}") from None
        raise


def cmd_record(args):
    from hw.bridge import McapSink, run_bridge
    if not args.out.lower().endswith(".mcap"):
        raise CLIError("--out must end in .mcap")
    spec = args.device if args.device.startswith("emulate:") else f"usb:{args.device}"
    src = _open_source(spec, preset=args.biases)
    meta = {"camera": src.camera_name or "", "serial": src.serial or "", "source": src.describe()}
    sink = McapSink(args.out, src.width, src.height, args.flush, meta)
    status = _Status(not args.no_progress)
    try:
        rep = run_bridge(src, [sink], args.duration, progress=status)
    except KeyboardInterrupt:
        rep = None
    finally:
        status.done()
    if rep is None:
        print(f"interrupted; {args.out} closed")
        return 130
    s = rep["source"]
    print(f"recorded {rep['sinks'][0]['events']:,} events in {rep['seconds']:.2f} s to {args.out}; dropped "
          f"{s.get('dropped_events', 0):,} events / {s.get('dropped_packets', 0):,} packets"
          + (" (camera unplugged)" if s.get("unplugged") else ""))
    return 3 if s.get("unplugged") else 0


def cmd_bridge(args):
    from hw.bridge import open_sink, run_bridge
    src = _open_source(args.source, speed=args.speed, width=args.width, height=args.height)
    sinks = []
    try:
        for spec in args.sinks:
            sinks.append(open_sink(spec, src.width, src.height, {"source": src.describe()}, args.flush,
                                   args.latency, args.batch, args.rate))
    except BaseException:
        src.close()
        for s in sinks:
            s.close()
        raise
    if args.latency and not any(type(s).__name__ == "NetworkSink" for s in sinks):
        src.close()
        raise CLIError("--latency needs a network sink (--to net:MODEL.h5)")
    status = _Status(not args.no_progress)
    try:
        rep = run_bridge(src, sinks, args.duration, args.batch, progress=status)
    except KeyboardInterrupt:
        status.done()
        print("interrupted")
        return 130
    status.done()
    s = rep["source"]
    print(f"{src.describe()}: {rep['events']:,} events in {rep['seconds']:.2f} s; dropped "
          f"{s.get('dropped_events', 0) or 0:,} events / {s.get('dropped_packets', 0) or 0:,} packets")
    for r in rep["sinks"]:
        kind = r.get("sink")
        if kind == "net":
            print(f"net {r['model']}: {r['spikes']:,} output spikes " + json.dumps(r["per_node"])
                  + (f", {r['outside_input']:,} events outside its input" if r["outside_input"] else ""))
            lat = r.get("latency")
            if lat is not None:
                _print_latency(lat, sinks, args)
        elif kind == "mcap":
            print(f"mcap {r['path']}: {r['events']:,} events, {r['flushes']} flushes")
        else:
            print(f"{kind} {r['address']}: {r['events']:,} events in {r['datagrams']:,} datagrams"
                  + (f", {r['send_errors']} send errors" if r["send_errors"] else ""))
    return 0


def _print_latency(lat, sinks, args):
    if not lat.get("samples"):
        print("latency: no output spikes")
        return
    print(f"latency (packet arrival -> output spike), {lat['samples']:,} spikes: median {lat['median_us']:.0f} us, "
          f"p99 {lat['p99_us']:.0f} us, mean {lat['mean_us']:.0f} us, std {lat['std_us']:.0f} us; frame-phase model "
          f"(frame {lat['frame_us']:.0f} us): mu {lat['model_mu_us']:.0f} us, sigma {lat['model_sigma_us']:.0f} us")
    rec = next(s.latency for s in sinks if getattr(s, "latency", None) is not None)
    print(rec.histogram_text())
    if args.latency_png:
        print(f"wrote {rec.plot(args.latency_png)}")
