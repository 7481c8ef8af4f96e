"""``snn corners`` and ``snn corners-eval`` on a real recording and on a scene."""
import json

import numpy as np
from conftest import data_file

import encoders
from mahowald.cli import main
from tasks.corners import detect_efast


def test_corners_writes_the_corner_stream(tmp_path, capsys):
    path = data_file("dvs128/walking.aedat")
    out = tmp_path / "corners.npy"
    assert main(["corners", str(path), "--detector", "efast", "--out", str(out)]) == 0
    rec = encoders.read(path)
    want = rec.events[detect_efast(rec.events, rec.width, rec.height)]
    got = encoders.read(out).events
    np.testing.assert_array_equal(got, want)  # streamed in chunks = whole-array answer
    assert f"{len(want):,} corners" in capsys.readouterr().out


def test_corners_eval_json_on_a_scene(capsys):
    assert main(["corners-eval", "square", "--duration", "0.3", "--json", "--repeats", "1",
                 "--detectors", "snn,efast"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["detector"] for r in rows] == ["snn", "efast"]
    keys = {"detector", "events", "corners", "reduction_pct", "ft_pct", "precision_pct", "recall_pct",
            "us_per_event", "events_per_s"}
    for r in rows:
        assert set(r) == keys
        assert r["events"] > r["corners"] > 0                  # the fields the table shows
        assert abs(r["reduction_pct"] - 100 * (1 - r["corners"] / r["events"])) < 1e-9
        assert 0 <= r["reduction_pct"] <= 100 and r["precision_pct"] is not None and r["events_per_s"] > 0


def test_corners_eval_table_and_errors(capsys):
    path = data_file("ecd/excerpt_events.txt")
    assert main(["corners-eval", str(path), "--repeats", "1", "--detector", "efast,arc"]) == 0
    out = capsys.readouterr().out
    assert "efast" in out and "arc" in out and "reduction %" in out
    assert main(["corners-eval", "no_such_thing"]) == 2
    assert main(["corners-eval", str(path), "--detectors", "fast9"]) == 2
    assert "unknown detector" in capsys.readouterr().err


def test_corners_snn_parameters(tmp_path, capsys):
    # --slack tolerates out-of-order pairs: a superset of the slack-0 corners; a bad --dt is one error line
    from tasks.corners import detect_spiking
    path = data_file("ecd/excerpt_events.txt")
    ev = encoders.read(path).events
    w, h = int(ev["x"].max()) + 1, int(ev["y"].max()) + 1
    outs = {}
    for slack in (0, 2):
        out = tmp_path / f"c{slack}.npy"
        assert main(["corners", str(path), "--detector", "snn", "--slack", str(slack), "--width", str(w),
                     "--height", str(h), "--out", str(out)]) == 0
        outs[slack] = encoders.read(out).events
    np.testing.assert_array_equal(outs[0], ev[detect_spiking(ev, w, h)])
    assert len(outs[2]) > len(outs[0])
    assert np.isin(outs[0]["t"], outs[2]["t"]).all()
    capsys.readouterr()
    assert main(["corners", str(path), "--detector", "snn", "--dt", "0", "--out", str(tmp_path / "x.npy")]) == 2
    assert "bad spiking corner parameters" in capsys.readouterr().err
