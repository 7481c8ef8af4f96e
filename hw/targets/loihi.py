"""Intel Loihi (first generation).

Sources:
- [Davies2018] M. Davies et al., "Loihi: a neuromorphic manycore processor with on-chip learning",
  IEEE Micro 38(1):82-99 (2018): 128 neuromorphic cores on an asynchronous mesh extended to other chips
  in 4 planar directions; per core 1,024 compartments, 4,096 fan-in and 4,096 fan-out axons; Table 1:
  23.6 pJ per synaptic spike operation, 52 pJ per active neuron update, 1.7 nJ within-tile and 3.5 nJ
  cross-tile spike energy; synaptic delays (6-bit field).
- [CAS2022] IEEE Circuits and Systems Magazine 2022 Q2 (a Loihi summary): "a total of 16MB of synaptic
  memory" over 128 cores = 128 KB = 1 Mbit per core.
The per-core numbers of Davies 2018 are quoted from the paper's text and Table 1 as reproduced in the
literature (we could read its first page and the CAS summary here, not the table itself).
"""
from __future__ import annotations

from .base import Energy, Target

LOIHI = Target(
    name="loihi",
    family="loihi",
    description="Loihi: 128 neuromorphic cores per chip on a 2-D mesh; per core 1,024 compartments, 4,096 "
                "fan-in and 4,096 fan-out axons, 1 Mbit of synapse memory",
    topology="mesh2d",
    cores_per_chip=128,               # [Davies2018: 128 neuromorphic cores]
    neurons_per_core=1024,            # [Davies2018: 1,024 compartments per core]
    max_neurons_per_core=1024,        # [Davies2018]
    axons_per_core=4096,              # [Davies2018: 4,096 fan-in axons]
    fanout_axons_per_core=4096,       # [Davies2018: 4,096 fan-out axons]
    synapse_memory_bits=1 << 20,      # [CAS2022: 16 MB over 128 cores = 128 KB = 1 Mbit]
    synapse_bits=16,                  # modelling assumption: 8-bit weight + delay/index overhead
    weight_bits=8,                    # modelling assumption (Davies2018: 1-9 bit weights); 8 used
    weight_signed=True,
    state_bits=24,                    # modelling assumption (compartment state word)
    tick_s=1e-3,                      # modelling assumption: one algorithmic time step per ms
    min_delay_ticks=1,
    max_delay_ticks=62,               # [Davies2018: 6-bit synaptic delay field]
    energy=Energy(
        j_per_synaptic_event=23.6e-12,    # [Davies2018 Table 1: synaptic spike op]
        j_per_neuron_update=52e-12,       # [Davies2018 Table 1: neuron update (active)]
        j_per_spike_local=1.7e-9,         # [Davies2018 Table 1: within-tile spike energy]
        j_per_spike_remote=3.5e-9,        # [Davies2018 Table 1: cross-tile spike energy]
    ),
    sources={
        "cores_per_chip": "Davies et al. 2018, IEEE Micro 38(1): 128 neuromorphic cores",
        "neurons_per_core": "Davies et al. 2018: 1,024 compartments per core",
        "max_neurons_per_core": "Davies et al. 2018",
        "axons_per_core": "Davies et al. 2018: 4,096 fan-in axons per core",
        "fanout_axons_per_core": "Davies et al. 2018: 4,096 fan-out axons per core",
        "synapse_memory_bits": "IEEE CAS Magazine 2022 Q2: 16 MB synaptic memory / 128 cores",
        "synapse_bits": "modelling assumption (8-bit weight plus overhead)",
        "weight_bits": "modelling assumption (Davies et al. 2018: 1-9 bit weights)",
        "state_bits": "modelling assumption",
        "tick_s": "modelling assumption (Loihi's time step is algorithmic, not fixed)",
        "min_delay_ticks": "Davies et al. 2018 (delays counted in time steps)",
        "max_delay_ticks": "Davies et al. 2018 (6-bit delay field)",
        "energy.j_per_synaptic_event": "Davies et al. 2018, Table 1: 23.6 pJ per synaptic spike op",
        "energy.j_per_neuron_update": "Davies et al. 2018, Table 1: 52 pJ per neuron update (active)",
        "energy.j_per_spike_local": "Davies et al. 2018, Table 1: 1.7 nJ within-tile spike",
        "energy.j_per_spike_remote": "Davies et al. 2018, Table 1: 3.5 nJ cross-tile spike",
    },
)
