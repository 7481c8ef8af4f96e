"""Target descriptions: every number sourced, user targets from TOML / JSON, clear errors."""
import json

import pytest

from hw.targets import TARGETS, TargetError, get_target, load_target
from hw.targets.dynapcnn import kernel_memory, neuron_memory


@pytest.mark.parametrize("name", list(TARGETS))
def test_every_number_has_a_source(name):
    t = TARGETS[name]
    assert t.check_sources() == [], f"{name}: unsourced {t.check_sources()}"
    assert all(isinstance(v, str) and len(v) > 10 for v in t.sources.values())


def test_issue_numbers():
    s1, s2, tn, lo, dc = (TARGETS[n] for n in ("spinnaker1", "spinnaker2", "truenorth", "loihi", "dynapcnn"))
    assert s1.cores_per_chip + s1.monitor_cores == 18 and s1.router_entries == 1023 and s1.links_per_chip == 6
    assert s1.neurons_per_core == 256 and s1.weight_bits == 16 and s1.tick_s == 1e-3 and s1.max_delay_ticks == 16
    assert s2.router_entries == 16384 and s2.weight_bits == 8
    assert tn.cores_per_chip == 64 * 64 and tn.axons_per_core == 256 and tn.neurons_per_core == 256
    assert tn.axon_types == 4 and tn.destinations_per_neuron == 1 and (tn.min_delay_ticks, tn.max_delay_ticks) == (1, 15)
    assert lo.cores_per_chip == 128 and lo.neurons_per_core == 1024 and lo.axons_per_core == 4096
    assert lo.synapse_memory_bits == 1 << 20
    assert len(dc.layer_cores) == 9 and dc.destinations_per_layer == 2 and dc.weight_bits == 8 and dc.state_bits == 16


def test_sinabs_memory_formulas():
    # sinabs docs/speck/overview.md example: Conv2d(16, 32, 3x3) on 64x64 with padding 1
    assert kernel_memory(16, 32, 3, 3) == 16 * 2 ** (4 + 5)
    assert neuron_memory(32, 64, 64) == 32 * 64 * 64
    assert neuron_memory(10, 5, 3) == 10 * 8 * 4


def test_user_target_toml_and_json(tmp_path):
    p = tmp_path / "spinn3.toml"
    p.write_text('base = "spinnaker1"\nname = "spinn3"\nmachine = [2, 2]\nrouter_entries = 512\n'
                 '[sources]\nmachine = "SpiNN-3: 4 chips"\n')
    t = load_target(p)
    assert (t.name, t.machine, t.router_entries, t.family) == ("spinn3", (2, 2), 512, "spinnaker")
    assert t.sources["machine"] == "SpiNN-3: 4 chips" and "spinn3.toml" in t.sources["router_entries"]
    assert t.check_sources() == []
    j = tmp_path / "chip.json"
    j.write_text(json.dumps({"name": "mychip", "family": "loihi", "cores_per_chip": 4, "neurons_per_core": 64,
                             "axons_per_core": 128, "energy": {"j_per_synaptic_event": 1e-11}}))
    t = get_target(str(j))
    assert t.neurons_per_core == 64 and t.energy.j_per_synaptic_event == 1e-11 and t.check_sources() == []
    assert get_target("spinnaker1", neurons_per_core=128).sources["neurons_per_core"] == "user setting"


def test_user_target_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "spinnaker1"\nrouter_entriez = 3\n')
    with pytest.raises(TargetError, match=r"bad.toml: unknown field\(s\) \['router_entriez'\]"):
        load_target(bad)
    bad.write_text('name = "x"\nfamily = "quantum"\n')
    with pytest.raises(TargetError, match="family must be one of"):
        load_target(bad)
    bad.write_text("not [toml")
    with pytest.raises(TargetError, match="not a valid TOML"):
        load_target(bad)
    with pytest.raises(TargetError, match="unknown target 'nope'"):
        get_target("nope")
    with pytest.raises(TargetError, match="exceeds the core's limit"):
        get_target("truenorth", neurons_per_core=512)
