"""``snn demo``: the end-to-end job writes its report and its MCAP holds the input and corner streams."""
import json

import numpy as np

import encoders
from mahowald.cli import main


def test_demo_end_to_end(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--duration", "0.3"]) == 0
    printed = capsys.readouterr().out
    assert "snn" in printed and "efast" in printed and "precision" in printed
    # the generic EventEngine on the same network gives the detector kernel's corners
    assert "the same as the detector kernel's" in printed and "NOT the same" not in printed
    for name in ("events_and_corners.mcap", "space_time.png", "frame_0.png", "report.md", "corners.json"):
        assert (out / name).stat().st_size > 0, name
    rows = {r["detector"]: r for r in json.loads((out / "corners.json").read_text())}
    assert set(rows) == {"snn", "efast", "arc", "harris"}  # all four detectors
    events = encoders.read(out / "events_and_corners.mcap").events
    assert len(events) == rows["snn"]["events"]
    for det in rows:
        corners = encoders.read(out / "events_and_corners.mcap", topic=f"/corners/{det}").events
        assert len(corners) == rows[det]["corners"] > 0
        # every corner event is one of the input events
        key = lambda e: e["t"].astype(np.int64) * 1_000_000 + e["x"].astype(np.int64) * 1000 + e["y"]
        assert np.isin(key(corners), key(events)).all()
        assert rows[det]["precision_pct"] > 50  # a corner detector on exact polygon corners


def test_demo_rejects_bad_duration(capsys):
    assert main(["demo", "--duration", "0"]) == 2
    assert "duration" in capsys.readouterr().err
