"""The NIR agreement matrix of docs/nir.md: every reference graph (``snn.nir_peers.reference_networks``
plus the spiking corner detector) written with ``to_nir(for_simulator=...)`` and run by each simulator's
own NIR reader on the same input spikes, against the clocked engine (method exact; the event engine in
clocked mode gives the same spikes, tests/test_nir_peers.py). Prints one JSON line per (graph, simulator)
and then the markdown table.

    python benchmarks/nir_agreement.py [--steps 100] [--batch 4]
"""
import argparse
import json

from snn import nir_peers as P


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--batch", type=int, default=4)
    args = ap.parse_args()
    nets = P.reference_networks(1e-4)
    from tasks.corners.spiking import build_network
    nets["corner_detector"] = build_network(12, 12)
    table = {}
    for g, net in nets.items():
        dt = net.dt
        x = P.input_spikes(net.input_shape, args.steps, args.batch, 0.2, 0)
        ours = P.run_ours(net, x, dt) if g != "corner_detector" else None
        for sim in P.PEERS:
            row = {"graph": g, "simulator": sim}
            try:
                graph = net.to_nir(for_simulator=sim, dt=dt)
            except Exception as exc:  # noqa: BLE001
                row["not_writable"] = str(exc)
            else:
                try:
                    theirs = P.run_peer(graph, sim, x, dt)
                    row.update(P.agreement(ours, theirs))
                    row["agree_pct_lag1"] = P.agreement(ours, theirs, lag=1)["agree_pct"]
                except Exception as exc:  # noqa: BLE001
                    row["peer_error"] = f"{type(exc).__name__}: {str(exc).splitlines()[0][:120]}"
            print(json.dumps(row), flush=True)
            table[g, sim] = row
    print("\n| graph | " + " | ".join(P.PEERS) + " |")
    print("|---|" + "---|" * len(P.PEERS))
    for g in nets:
        cells = []
        for sim in P.PEERS:
            r = table[g, sim]
            if "not_writable" in r:
                cells.append("not readable")
            elif "peer_error" in r:
                cells.append("import fails")
            else:
                first = "" if r["first_divergence"] is None else f", diverges at step {r['first_divergence']}"
                cells.append(f"{r['agree_pct']:.1f} %{first}")
        print(f"| {g} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
