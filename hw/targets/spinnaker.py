"""SpiNNaker 1 and SpiNNaker 2 (University of Manchester / TU Dresden).

Sources (read for this module; commits are those of the copies read):
- [SpiNNMachine] SpiNNakerManchester/SpiNNMachine @ fe5a06a2, ``spinn_machine/version/version_spin1.py``,
  ``version_spin2.py``, ``version_5.py`` (the toolchain's own machine description and energy model).
- [sPyNNaker] SpiNNakerManchester/sPyNNaker: ``spynnaker/pyNN/utilities/constants.py``
  (``MAX_SUPPORTED_DELAY_TICS = 16``, ``MAX_DELAY_BLOCKS = 16``, ``MAX_TIMER_TICS_SUPPORTED_PER_BLOCK = 16``,
  ``POP_TABLE_MAX_ROW_LENGTH = 256``), ``spynnaker/pyNN/models/neuron/abstract_pynn_neuron_model.py``
  (``DEFAULT_MAX_ATOMS_PER_CORE = POP_TABLE_MAX_ROW_LENGTH``), ``neural_modelling/src/neuron/synapse_row.h``
  (``SYNAPSE_WEIGHT_BITS 16``), ``synapse_types_delta_impl.h`` (excitatory / inhibitory synapse types),
  ``neuron_model_lif_impl.h`` (REAL = s16.15 ``accum`` state).
- [rig] project-rig/rig @ 3a3e053d, ``rig/routing_table/entries.py`` (``Routes``: 6 links, then 18 cores).
- [vanAlbada2018] S. J. van Albada et al., Front. Neurosci. 12:291 (2018): "Real-time performance is
  achieved with 1 ms integration time steps".
- [Navaridas2009] J. Navaridas et al., "Understanding the interconnection network of SpiNNaker", ICS 2009:
  chips "interconnected using a two-dimensional toroidal triangular mesh".
"""
from __future__ import annotations

from .base import Energy, Target

_SM1 = "SpiNNMachine spinn_machine/version/version_spin1.py @ fe5a06a2"
_SM2 = "SpiNNMachine spinn_machine/version/version_spin2.py @ fe5a06a2"
_SPY_CONST = "sPyNNaker spynnaker/pyNN/utilities/constants.py"

SPINNAKER1 = Target(
    name="spinnaker1",
    family="spinnaker",
    description="SpiNNaker 1: 18 ARM968 cores per chip (one the monitor), multicast key/mask routers, "
                "chips on a hexagonal (triangular) torus with 6 links each; sPyNNaker's fixed-point LIF",
    topology="hex_torus",
    cores_per_chip=17,            # 18 cores per chip minus 1 SCAMP monitor [SpiNNMachine version_spin1: 18, n_scamp_cores 1]
    monitor_cores=1,              # [SpiNNMachine version_spin1.n_scamp_cores = 1]
    chips_per_board=48,           # [SpiNNMachine version_5.py: "Spin1 48 Chip" boards]
    links_per_chip=6,             # [rig Routes: east, north_east, north, west, south_west, south]
    neurons_per_core=256,         # [sPyNNaker DEFAULT_MAX_ATOMS_PER_CORE = POP_TABLE_MAX_ROW_LENGTH = 256]
    sdram_bytes_per_chip=123469792,  # [SpiNNMachine version_spin1: max_sdram_per_chip=123469792]
    router_entries=1023,          # [SpiNNMachine version_spin1.n_router_entries = 1023]
    weight_bits=16,               # [sPyNNaker synapse_row.h SYNAPSE_WEIGHT_BITS 16; sign = synapse type]
    weight_signed=False,
    state_bits=32,                # [sPyNNaker: REAL is accum, s16.15 in a 32-bit word]
    state_frac_bits=15,           # [sPyNNaker: s16.15]
    tick_s=1e-3,                  # [vanAlbada2018: 1 ms integration time steps for real time]
    min_delay_ticks=1,            # [sPyNNaker constants.MIN_SUPPORTED_DELAY = 1]
    max_delay_ticks=16,           # [sPyNNaker constants.MAX_SUPPORTED_DELAY_TICS = 16]
    max_delay_ext_ticks=256,      # [sPyNNaker MAX_DELAY_BLOCKS 16 x MAX_TIMER_TICS_SUPPORTED_PER_BLOCK 16]
    energy=Energy(
        static_w_per_chip=0.35,   # [SpiNNMachine version_spin1.WATTS_PER_IDLE_CHIP]
        active_w_per_core=0.034,  # [SpiNNMachine version_spin1.WATTS_PER_CORE_ACTIVE_OVERHEAD]
        j_per_packet_hop=1e-9,    # [SpiNNMachine version_spin1.JOULES_PER_PACKET: 25 pJ/bit x 40 bits, Painkras et al. 2013]
    ),
    sources={
        "cores_per_chip": _SM1 + ": max_cores_per_chip=18, n_scamp_cores=1",
        "monitor_cores": _SM1 + ": n_scamp_cores=1",
        "chips_per_board": "SpiNNMachine spinn_machine/version/version_5.py: 48-chip boards",
        "links_per_chip": "rig rig/routing_table/entries.py Routes (6 links); Navaridas et al. ICS 2009 (triangular torus)",
        "neurons_per_core": "sPyNNaker abstract_pynn_neuron_model.py DEFAULT_MAX_ATOMS_PER_CORE = 256",
        "sdram_bytes_per_chip": _SM1 + ": max_sdram_per_chip=123469792",
        "router_entries": _SM1 + ": n_router_entries = 1023",
        "weight_bits": "sPyNNaker neural_modelling/src/neuron/synapse_row.h: SYNAPSE_WEIGHT_BITS 16",
        "state_bits": "sPyNNaker neuron_model_lif_impl.h: REAL (accum, s16.15)",
        "state_frac_bits": "sPyNNaker: accum = s16.15",
        "tick_s": "van Albada et al. 2018, Front. Neurosci. 12:291 (1 ms time steps in real time)",
        "min_delay_ticks": _SPY_CONST + ": MIN_SUPPORTED_DELAY = 1",
        "max_delay_ticks": _SPY_CONST + ": MAX_SUPPORTED_DELAY_TICS = 16",
        "max_delay_ext_ticks": _SPY_CONST + ": MAX_DELAY_BLOCKS = 16 x MAX_TIMER_TICS_SUPPORTED_PER_BLOCK = 16",
        "energy.static_w_per_chip": _SM1 + ": WATTS_PER_IDLE_CHIP = 0.35 (16.82 W idle 48-chip board)",
        "energy.active_w_per_core": _SM1 + ": WATTS_PER_CORE_ACTIVE_OVERHEAD = 0.034 (27.5 W over 806 cores)",
        "energy.j_per_packet_hop": _SM1 + ": JOULES_PER_PACKET = 25 pJ/bit x 40 bits (Painkras et al. 2013)",
    },
)

SPINNAKER2 = Target(
    name="spinnaker2",
    family="spinnaker",
    description="SpiNNaker 2: 152 ARM Cortex-M4F processing elements per chip in quads, 16,384-entry "
                "router; int8 MAC accelerators. Energy constants are not given by the toolchain "
                "(SpiNNMachine: 'Spin2 idle energy unknown'), so none are used.",
    topology="hex_torus",
    cores_per_chip=151,           # [SpiNNMachine version_spin2: max_cores_per_chip=153, n_scamp_cores=2]
    monitor_cores=2,              # [SpiNNMachine version_spin2.n_scamp_cores = 2]
    links_per_chip=6,             # [SpiNNMachine: the Spin2 machine keeps the 6-link triangular topology]
    neurons_per_core=256,         # no toolchain default published for SpiNNaker 2; SpiNNaker 1's (settable)
    sdram_bytes_per_chip=1073741824,  # [SpiNNMachine version_spin2: max_sdram_per_chip=1073741824]
    router_entries=16384,         # [SpiNNMachine version_spin2.n_router_entries = 16384]
    weight_bits=8,                # int8 weights (issue #13's target list; Hoppner et al. 2021 MAC array)
    weight_signed=True,
    state_bits=32,
    state_frac_bits=15,           # same s16.15 neuron code as sPyNNaker (assumed; settable)
    tick_s=1e-3,
    min_delay_ticks=1,
    max_delay_ticks=16,
    sources={
        "cores_per_chip": _SM2 + ": max_cores_per_chip=153 (core ids 0..152, QUAD_MAP), n_scamp_cores=2",
        "monitor_cores": _SM2 + ": n_scamp_cores=2",
        "links_per_chip": "rig / SpiNNMachine: 6 links per chip",
        "neurons_per_core": "assumption: sPyNNaker's SpiNNaker 1 default (256); no SpiNNaker 2 default found",
        "sdram_bytes_per_chip": _SM2 + ": max_sdram_per_chip=1073741824",
        "router_entries": _SM2 + ": n_router_entries = 16384",
        "weight_bits": "int8 weights: Hoppner et al. 2021, arXiv:2103.08392 (8-bit MAC accelerator)",
        "state_bits": "assumption: sPyNNaker's 32-bit accum state",
        "state_frac_bits": "assumption: sPyNNaker's s16.15",
        "tick_s": "assumption: sPyNNaker's 1 ms default",
        "min_delay_ticks": "assumption: sPyNNaker MIN_SUPPORTED_DELAY = 1",
        "max_delay_ticks": "assumption: sPyNNaker MAX_SUPPORTED_DELAY_TICS = 16",
    },
)
