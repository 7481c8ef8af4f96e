"""``snn nir check``: run a NIR graph in both engines and in other simulators, print the spike agreement."""
from __future__ import annotations

import json

from . import CLIError
from ._args import positive_duration

def register(subparsers):
    p = subparsers.add_parser("nir", help="NIR graphs: check a graph against other simulators",
                              description="NIR interoperability (docs/nir.md).")
    sub = p.add_subparsers(dest="nir_command", metavar="SUBCOMMAND")
    sub.required = True
    c = sub.add_parser("check", help="run GRAPH in our engines and in other NIR simulators; print the agreement",
                       description="Read GRAPH (a NIR HDF5 file) with its NIR meaning, run it in the clocked and "
                                   "the event engine and, through to_nir(for_simulator=...), in each simulator "
                                   "of --against, on the same input spikes; print spike agreement % and the "
                                   "first step at which the spikes differ.")
    c.add_argument("graph", help="NIR file (nir.write)")
    c.add_argument("--against", default="all", help="snntorch, norse, sinabs, rockpool, spyx, a comma-separated "
                                                   "list, or all (default)")
    c.add_argument("--dt", type=positive_duration, default=1e-4, help="time step (s; 100us, 0.1ms accepted; default 1e-4)")
    c.add_argument("--method", default="exact", choices=("exact", "euler"), help="our integration (default exact)")
    c.add_argument("--input", help=".npy input [T, B, *shape] or [T, *shape] (spike counts); default random")
    c.add_argument("--steps", type=int, default=100, help="random input: steps (default 100)")
    c.add_argument("--batch", type=int, default=4, help="random input: samples (default 4)")
    c.add_argument("--rate", type=float, default=0.2, help="random input: spike probability per step (default 0.2)")
    c.add_argument("--seed", type=int, default=0, help="random input: seed (default 0)")
    c.add_argument("--json", action="store_true", help="print JSON lines instead of the table")
    c.set_defaults(func=run_check)


def _load_input(path, shape):
    import numpy as np

    x = np.load(path)
    if x.ndim == len(shape) + 1:
        x = x[:, None]
    if x.ndim != len(shape) + 2 or tuple(x.shape[2:]) != tuple(shape):
        raise CLIError(f"{path}: input shape {x.shape} is not [T, B, *{tuple(shape)}] or [T, *{tuple(shape)}]")
    return x.astype(np.float32)


def run_check(args):
    from pathlib import Path

    import nir

    from snn import GraphError, nir_peers

    peers = nir_peers.PEERS if args.against == "all" else tuple(s.strip() for s in args.against.split(","))
    bad = [s for s in peers if s not in nir_peers.PEERS]
    if bad:
        raise CLIError(f"--against: unknown simulator {bad[0]!r} (one of {', '.join(nir_peers.PEERS)}, all)")
    if args.steps < 1 or args.batch < 1 or not 0 <= args.rate <= 1:
        raise CLIError("--steps and --batch must be >= 1 and --rate in [0, 1]")
    dt = args.dt
    path = Path(args.graph)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        graph = nir.read(path, type_check=False)
    except Exception as exc:  # noqa: BLE001 (h5py / nir raise many kinds)
        raise CLIError(f"{path}: not a NIR graph ({type(exc).__name__}: {exc})") from None
    try:
        shape = nir_peers.graph_input_shape(graph)
        x = _load_input(args.input, shape) if args.input else None
        rows = nir_peers.check(graph, peers, x=x, dt=dt, method=args.method, steps=args.steps, batch=args.batch,
                               p=args.rate, seed=args.seed)
    except GraphError as exc:
        raise CLIError(f"{path}: {exc}") from None
    if args.json:
        for row in rows:
            print(json.dumps(row))
        return 0
    print(f"{path.name}: input {shape}, dt {dt:g} s, method {args.method}")
    print(f"{'simulator':10s} {'engine':8s} {'agree %':>8s} {'first diff':>10s} {'ours':>7s} {'theirs':>7s}")
    for r in rows:
        if "error" in r:
            print(f"{r['simulator']:10s} {'-':8s} {'-':>8s} {'-':>10s} {'-':>7s} {'-':>7s}  {r['error']}")
        else:
            first = "-" if r["first_divergence"] is None else f"step {r['first_divergence']}"
            print(f"{r['simulator']:10s} {r['engine']:8s} {r['agree_pct']:8.1f} {first:>10s} "
                  f"{r['spikes_ours']:7d} {r['spikes_theirs']:7d}")
    return 0
