"""SynSense DYNAP-CNN / Speck.

Sources:
- [sinabs] synsense/sinabs @ 904eb893: ``sinabs/backend/dynapcnn/chips/dynapcnn.py``
  (``get_constraints``: kernel memory 16K, 16K, 16K, 32K, 32K, 64K, 64K, 16K, 16K entries; neuron memory
  64K, 64K, 64K, 32K, 32K, 16K, 16K, 16K, 16K; bias memory 1K per layer core),
  ``sinabs/backend/dynapcnn/dynapcnn_layer.py`` (``memory_summary``: K_MT = c 2^(ceil log2(kx ky) +
  ceil log2 f), N_MT = f 2^(ceil log2 fy + ceil log2 fx)), ``docs/speck/overview.md`` (9 layer cores;
  8-bit weights, 16-bit neuron state; max input 128 x 128, max output 64 x 64, max 1,024 channels, kernel
  up to 16 x 16, strides 1, 2, 4, 8, padding 0-7, sum pooling 1, 2, 4; fan-out 2),
  ``docs/speck/faqs/available_network_arch.md`` ("each core can only define 2 destination cores").
- [Yao2024] M. Yao et al., "Spike-based dynamic computing with asynchronous sensing-computing neuromorphic
  chip", Nat. Commun. 15:4464 (2024): Speck's processor resting power 0.42 mW.
"""
from __future__ import annotations

from .base import Energy, LayerCore, Target

_K = 1024
_KERNEL = (16, 16, 16, 32, 32, 64, 64, 16, 16)   # [sinabs dynapcnn.py get_constraints, x 1024 entries]
_NEURON = (64, 64, 64, 32, 32, 16, 16, 16, 16)   # [sinabs dynapcnn.py get_constraints, x 1024 entries]
_SINABS = "sinabs @ 904eb893 "

DYNAPCNN = Target(
    name="dynapcnn",
    family="dynapcnn",
    description="DYNAP-CNN / Speck: 9 convolutional layer cores (conv -> integrate-and-fire -> sum pool), "
                "each with its own kernel, neuron and bias memory and at most 2 destination layers; "
                "asynchronous, 8-bit weights, 16-bit state",
    topology="layers",
    cores_per_chip=9,                     # [sinabs docs/speck/overview.md: 9 DYNAP-CNN layers]
    neurons_per_core=64 * _K,             # largest neuron memory [sinabs get_constraints]
    max_channels=1024,                    # [sinabs overview.md: max channel number 1024]
    max_kernel=16,                        # [sinabs overview.md: max kernel 16 x 16]
    max_input_size=128,                   # [sinabs overview.md: max input 128 x 128]
    max_output_size=64,                   # [sinabs overview.md: max output feature map 64 x 64]
    strides=(1, 2, 4, 8),                 # [sinabs overview.md]
    max_padding=7,                        # [sinabs overview.md: padding 0-7]
    pool_sizes=(1, 2, 4),                 # [sinabs overview.md: sum pooling 1x1, 2x2, 4x4]
    destinations_per_layer=2,             # [sinabs available_network_arch.md: 2 destination cores]
    layer_cores=tuple(LayerCore(k * _K, n * _K, 1 * _K) for k, n in zip(_KERNEL, _NEURON)),
    weight_bits=8,                        # [sinabs overview.md: 8-bit weights]
    weight_signed=True,
    state_bits=16,                        # [sinabs overview.md: 16-bit neuron state]
    tick_s=1e-3,                          # modelling assumption: event-driven chip; 1 ms grid for reports
    min_delay_ticks=1,
    max_delay_ticks=1,                    # [sinabs: no synaptic delays on the chip]
    energy=Energy(static_w_per_chip=0.42e-3),   # [Yao2024: processor resting power 0.42 mW]
    sources={
        "cores_per_chip": _SINABS + "docs/speck/overview.md: 9 DYNAP-CNN layer cores",
        "neurons_per_core": _SINABS + "chips/dynapcnn.py get_constraints: largest neuron memory 64K",
        "max_channels": _SINABS + "docs/speck/overview.md: max channel number 1024",
        "max_kernel": _SINABS + "docs/speck/overview.md: max kernel size 16x16",
        "max_input_size": _SINABS + "docs/speck/overview.md: max input dimension 128x128",
        "max_output_size": _SINABS + "docs/speck/overview.md: max output feature map 64x64",
        "strides": _SINABS + "docs/speck/overview.md: stride 1, 2, 4, 8",
        "max_padding": _SINABS + "docs/speck/overview.md: padding 0-7",
        "pool_sizes": _SINABS + "docs/speck/overview.md: sum pooling 1x1, 2x2, 4x4",
        "destinations_per_layer": _SINABS + "docs/speck/faqs/available_network_arch.md: 2 destination cores",
        "layer_cores": _SINABS + "chips/dynapcnn.py get_constraints (kernel / neuron / bias memory)",
        "weight_bits": _SINABS + "docs/speck/overview.md: 8-bit weights",
        "state_bits": _SINABS + "docs/speck/overview.md: 16-bit neuron state",
        "tick_s": "modelling assumption (asynchronous chip)",
        "min_delay_ticks": "no synaptic delays (sinabs)",
        "max_delay_ticks": "no synaptic delays (sinabs)",
        "energy.static_w_per_chip": "Yao et al. 2024, Nat. Commun. 15:4464: Speck resting power 0.42 mW",
    },
)


def kernel_memory(c_in: int, c_out: int, kh: int, kw: int) -> int:
    """Kernel memory entries of a layer: K_MT = c 2^(ceil(log2(kx ky)) + ceil(log2 f)) (sinabs
    ``DynapcnnLayer.memory_summary``)."""
    import math
    return int(c_in * 2 ** (math.ceil(math.log2(kh * kw)) + math.ceil(math.log2(c_out))))


def neuron_memory(c_out: int, h_out: int, w_out: int) -> int:
    """Neuron memory entries: N_MT = f 2^(ceil(log2 fy) + ceil(log2 fx)) (sinabs ``memory_summary``)."""
    import math
    return int(c_out * 2 ** (math.ceil(math.log2(h_out)) + math.ceil(math.log2(w_out))))
