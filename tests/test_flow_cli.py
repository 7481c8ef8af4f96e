"""``snn flow`` and ``snn flow-eval``: the MCAP flow topic (read back with rosbags, an independent CDR
decoder), the pictures, the JSON keys, and the error paths."""
import json

import numpy as np
import pytest

import encoders
from encoders import scenes
from mahowald.cli import main
from tasks.flow import FLOW_DTYPE, evaluate, format_table, make_estimator
from tasks.flow.mcap_flow import POINT_DTYPE, decode_pointcloud2, encode_pointcloud2, read_flow

KEYS = {"method", "aee", "angular_error_deg", "outlier_pct", "density_pct", "lifetime_within_10ms_pct",
        "events_per_s"}


def test_flow_writes_mcap_pictures_and_lifetime_images(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["flow", "bars", "--duration", "150ms", "--param", "n_bars=2", "--param", "width=96", "--param",
                 "height=72", "--method", "planefit", "--out", str(out), "--frames", "2", "--window", "5ms"]) == 0
    assert "with a flow" in capsys.readouterr().out
    names = sorted(p.name for p in out.iterdir())
    assert names == ["flow.mcap", "flow_0.png", "flow_1.png", "lifetime_0.png", "lifetime_1.png"]
    # the events topic reads back with encoders, the flow topic with our reader and with rosbags
    s = scenes.get("bars", duration=0.15, n_bars=2, width=96, height=72)
    ev = s.events().read().events
    want = make_estimator("planefit", s.width, s.height).process(ev)
    rec = encoders.read(out / "flow.mcap")
    np.testing.assert_array_equal(rec.events, ev)
    ev2, fl = read_flow(out / "flow.mcap", "/flow/planefit")
    np.testing.assert_array_equal(ev2, ev)
    for f in ("vx", "vy", "lifetime"):
        np.testing.assert_array_equal(fl[f], want[f])
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_HUMBLE)
    with open(out / "flow.mcap", "rb") as fh:
        msgs = [m for _, _, m in make_reader(fh).iter_messages(topics=["/flow/planefit"])]
    m = ts.deserialize_cdr(msgs[0].data, "sensor_msgs/msg/PointCloud2")
    assert [f.name for f in m.fields] == list(POINT_DTYPE.names) and m.point_step == 28
    pts = np.frombuffer(m.data.tobytes(), POINT_DTYPE)
    np.testing.assert_array_equal(pts["vx"], want["vx"][:len(pts)])
    np.testing.assert_array_equal(pts["t_us"].astype(np.int64), ev["t"][:len(pts)])
    import cv2
    img = cv2.imread(str(out / "lifetime_0.png"))
    assert img is not None and img.shape[1] > 3 * s.width


def test_pointcloud_round_trip_and_bad_bytes():
    pts = np.zeros(3, POINT_DTYPE)
    pts["t_us"] = [1, 2, 3]
    pts["vx"] = [1.5, np.nan, -2.0]
    back = decode_pointcloud2(encode_pointcloud2(pts, 1))
    for f in POINT_DTYPE.names:
        np.testing.assert_array_equal(back[f], pts[f])
    from encoders.errors import FormatError
    with pytest.raises(FormatError):
        decode_pointcloud2(encode_pointcloud2(pts, 1)[:60])


def test_flow_eval_json_keys_on_a_scene(capsys):
    assert main(["flow-eval", "bars", "--duration", "0.1", "--param", "width=96", "--param", "height=72", "--json",
                 "--repeats", "1", "--methods", "snn,planefit,lk"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["method"] for r in rows] == ["snn", "planefit", "lk"]
    for r in rows:
        assert set(r) == KEYS
        assert r["aee"] > 0 and 0 < r["density_pct"] <= 100 and r["lifetime_within_10ms_pct"] is not None
        assert r["events_per_s"] > 0


def test_flow_eval_table_and_errors(tmp_path, capsys):
    assert main(["flow-eval", "bars", "--duration", "0.05", "--param", "width=64", "--param", "height=48",
                 "--repeats", "1", "--methods", "benosman"]) == 0
    out = capsys.readouterr().out
    assert "benosman" in out and "AEE px/s" in out
    assert main(["flow-eval", "no_such_thing"]) == 2
    assert main(["flow-eval", "bars", "--methods", "horn"]) == 2
    assert "unknown method" in capsys.readouterr().err
    assert main(["flow", "bars", "--param", "bogus=1"]) == 2
    assert "bad parameter" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["flow", "bars", "--window", "fast"])
    assert "not a duration" in capsys.readouterr().err
    # a file without ground truth: speed and density only
    p = tmp_path / "e.npy"
    ev = scenes.get("bars", width=64, height=48, duration=0.05).events().read().events
    encoders.write(p, ev, width=64, height=48)
    assert main(["flow-eval", str(p), "--repeats", "1", "--methods", "planefit"]) == 0
    assert "no ground truth" in capsys.readouterr().out


def test_evaluate_rows_and_common_events():
    rows = evaluate("pinwheel", methods=("snn", "planefit7", "lk"), repeats=1, duration=0.1, width=96, height=72)
    assert {r["method"] for r in rows} == {"snn", "planefit7", "lk"}
    for r in rows:
        assert r["common_events"] == rows[0]["common_events"] > 0
        assert np.isfinite(r["aee_common"]) and np.isfinite(r["aee_full"])
    assert "AEE common" in format_table(rows)
    with pytest.raises(ValueError, match="reference"):
        evaluate("pinwheel", methods=("lk",), reference="both", duration=0.05)
    assert FLOW_DTYPE.names == ("vx", "vy", "lifetime", "cuts")


def test_flow_eval_recording_with_imu_but_no_focal_length(capsys):
    from conftest import data_file
    path = data_file("inivation/dvxplorer.aedat4")           # IMU samples, no jAER header
    assert main(["flow-eval", str(path), "--repeats", "1", "--methods", "planefit"]) == 0
    out = capsys.readouterr().out
    assert "no focal length" in out and "planefit" in out


def test_flow_failing_mid_stream_leaves_no_mcap(tmp_path, monkeypatch, capsys):
    # the estimator fails on the second chunk: the error propagates and flow.mcap never appears, partial or not
    from tasks.flow.planefit import PlaneFit
    calls = {"n": 0}
    real = PlaneFit.process

    def failing(self, chunk):
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("boom")
        return real(self, chunk)

    monkeypatch.setattr(PlaneFit, "process", failing)
    import mahowald.cli.flow as cli_flow
    real_open = cli_flow._open

    def small_chunks(args):
        stream, w, h, label = real_open(args)
        rec = stream.read()
        return encoders.EventStream.from_recording(rec, chunk_events=500), w, h, label

    monkeypatch.setattr(cli_flow, "_open", small_chunks)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="boom"):
        main(["flow", "bars", "--duration", "50ms", "--param", "width=48", "--param", "height=36",
              "--method", "planefit", "--out", str(out)])
    assert calls["n"] == 2
    assert list(out.iterdir()) == []
