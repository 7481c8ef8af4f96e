"""The description of a neuromorphic chip: one frozen dataclass per target, every number with its source.

A ``Target`` says what a mapping must respect (neurons and axons per core, synapse memory, router
entries, weight and state precision, the tick, the delays, the mesh) and what the estimates may count
on (energy and latency constants). Fields that do not apply to a chip are ``None``. Every number set by
a built-in target names its source in ``sources`` (field -> citation) and in a comment where it is set;
``Target.check_sources()`` enforces that. A user target (TOML or JSON, ``hw.targets.load_target``)
has the same fields; it may start from a built-in one with ``base = "spinnaker1"``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

FAMILIES = ("spinnaker", "truenorth", "loihi", "dynapcnn")
TOPOLOGIES = ("hex_torus", "mesh2d", "layers")


class TargetError(ValueError):
    """A target description is malformed (unknown field, bad value)."""


@dataclass(frozen=True)
class LayerCore:
    """One DYNAP-CNN / Speck layer core: memory sizes in entries (sinabs ``LayerConstraints``)."""

    kernel_memory: int
    neuron_memory: int
    bias_memory: int


@dataclass(frozen=True)
class Energy:
    """Energy and power constants (SI units: joules, watts). ``None``: no source gives it.

    static_w_per_chip:     power of an idle chip (W)
    active_w_per_core:     extra power of a core that runs a neuron program (W)
    j_per_packet_hop:      one spike packet through one router (J)
    j_per_synaptic_event:  one synaptic event (a weight added to a neuron's input) (J)
    j_per_neuron_update:   one neuron state update (J)
    j_per_spike_local:     one spike delivered to a core on the same chip / tile (J)
    j_per_spike_remote:    one spike sent to another chip / tile (J)
    """

    static_w_per_chip: float | None = None
    active_w_per_core: float | None = None
    j_per_packet_hop: float | None = None
    j_per_synaptic_event: float | None = None
    j_per_neuron_update: float | None = None
    j_per_spike_local: float | None = None
    j_per_spike_remote: float | None = None


@dataclass(frozen=True)
class Target:
    """A neuromorphic chip (see the module docstring). All times in seconds."""

    name: str
    family: str                                   # one of FAMILIES
    description: str = ""
    # --- chips and their mesh --------------------------------------------------------------------
    topology: str = "mesh2d"                      # one of TOPOLOGIES
    cores_per_chip: int = 1                       # cores a mapping may use on one chip
    monitor_cores: int | None = None              # cores per chip reserved for the system
    core_grid: tuple[int, int] | None = None      # (width, height) of the core array on a chip (TrueNorth)
    chips_per_board: int | None = None
    links_per_chip: int | None = None
    machine: tuple[int, int] | None = None        # (width, height) in chips; None: as large as needed
    # --- one core ----------------------------------------------------------------------------------
    neurons_per_core: int = 256                   # default neurons (compartments) per core
    max_neurons_per_core: int | None = None       # hard limit (None: = neurons_per_core)
    axons_per_core: int | None = None             # distinct inputs a core can take (fan-in axons)
    fanout_axons_per_core: int | None = None      # distinct outputs a core can drive (Loihi)
    synapse_memory_bits: int | None = None        # synapse memory per core (bits)
    synapse_bits: int | None = None               # bits one synapse takes in that memory
    sdram_bytes_per_chip: int | None = None       # SpiNNaker: SDRAM holding the synaptic matrices
    router_entries: int | None = None             # multicast router table entries per chip
    axon_types: int | None = None                 # TrueNorth: weight classes per axon
    destinations_per_neuron: int | None = None    # TrueNorth: target axons per neuron
    destinations_per_layer: int | None = None     # DYNAP-CNN: destination layers per layer core
    layer_cores: tuple[LayerCore, ...] | None = None
    max_kernel: int | None = None                 # DYNAP-CNN: largest kernel side
    max_channels: int | None = None
    max_input_size: int | None = None             # DYNAP-CNN: largest input feature map side
    max_output_size: int | None = None            # DYNAP-CNN: largest output feature map side
    strides: tuple[int, ...] | None = None
    max_padding: int | None = None
    pool_sizes: tuple[int, ...] | None = None
    # --- numbers -----------------------------------------------------------------------------------
    weight_bits: int = 16                         # magnitude bits (+ sign where weight_signed)
    weight_signed: bool = True
    state_bits: int = 32                          # membrane word
    state_frac_bits: int | None = None            # fixed-point fraction bits of the membrane (s16.15: 15)
    tick_s: float = 1e-3                          # the machine's time step
    min_delay_ticks: int = 1
    max_delay_ticks: int = 16                     # natively supported delay
    max_delay_ext_ticks: int | None = None        # extra delay through delay extensions (SpiNNaker)
    # --- estimates ---------------------------------------------------------------------------------
    energy: Energy = field(default_factory=Energy)
    hop_latency_s: float | None = None            # one router hop
    # --- provenance --------------------------------------------------------------------------------
    sources: dict = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self):
        if self.family not in FAMILIES:
            raise TargetError(f"target {self.name!r}: family must be one of {FAMILIES}, got {self.family!r}")
        if self.topology not in TOPOLOGIES:
            raise TargetError(f"target {self.name!r}: topology must be one of {TOPOLOGIES}, got {self.topology!r}")
        for f in ("cores_per_chip", "neurons_per_core", "weight_bits", "state_bits", "max_delay_ticks"):
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise TargetError(f"target {self.name!r}: {f} must be a positive integer, got {v!r}")
        if not (isinstance(self.tick_s, (int, float)) and self.tick_s > 0):
            raise TargetError(f"target {self.name!r}: tick_s must be > 0 seconds, got {self.tick_s!r}")
        if self.max_neurons_per_core is not None and self.neurons_per_core > self.max_neurons_per_core:
            raise TargetError(f"target {self.name!r}: neurons_per_core {self.neurons_per_core} exceeds the "
                              f"core's limit {self.max_neurons_per_core}")

    # --- derived -----------------------------------------------------------------------------------
    @property
    def neuron_limit(self) -> int:
        return self.max_neurons_per_core or self.neurons_per_core

    @property
    def weight_max(self) -> int:
        """Largest weight magnitude in integer units: ``2^(bits-1) - 1`` for a signed word, ``2^bits - 1``
        where the sign is carried elsewhere (SpiNNaker's excitatory/inhibitory synapse types)."""
        return (1 << (self.weight_bits - 1)) - 1 if self.weight_signed else (1 << self.weight_bits) - 1

    def with_(self, **changes) -> "Target":
        """A copy with ``changes`` (e.g. ``neurons_per_core=128``); the changed fields are marked as user
        settings in ``sources``."""
        known = {f.name for f in dataclasses.fields(self)}
        bad = sorted(set(changes) - known)
        if bad:
            raise TargetError(f"target {self.name!r} has no field(s) {bad}")
        src = dict(self.sources)
        for k in changes:
            if k != "sources":
                src[k] = "user setting"
        changes.setdefault("sources", src)
        return dataclasses.replace(self, **changes)

    def numbers(self) -> dict[str, Any]:
        """Every numeric setting (flat, energy fields as ``energy.<name>``), for reports and checks."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("name", "family", "description", "topology", "sources"):
                continue
            if isinstance(v, Energy):
                for g in dataclasses.fields(v):
                    if getattr(v, g.name) is not None:
                        out[f"energy.{g.name}"] = getattr(v, g.name)
            elif v is not None and not isinstance(v, bool):
                out[f.name] = v
        return out

    def check_sources(self) -> list[str]:
        """Numeric settings without a cited source (empty for the built-in targets)."""
        return [k for k in self.numbers() if not self.sources.get(k)]

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["layer_cores"] = None if self.layer_cores is None else [dataclasses.asdict(c) for c in self.layer_cores]
        return d


def target_from_dict(d: dict, where: str = "target", base: Target | None = None) -> Target:
    """Build a ``Target`` from plain data (a parsed TOML/JSON file); ``where`` names it in errors."""
    d = dict(d)
    known = {f.name for f in dataclasses.fields(Target)}
    energy_known = {f.name for f in dataclasses.fields(Energy)}
    bad = sorted(set(d) - known - {"base"})
    if bad:
        raise TargetError(f"{where}: unknown field(s) {bad}; known: {sorted(known)}")
    d.pop("base", None)
    energy = d.pop("energy", None)
    if energy is not None:
        if not isinstance(energy, dict) or set(energy) - energy_known:
            raise TargetError(f"{where}: energy must be a table with fields {sorted(energy_known)}")
        energy = Energy(**{**(dataclasses.asdict(base.energy) if base else {}), **energy})
        d["energy"] = energy
    if d.get("layer_cores") is not None:
        try:
            d["layer_cores"] = tuple(LayerCore(**c) for c in d["layer_cores"])
        except TypeError as e:
            raise TargetError(f"{where}: layer_cores entries need kernel_memory, neuron_memory, bias_memory ({e})")
    for k in ("core_grid", "machine", "strides", "pool_sizes"):
        if d.get(k) is not None:
            d[k] = tuple(int(x) for x in d[k])
    user_src = dict(d.pop("sources", {}) or {})
    try:
        if base is not None:
            src = dict(base.sources)
            for k in d:
                src[k] = user_src.get(k, f"user target {where}")
            if energy is not None:
                for k, v in dataclasses.asdict(energy).items():
                    if v is not None and getattr(base.energy, k) != v:
                        src[f"energy.{k}"] = user_src.get(f"energy.{k}", f"user target {where}")
            return dataclasses.replace(base, **d, sources=src)
        for req in ("name", "family"):
            if req not in d:
                raise TargetError(f"{where}: missing field {req!r} (or give base = \"spinnaker1\" etc.)")
        t = Target(**d)
        src = {k: user_src.get(k, f"user target {where}") for k in t.numbers()}
        return dataclasses.replace(t, sources=src)
    except TypeError as e:
        raise TargetError(f"{where}: {e}") from None
