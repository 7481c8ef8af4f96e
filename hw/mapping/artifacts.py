"""Stage 7, artifacts: the mapping as JSON, the quantised network as NIR, a report with pictures.

``write_artifacts(mapping, out_dir, comparison=None, estimates=None)`` writes (each file atomically):

- ``mapping.json``: target (with the sources of its numbers), summary, schedule (ticks per step, stage of
  each layer, delays in ticks), layers (model, scale, cores, core size, binding limit), cores (layer,
  neurons, chip and core on the chip, key), SpiNNaker routing tables per chip (before and after
  compression, entries as ``[key, mask, routes, sources]``), quantisation report, notes;
- ``params.npz``: per-layer integer neuron parameters and per-projection integer weights; TrueNorth
  neuron targets (core, axon, delay, dx, dy);
- ``quantised.nir``: the network with the weights the hardware realises (``quantise.dequantised``);
- ``report.md`` and ``placement.png``, ``link_load.png``, ``utilisation.png``.

``summary_json(...)`` is what ``snn map --json`` prints.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .route import SpinnakerRouting, TrueNorthRouting


def _atomic_write(path: Path, data: bytes):
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


def mapping_dict(mapping) -> dict:
    g, f, q, pl, r = mapping.graph, mapping.fit, mapping.qnet, mapping.placement, mapping.routing
    layers = []
    for name, pop in g.populations.items():
        pf = f.pops[name]
        qp = q.pops[name]
        layers.append({"name": name, "kind": pop.kind, "shape": list(pop.shape), "neurons": pop.size,
                       "model": qp.model, "scale": qp.scale, "exact": qp.exact, "notes": qp.notes,
                       "cores": pf.n_cores, "capacity": pf.capacity, "bound": pf.bound,
                       "splitters": int((pf.copies - 1).sum()) if pf.copies is not None else 0,
                       "layer_core": pf.layer_core, "stage_ticks": mapping.schedule.stage[name]})
    cores = []
    for k, name, nrn in f.cores():
        c = {"id": k, "layer": name, "neurons": int(nrn.size), "first_neuron": int(nrn.min()) if nrn.size else None,
             "chip": [int(v) for v in pl.core_xy[k]] if mapping.target.family != "truenorth" else
             [int(pl.core_xy[k, 0] // mapping.target.core_grid[0]), int(pl.core_xy[k, 1] // mapping.target.core_grid[1])],
             "core": int(pl.core_slot[k])}
        if mapping.target.family == "truenorth":
            c["grid_xy"] = [int(v) for v in pl.core_xy[k]]
        if isinstance(r, SpinnakerRouting):
            c["key"] = int(r.core_key[k])
        cores.append(c)
    out = {"format": "mahowald-hw-mapping", "version": 1, "target": mapping.target.to_dict(),
           "summary": mapping.summary(),
           "schedule": {"ticks_per_step": mapping.schedule.ticks_per_step, "stage": mapping.schedule.stage,
                        "delay_ticks": mapping.schedule.delay_ticks},
           "layers": layers, "cores": cores, "quantisation": q.report_rows(), "notes": mapping.notes,
           "timings_s": mapping.timings}
    if isinstance(r, SpinnakerRouting):
        out["routing"] = {"key_bits": r.key_bits, "router_entries": r.router_entries, "tables": [
            {"chip": list(t.chip), "entries": len(r.tables[c]), "compressed_entries": len(r.compressed[c]),
             "table": [[k, m, rt, s] for k, m, rt, s in r.compressed[c].entries()]}
            for c, t in sorted(r.tables.items())], "verify_failures": r.verify_failures}
    if isinstance(r, TrueNorthRouting):
        out["routing"] = {"targets": r.n_targets, "max_axons_per_core": int(r.axons_per_core.max())
                          if r.axons_per_core.size else 0, "targets_file": "params.npz (tn_*)"}
    return out


def _params_npz(mapping, path: Path):
    arrays = {}
    for name, qp in mapping.qnet.pops.items():
        for k, v in qp.params.items():
            arrays[f"pop/{name}/{k}"] = np.asarray(v)
    for name, qj in mapping.qnet.projs.items():
        arrays[f"proj/{name}/q"] = qj.q
        if qj.types is not None:
            arrays[f"proj/{name}/types"] = qj.types
    r = mapping.routing
    if isinstance(r, TrueNorthRouting):
        for k in ("src_pop", "src_neuron", "src_core", "dst_core", "axon", "delay", "dx", "dy"):
            arrays[f"tn_{k}"] = getattr(r, k)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **{k.replace("/", "|"): v for k, v in arrays.items()})
    os.replace(tmp, path)


def write_quantised_nir(mapping, path: Path):
    import nir

    import snn
    from .quantise import dequantised
    net = mapping.net if isinstance(mapping.net, snn.Network) else snn.from_nir(mapping.net, dt=mapping.graph.dt)
    qnet, replaced = dequantised(mapping.graph, mapping.qnet, net)
    graph = qnet.to_nir(strict=False)
    tmp = path.with_name(path.name + ".tmp")
    nir.write(tmp, graph)
    os.replace(tmp, path)
    return replaced


def _fmt(v, nd=3):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}g}"
    return str(v)


def report_md(mapping, comparison=None, estimates=None, pictures=()) -> str:
    s = mapping.summary()
    t = mapping.target
    L = [f"# Mapping onto {t.name}", "", t.description, ""]
    L += ["| quantity | value |", "|---|---|"]
    for k in ("neurons", "synapses", "cores", "chips", "ticks_per_step", "splitters", "delay_extension_cores",
              "max_router_entries", "max_router_entries_uncompressed", "router_entries", "max_axons_per_core",
              "fits", "lossless"):
        if k in s:
            L.append(f"| {k} | {_fmt(s[k])} |")
    if comparison is not None:
        L.append(f"| spike agreement with the float model (Jaccard, %) | {comparison['agreement_pct']:.3f} |")
        L.append(f"| exact | {comparison['exact']} |")
    L += ["", "## Layers", "", "| layer | kind | neurons | hardware model | scale | cores | core size | bound by | "
          "splitters | stage (tick) | exact |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, pop in mapping.graph.populations.items():
        pf, qp = mapping.fit.pops[name], mapping.qnet.pops[name]
        spl = int((pf.copies - 1).sum()) if pf.copies is not None else 0
        L.append(f"| {name} | {pop.kind} | {pop.size} | {qp.model} | {_fmt(qp.scale)} | {pf.n_cores} | {pf.capacity} "
                 f"| {pf.bound} | {spl} | {mapping.schedule.stage[name]} | {qp.exact} |")
    L += ["", "## Quantisation", "", "Errors are relative to the destination's threshold.", "",
          "| projection | weights | max error | rms error | clipped | zeroed | exact | delay (ticks) |",
          "|---|---|---|---|---|---|---|---|"]
    for row in mapping.qnet.report_rows():
        d = mapping.schedule.delay_ticks[row["projection"]]
        L.append(f"| {row['projection']} | {row['weights']} | {_fmt(row['max_err_rel_threshold'])} | "
                 f"{_fmt(row['rms_err_rel_threshold'])} | {row['clipped']} | {row['zeroed']} | {row['exact']} | "
                 f"{d[0] if d[0] == d[1] else f'{d[0]}-{d[1]}'} |")
    if comparison is not None:
        L += ["", "## Core simulation against the float model", "",
              "| layer | float spikes | hardware spikes | agreement % |", "|---|---|---|---|"]
        for name, row in comparison["per_population"].items():
            if "agreement_pct" in row:
                L.append(f"| {name} | {row['float_spikes']} | {row['hw_spikes']} | {row['agreement_pct']:.3f} |")
        c = comparison["hw"].counts
        L += ["", "Counted: " + ", ".join(f"{k} {v}" for k, v in c.items()), ""]
    if estimates is not None:
        L += ["", "## Estimates", "", "| quantity | value |", "|---|---|"]
        for k in ("energy_J", "energy_per_inference_J", "energy_uj_per_s", "power_W", "machine_time_s",
                  "input_time_s", "slowdown", "latency_ticks", "latency_us"):
            L.append(f"| {k} | {_fmt(estimates.get(k))} |")
        for k, v in estimates.get("parts_J", {}).items():
            L.append(f"| {k} | {_fmt(v)} |")
        L += ["", "Constants and their sources:", ""]
        for k, v in estimates.get("sources", {}).items():
            L.append(f"- `{k}`: {v}")
        L += ["", "These are estimates from published constants and counted events (see docs/hardware.md for "
              "what they can and cannot claim)."]
    L += ["", "## Target numbers and their sources", ""]
    for k, v in t.numbers().items():
        L.append(f"- `{k}` = {v}: {t.sources.get(k, 'no source')}")
    if mapping.notes:
        L += ["", "## Notes", ""] + [f"- {n}" for n in mapping.notes]
    for name, qp in mapping.qnet.pops.items():
        for n in qp.notes:
            L.append(f"- {name}: {n}")
    if pictures:
        L += ["", "## Pictures", ""] + [f"![{p}]({p})" for p in pictures]
    timings = ", ".join(f"{k} {v:.2f}" for k, v in mapping.timings.items())
    L += ["", f"Stage times (s): {timings}", ""]
    return "\n".join(L)


def write_artifacts(mapping, out_dir, comparison=None, estimates=None, pictures: bool = True) -> dict:
    """Write everything (see the module docstring); returns {kind: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    d = mapping_dict(mapping)
    if comparison is not None:
        d["simulation"] = {"agreement_pct": comparison["agreement_pct"], "exact": comparison["exact"],
                           "per_population": comparison["per_population"], "counts": comparison["hw"].counts}
    if estimates is not None:
        d["estimates"] = estimates
    _atomic_write(out / "mapping.json", json.dumps(_jsonable(d), indent=1).encode())
    paths["json"] = out / "mapping.json"
    _params_npz(mapping, out / "params.npz")
    paths["params"] = out / "params.npz"
    replaced = write_quantised_nir(mapping, out / "quantised.nir")
    paths["nir"] = out / "quantised.nir"
    pics = []
    if pictures:
        from .. import plots
        from ..sim.estimates import link_loads
        plots.placement_png(mapping, out / "placement.png")
        loads = link_loads(mapping, comparison["hw"] if comparison is not None else None)
        plots.link_load_png(mapping, loads, out / "link_load.png")
        plots.utilisation_png(mapping, out / "utilisation.png")
        pics = ["placement.png", "link_load.png", "utilisation.png"]
        for p in pics:
            paths[p.split(".")[0]] = out / p
    folded = [p.name for p in mapping.graph.projections if len(p.path) > 1 or p.kind not in ("conv", "dense")]
    if folded:
        mapping.notes.append(f"quantised.nir keeps the float weights of folded / identity projections {folded[:6]}"
                             f"{'...' if len(folded) > 6 else ''}; their integers are in params.npz")
    _atomic_write(out / "report.md", report_md(mapping, comparison, estimates, pics).encode())
    paths["report"] = out / "report.md"
    paths["replaced"] = replaced
    return paths


def summary_json(mapping, comparison=None, estimates=None) -> dict:
    s = mapping.summary()
    return {"target": s["target"], "cores": s["cores"], "chips": s["chips"],
            "max_router_entries": s["max_router_entries"],
            "energy_uj_per_s": None if estimates is None else estimates.get("energy_uj_per_s"),
            "spike_agreement_pct": None if comparison is None else comparison["agreement_pct"],
            "fits": s["fits"]}
