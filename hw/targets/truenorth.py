"""IBM TrueNorth.

Sources:
- [Merolla2014] P. A. Merolla et al., "A million spiking-neuron integrated circuit with a scalable
  communication network and interface", Science 345:668 (2014), and its supplementary text: 4,096
  neurosynaptic cores; per core 256 axons, a 256 x 256 binary synapse crossbar and 256 neurons; axon
  types index a synaptic weight per neuron; each neuron sends its spikes to one axon; the chip draws
  63 mW on 400 x 240 video at 30 frames per second.
- [Merolla2011] P. Merolla et al., CICC 2011 (the neurosynaptic core): the time-step synchronisation
  "occurs once every millisecond" (1 kHz tick).
- [Cassidy2013] A. S. Cassidy et al., "Cognitive computing building block", IJCNN 2013: the neuron
  model (leak modes, deterministic and stochastic thresholds, reset modes).
- [NeMo] markplagge/NeMo ``src/neuro/tn_neuron.c`` (a TrueNorth simulator written from Cassidy 2013):
  4 weights per neuron (``sigma[4] * S[4]``), one destination axon and delay per neuron, the reset
  table, membrane saturation at +-393,216 (``overUnderflowCheck``).
- [Akopyan2015] F. Akopyan et al., IEEE TCAD 34(10) 2015 (chip design and tool flow): 64 x 64 core
  array, spike packets with (dx, dy) core offsets, target axon and delivery tick.
"""
from __future__ import annotations

from .base import Energy, Target

TRUENORTH = Target(
    name="truenorth",
    family="truenorth",
    description="TrueNorth: 4,096 neurosynaptic cores (64 x 64) per chip; per core 256 axons x 256 neurons "
                "through a binary crossbar, 4 axon types with one signed weight per neuron and type; one "
                "target axon per neuron; integer neurons with linear leak; 1 kHz tick",
    topology="mesh2d",
    cores_per_chip=4096,          # [Merolla2014: 4,096 neurosynaptic cores]
    core_grid=(64, 64),           # [Akopyan2015: 64 x 64 array of cores]
    neurons_per_core=256,         # [Merolla2014: 256 neurons per core]
    max_neurons_per_core=256,     # [Merolla2014]
    axons_per_core=256,           # [Merolla2014: 256 axons per core]
    axon_types=4,                 # [NeMo tn_neuron.c: sigma[4], S[4]; Merolla2014: axon types]
    destinations_per_neuron=1,    # [Merolla2014 / NeMo: one destination axon per neuron]
    weight_bits=9,                # [Cassidy2013: signed 9-bit synaptic weights (NeMo: sigma * S)]
    weight_signed=True,
    state_bits=20,                # [NeMo overUnderflowCheck: membrane saturates at +-393,216 (< 2^19)]
    tick_s=1e-3,                  # [Merolla2011: synchronisation once every millisecond]
    min_delay_ticks=1,            # [Akopyan2015 / Merolla2014 supplement: axonal delays of 1-15 ticks]
    max_delay_ticks=15,           # [Akopyan2015 / Merolla2014 supplement]
    energy=Energy(
        j_per_synaptic_event=26e-12,  # [Merolla2014: 26 pJ per synaptic event]
    ),
    sources={
        "cores_per_chip": "Merolla et al. 2014, Science 345:668: 4,096 neurosynaptic cores",
        "core_grid": "Akopyan et al. 2015, IEEE TCAD 34(10): 64 x 64 core array",
        "neurons_per_core": "Merolla et al. 2014: 256 axons, 256 x 256 crossbar, 256 neurons per core",
        "max_neurons_per_core": "Merolla et al. 2014",
        "axons_per_core": "Merolla et al. 2014",
        "axon_types": "NeMo src/neuro/tn_neuron.c (sigma[4] * S[4] per neuron); Merolla et al. 2014",
        "destinations_per_neuron": "Merolla et al. 2014; NeMo tn_neuron.c (one destAxonID per neuron)",
        "weight_bits": "Cassidy et al. IJCNN 2013 (signed 9-bit weights; NeMo: sigma * S)",
        "state_bits": "NeMo tn_neuron.c overUnderflowCheck: +-393216",
        "tick_s": "Merolla et al. CICC 2011: synchronisation once every millisecond",
        "min_delay_ticks": "Akopyan et al. 2015 / Merolla et al. 2014 supplement: delays 1-15 ticks",
        "max_delay_ticks": "Akopyan et al. 2015 / Merolla et al. 2014 supplement: delays 1-15 ticks",
        "energy.j_per_synaptic_event": "Merolla et al. 2014: 26 pJ per synaptic event",
    },
)

#: membrane saturation of the TrueNorth neuron (NeMo ``overUnderflowCheck``)
MEMBRANE_LIMIT = 393216
