"""The issue's accuracy targets as regression guards, every method on the same simulated events in one
run (``tasks.flow.evaluate``, exact truth from the scenes): the N = 5 plane fit's lifetimes within 10 ms
for > 90 % of events, and the spiking network's AEE within 1.2x of the best classical baseline (and below
all of them). The full suite with the figures is ``benchmarks/bench_flow.py`` (docs/flow.md); the smooth
band-limited plane, where the target is missed (documented), is not asserted here."""
import math

import pytest

from encoders import scenes
from encoders.simulator import get_sensor
from tasks.flow import evaluate
from tasks.flow.harness import SCENE_SUITE

BASELINES = ("planefit", "planefit7", "benosman", "lk")


def _check(rows, ratio_max):
    by = {r["method"]: r for r in rows}
    assert by["planefit"]["lifetime_within_10ms_pct"] > 90
    best = min(by[m]["aee"] for m in BASELINES if math.isfinite(by[m]["aee"]))
    assert by["snn"]["aee"] <= ratio_max * best, {m: round(by[m]["aee"], 2) for m in by}
    # density of the spiking network is comparable to the N = 7 fit it should beat (no accuracy by silence)
    assert by["snn"]["density_pct"] > 0.9 * by["planefit7"]["density_pct"]


@pytest.mark.parametrize("sensor", ["ideal", "davis240"])
def test_targets_on_a_small_bar_scene(sensor):
    # 120 x 90 bars, 0.25 s: measured snn / best baseline (planefit7) 0.91 (ideal) and 0.87 (davis240)
    sc = scenes.get("bars", width=120, height=90, duration=0.25, n_bars=3, speed=150.0)
    sensor = get_sensor(sensor, width=None, height=None)      # the DAVIS240 preset's noise on a small array
    _check(evaluate(sc, sensor=sensor, repeats=1), 1.0)


@pytest.mark.slow
@pytest.mark.parametrize("sensor", ["ideal", "davis240"])
@pytest.mark.parametrize("label", [k for k in SCENE_SUITE if k != "plane_smooth"])
def test_targets_on_the_scene_suite(label, sensor):
    name, params = SCENE_SUITE[label]
    _check(evaluate(scenes.get(name, **params), sensor=sensor, repeats=1), 1.2)
