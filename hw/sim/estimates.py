"""Energy, link-load and latency estimates from counted events and the target's cited constants.

``estimate(mapping, counts, n_steps, n_inferences=1)`` takes what the core simulator counted (spikes,
packets, router traversals, synaptic events, active cores, ticks) - or, without a simulation,
``counts_from_rates`` derives the same counts from measured spike rates - and the constants of
``mapping.target.energy`` (every one cites its source in ``hw/targets``):

- SpiNNaker (SpiNNMachine's energy model): chips x idle power x machine time + active cores x active
  overhead x machine time + router traversals x energy per packet. Machine time is ticks x the machine
  tick (1 ms): a network with a 100 us step that needs 2 ticks per step runs 20x slower than real time
  on a real-time-ticking SpiNNaker, and the energy per second of *input* includes that.
- TrueNorth: synaptic events x 26 pJ (Merolla 2014). No static power is counted (no source read gives it).
- Loihi: synaptic events x 23.6 pJ + neuron updates x 52 pJ + spikes x 1.7 nJ (within tile; Davies 2018).
- DYNAP-CNN / Speck: resting power x time only (Yao 2024); per-event energy is not published there.

What it can claim: an order of magnitude from published per-event and per-chip constants, the relative
cost of two mappings of one network, and which layers and links carry the traffic. What it cannot: the
power of a real board (leakage, I/O, host links, clock and voltage settings, the monitor cores' work and
packet re-injection are not modelled), nor latency on asynchronous chips beyond the tick count.
Latency is the pipeline depth: ticks from an input spike to the last population, x the tick length.
"""
from __future__ import annotations

import numpy as np


def counts_from_rates(mapping, n_steps: int) -> dict:
    """Expected counts over ``n_steps`` network steps from ``mapping.rates`` (spikes per step per neuron)."""
    rates = mapping.rates or {}
    g = mapping.graph
    spikes = 0.0
    syn = 0.0
    from ..mapping.expand import synapses
    for proj in g.projections:
        r = np.asarray(rates.get(proj.src, np.zeros(g.populations[proj.src].size)), np.float64)
        s, _, _, _ = synapses(proj)
        syn += float(r[s].sum()) * n_steps
    for name, p in g.populations.items():
        r = np.asarray(rates.get(name, np.zeros(p.size)), np.float64)
        spikes += float(r.sum()) * n_steps
    packets = spikes
    trav = 0.0
    routing = mapping.routing
    if hasattr(routing, "router_load"):
        trav = float(sum(routing.router_load.values())) * n_steps
    ticks = mapping.schedule.ticks_per_step * n_steps + mapping.schedule.depth_ticks
    return {"spikes": spikes, "packets": packets, "router_traversals": trav, "synaptic_events": syn,
            "ticks": ticks, "active_cores": mapping.n_cores, "cores": mapping.n_cores, "from": "rates"}


def estimate(mapping, counts: dict, n_steps: int, n_inferences: int = 1) -> dict:
    """Energy (J, per inference and per second of input), power, latency (see the module docstring)."""
    t = mapping.target
    e = t.energy
    ticks = counts.get("ticks", mapping.schedule.ticks_per_step * n_steps)
    machine_s = ticks * t.tick_s
    input_s = n_steps * mapping.graph.dt
    parts: dict = {}
    if t.family == "spinnaker":
        parts["idle_chips_J"] = mapping.n_chips * (e.static_w_per_chip or 0.0) * machine_s
        parts["active_cores_J"] = counts.get("active_cores", mapping.n_cores) * (e.active_w_per_core or 0.0) * machine_s
        parts["packets_J"] = counts.get("router_traversals", counts.get("packets", 0)) * (e.j_per_packet_hop or 0.0)
    elif t.family == "truenorth":
        parts["synaptic_events_J"] = counts.get("synaptic_events", 0) * (e.j_per_synaptic_event or 0.0)
    elif t.family == "loihi":
        parts["synaptic_events_J"] = counts.get("synaptic_events", 0) * (e.j_per_synaptic_event or 0.0)
        parts["neuron_updates_J"] = mapping.graph.n_neurons * ticks * (e.j_per_neuron_update or 0.0)
        parts["spikes_J"] = counts.get("spikes", 0) * (e.j_per_spike_local or 0.0)
    else:
        parts["static_J"] = (e.static_w_per_chip or 0.0) * max(machine_s, input_s)
    total = float(sum(parts.values()))
    known = any(v for v in parts.values())
    depth = mapping.schedule.depth_ticks
    return {"energy_J": total if known else None,
            "energy_per_inference_J": total / max(n_inferences, 1) if known else None,
            "energy_uj_per_s": total / input_s * 1e6 if known and input_s > 0 else None,
            "power_W": total / machine_s if known and machine_s > 0 else None,
            "parts_J": parts, "machine_time_s": machine_s, "input_time_s": input_s,
            "slowdown": machine_s / input_s if input_s > 0 else None,
            "latency_ticks": depth, "latency_us": depth * t.tick_s * 1e6,
            "ticks_per_step": mapping.schedule.ticks_per_step,
            "sources": {k: v for k, v in t.sources.items() if k.startswith("energy.") or k == "tick_s"}}


def link_loads(mapping, sim=None, n_steps: int | None = None) -> dict:
    """Packets per network step on every (chip, link) (SpiNNaker) or (core, core) pair (TrueNorth):
    counted by the simulator when ``sim`` is given, else expected from the measured rates."""
    if sim is not None and sim.link_traversals:
        return {k: v / max(sim.n_steps, 1) for k, v in sim.link_traversals.items()}
    return dict(getattr(mapping.routing, "link_load", {}) or {})
