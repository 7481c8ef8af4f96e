"""Decode throughput of the Prophesee readers (EVT 2.0, EVT 3.0, DAT) against expelliarmus on the same files,
and peak memory while streaming a big EVT 3.0 file.

Two paths are measured: ``encoders.read(path)`` (what a user calls: ``read_*`` rows, on the shared real
recordings and on the synthetic files) and the reader's block decoder alone (``decode_*`` rows). The peer is
``expelliarmus.Wizard(encoding=...).read(path)``, in the same process, runs interleaved.

The shared recordings are small, so the inputs are synthetic files written with this project's writers into
a temporary folder (time-ordered events at about 10 Mev/s over a 1280x720 sensor, with row bursts so that
EVT 3.0 uses its vector words as a real sensor does). One core, after a JIT warm-up, median of 5 runs
interleaved with the peer's; wall and CPU time (``cpu_speedup_vs_expelliarmus``: steadier on a shared
machine). ``read_*_no_reuse`` rows repeat ``read_*`` with the reuse of output arrays between reads turned
off (``encoders.formats.base.EVENT_BUFFERS``): what a single read in a fresh process pays for first-touch page
faults of its output. Prints one JSON object per line.

    python benchmarks/bench_io_prophesee.py [--events 5000000] [--repeats 5] [--rss-events 0]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from encoders.events import make_events
from encoders.formats.prophesee import DatReader, DatWriter, RawReader, RawWriter


def synthetic_events(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.exponential(0.1, n)).astype(np.int64)          # ~10 Mev/s
    x = rng.integers(0, 1280, n)
    y = rng.integers(0, 720, n)
    p = rng.integers(0, 2, n)
    # a third of the events in row bursts of 8 neighbours sharing time, row and polarity
    b = np.arange(0, n - 8, 24)
    for k in range(1, 8):
        t[b + k] = t[b]
        y[b + k] = y[b]
        p[b + k] = p[b]
        x[b + k] = np.minimum(x[b] + k, 1279)
    t = np.maximum.accumulate(t)
    return make_events(t, x, y, p)


def write(path, ev, writer, **kw):
    with writer(path, 1280, 720, **kw) as w:
        for i in range(0, len(ev), 1 << 20):
            w.write_events(ev[i:i + (1 << 20)])


def median_times(fns, repeats=5):
    """Median wall time and median CPU time (``time.process_time``: less sensitive to other processes on a
    shared machine) of each function, runs interleaved (ours, peer, ours, ...) so that both see the same
    machine load; each is warmed up first (JIT compile / page cache). Each function's last result stays alive
    until its next call replaces it, as in a loop ``rec = read(f)`` over a dataset's files (so the allocator
    treats both sides alike). A function returns (events, result). Returns [(wall s, cpu s, events)]."""
    held = [fn() for fn in fns]
    counts = [h[0] for h in held]
    wall = [[] for _ in fns]
    cpu = [[] for _ in fns]
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            c0 = time.process_time()
            t0 = time.perf_counter()
            held[k] = fn()
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
    return [(float(np.median(w)), float(np.median(c)), n) for w, c, n in zip(wall, cpu, counts)]


def user_read(path):
    import encoders

    def run():
        rec = encoders.read(path)
        return len(rec), rec
    return run


REAL = [("prophesee/evt2_gen3.raw", "evt2"), ("prophesee/evt3_gen41.raw", "evt3"),
        ("prophesee/evt3_small.raw", "evt3"), ("prophesee/ncars_td.dat", "dat")]


def real_files(have_peer, repeats):
    """encoders.read against expelliarmus on each shared Prophesee recording (more repeats: they are small)."""
    data = os.environ.get("MAHOWALD_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data"))
    for rel, enc in REAL:
        path = os.path.join(data, rel)
        if not os.path.exists(path):
            print(json.dumps({"name": f"read_real_{os.path.basename(rel)}", "skipped": "shared data not found"}))
            continue
        fns = [user_read(path)] + ([expelliarmus_reader(enc, path)] if have_peer else [])
        res = median_times(fns, repeats)
        sec, cpu, n = res[0]
        row = {"name": f"read_real_{os.path.basename(rel)}", "call": "encoders.read", "events": n,
               "file_kb": round(os.path.getsize(path) / 1024, 1), "events_per_s": round(n / sec),
               "seconds": round(sec, 6), "cpu_seconds": round(cpu, 6)}
        if len(res) > 1:
            psec, pcpu, pn = res[1]
            row.update(expelliarmus_seconds=round(psec, 6), expelliarmus_events=pn,
                       speedup_vs_expelliarmus=round(psec / sec, 2), cpu_speedup_vs_expelliarmus=round(pcpu / cpu, 2))
        print(json.dumps(row), flush=True)


def ours(reader_cls, path):
    def run():
        return sum(len(b) for b in reader_cls(path).blocks()), None
    return run


def expelliarmus_reader(encoding, path):
    from expelliarmus import Wizard

    def run():
        arr = Wizard(encoding=encoding).read(path)
        return len(arr), arr
    return run


RSS_SCRIPT = """
import sys
from encoders.formats.prophesee import RawReader
n = sum(len(b) for b in RawReader(sys.argv[1]).blocks())
# VmHWM (peak resident set) starts afresh at exec; ru_maxrss would include the parent's peak
hwm = [line for line in open("/proc/self/status") if line.startswith("VmHWM")][0].split()[1]
print(n, int(hwm) // 1024)
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--events", type=int, default=5_000_000)
    ap.add_argument("--rss-events", type=int, default=40_000_000, help="0: skip the peak-memory run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--real-repeats", type=int, default=41, help="repeats on the (small) shared recordings")
    args = ap.parse_args()
    try:
        import expelliarmus  # noqa: F401
        have_peer = True
    except ImportError:
        have_peer = False
    real_files(have_peer, args.real_repeats)
    ev = synthetic_events(args.events)
    with tempfile.TemporaryDirectory() as tmp:
        cases = [("evt3", "big_evt3.raw", RawWriter, {"evt": "3.0"}, RawReader, "evt3"),
                 ("evt2", "big_evt2.raw", RawWriter, {"evt": "2.0"}, RawReader, "evt2"),
                 ("evt21", "big_evt21.raw", RawWriter, {"evt": "2.1"}, RawReader, None),  # no peer reads 2.1
                 ("dat", "big.dat", DatWriter, {}, DatReader, "dat")]
        for enc, name, writer, kw, reader, peer in cases:
            path = os.path.join(tmp, name)
            write(path, ev, writer, **kw)
            fns = [user_read(path)] + ([expelliarmus_reader(peer, path)] if have_peer and peer else [])
            res = median_times(fns, args.repeats)
            sec, cpu, n = res[0]
            row = {"name": f"read_{enc}", "call": "encoders.read", "events": n, "events_per_s": round(n / sec),
                   "seconds": round(sec, 4), "cpu_seconds": round(cpu, 4)}
            if len(res) > 1:
                psec, pcpu, pn = res[1]
                row.update(expelliarmus_events_per_s=round(pn / psec), speedup_vs_expelliarmus=round(psec / sec, 2),
                           cpu_speedup_vs_expelliarmus=round(pcpu / cpu, 2))
            print(json.dumps(row), flush=True)
            if have_peer and peer:   # the same without reusing output memory (a one-shot read pays first touch)
                from encoders.formats.base import EVENT_BUFFERS
                keep = EVENT_BUFFERS.keep
                EVENT_BUFFERS.configure(keep=0)
                res = median_times([user_read(path), expelliarmus_reader(peer, path)], args.repeats)
                EVENT_BUFFERS.configure(keep=keep)
                (sec, cpu, n), (psec, pcpu, _) = res
                print(json.dumps({"name": f"read_{enc}_no_reuse", "call": "encoders.read, EVENT_BUFFERS off",
                                  "events": n, "seconds": round(sec, 4), "cpu_seconds": round(cpu, 4),
                                  "speedup_vs_expelliarmus": round(psec / sec, 2),
                                  "cpu_speedup_vs_expelliarmus": round(pcpu / cpu, 2)}), flush=True)
            fns = [ours(reader, path)] + ([expelliarmus_reader(peer, path)] if have_peer and peer else [])
            res = median_times(fns, args.repeats)
            sec, cpu, n = res[0]
            row = {"name": f"decode_{enc}", "events": n, "file_mb": round(os.path.getsize(path) / 2 ** 20, 1),
                   "events_per_s": round(n / sec), "seconds": round(sec, 4), "cpu_seconds": round(cpu, 4)}
            if len(res) > 1:
                psec, pcpu, pn = res[1]
                row.update(expelliarmus_events_per_s=round(pn / psec), expelliarmus_events=pn,
                           expelliarmus_cpu_seconds=round(pcpu, 4), speedup_vs_expelliarmus=round(psec / sec, 2),
                           cpu_speedup_vs_expelliarmus=round(pcpu / cpu, 2))
            print(json.dumps(row), flush=True)
            os.remove(path)
        if not args.rss_events:
            return
        # peak RSS while streaming a big file, in a fresh process so nothing else is counted
        path = os.path.join(tmp, "huge_evt3.raw")
        last = 0
        with RawWriter(path, 1280, 720) as w:
            for i in range(0, args.rss_events, 1 << 21):
                chunk = synthetic_events(min(1 << 21, args.rss_events - i), seed=i)
                chunk["t"] += last
                w.write_events(chunk)
                last = int(chunk["t"][-1])
        out = subprocess.run([sys.executable, "-c", RSS_SCRIPT, path], capture_output=True, text=True,
                             check=True).stdout.split()
        print(json.dumps({"name": "stream_evt3_peak_rss", "events": int(out[0]),
                          "file_mb": round(os.path.getsize(path) / 2 ** 20, 1), "peak_rss_mb": int(out[1]),
                          "limit_mb": 300}), flush=True)


if __name__ == "__main__":
    main()
