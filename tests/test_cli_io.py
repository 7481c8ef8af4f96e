"""``snn info`` / ``snn convert`` / ``snn view``: output, and one-line errors with a non-zero exit."""
import json
import subprocess
import sys

import numpy as np
import pytest

import encoders
from mahowald.cli import main


@pytest.fixture
def npy_file(tmp_path):
    n = 20_000
    ev = encoders.make_events(1_000_000 + np.arange(n) * 50, np.arange(n) % 64, (np.arange(n) // 64) % 48,
                              (np.arange(n) % 3 == 0))
    p = tmp_path / "in.npy"
    encoders.write(p, ev)
    return p, ev


def test_info_json_has_the_documented_keys(npy_file, capsys):
    p, ev = npy_file
    assert main(["info", str(p), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert {"format", "width", "height", "events", "on", "t_first", "t_last"} <= set(info)
    assert info["format"] == "npy"
    assert info["events"] == len(ev)
    assert info["on"] == int((np.arange(len(ev)) % 3 == 0).sum())
    assert (info["t_first"], info["t_last"]) == (1_000_000, 1_000_000 + (len(ev) - 1) * 50)
    assert (info["width"], info["height"]) == (64, 48)


def test_info_text(npy_file, capsys):
    p, _ = npy_file
    assert main(["info", str(p)]) == 0
    out = capsys.readouterr().out
    assert "20,000" in out and "npy" in out


def test_convert_with_time_range(npy_file, tmp_path, capsys):
    p, ev = npy_file
    out = tmp_path / "cut.npy"
    assert main(["convert", str(p), str(out), "--start", "0.1", "--end", "0.2"]) == 0
    got = encoders.read(out).events
    want = ev[(ev["t"] >= 1_100_000) & (ev["t"] < 1_200_000)]
    assert np.array_equal(got, want)


@pytest.mark.parametrize("argv, needle", [
    (["info", "/nonexistent/file.npy"], "no such file"),
    (["convert", "{p}", "{tmp}/out.qqq"], "cannot write"),
    (["convert", "{p}", "{tmp}/o.npy", "--start", "0.5", "--end", "0.1"], "must be after"),
    (["info", "{tmp}/bad.qqq"], "unrecognised"),
])
def test_errors_are_one_line_and_exit_2(argv, needle, npy_file, tmp_path):
    p, _ = npy_file
    (tmp_path / "bad.qqq").write_bytes(b"abc")
    argv = [a.format(p=p, tmp=tmp_path) for a in argv]
    r = subprocess.run([sys.executable, "-m", "mahowald", *argv], capture_output=True, text=True)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr


@pytest.mark.parametrize("argv, needle", [
    (["info", "{tmp}/empty.raw"], "empty file"),
    (["info", "{tmp}/bad.npy"], "damaged .npy header"),
    (["convert", "{p}", "{tmp}/o.npy", "--start", "10"], "beyond the end"),
    (["convert", "{p}", "{tmp}/nodir/o.npy"], "does not exist"),
    (["convert", "{p}", "{tmp}/o.npy", "--start", "3 weeks"], "not a duration"),
    (["view", "{p}", "--out", "{tmp}/x.jpeg"], "give a folder"),
    (["view", "{p}", "--out", "{tmp}/x", "--window", "0"], "must be positive"),
    (["corners-eval", "{p}", "--detector", "fast9"], "unknown detector"),
])
def test_more_errors_are_one_line(argv, needle, npy_file, tmp_path, capsys):
    p, _ = npy_file
    (tmp_path / "empty.raw").write_bytes(b"")
    (tmp_path / "bad.npy").write_bytes(b"\x93NUMPY\x01\x00\x20\x00{'descr': [('t', '<i8'\n" + b"\0" * 40)
    argv = [a.format(p=p, tmp=tmp_path) for a in argv]
    try:
        rc = main(argv)
    except SystemExit as e:      # argparse: usage errors
        rc = e.code
    assert rc == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], lines
    assert not list(tmp_path.glob("*.partial"))


def test_view_writes_png_frames(npy_file, tmp_path):
    pytest.importorskip("encoders.representations")
    p, _ = npy_file
    out = tmp_path / "frames"
    assert main(["view", str(p), "--out", str(out), "--window", "100ms"]) == 0
    import cv2
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) == 10  # 1.0 s of events in 100 ms windows
    img = cv2.imread(str(pngs[0]))
    assert img.shape == (48, 64, 3)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) >= 2  # events are drawn on the background


def test_version_and_help_text(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and "mahowald" in capsys.readouterr().out


@pytest.mark.parametrize("text, seconds", [("1.5", 1.5), ("10ms", 0.01), ("250us", 250e-6), ("2min", 120.0),
                                           ("1e-3 s", 1e-3), ("40 ns", 40e-9)])
def test_duration_flags_take_seconds_and_suffixes(text, seconds):
    from mahowald.cli._args import parse_duration
    assert parse_duration(text) == pytest.approx(seconds)


def test_convert_time_range_with_suffixes(npy_file, tmp_path):
    p, ev = npy_file
    out = tmp_path / "cut.npy"
    assert main(["convert", str(p), str(out), "--start", "100ms", "--end", "200000us"]) == 0
    np.testing.assert_array_equal(encoders.read(out).events, ev[(ev["t"] >= 1_100_000) & (ev["t"] < 1_200_000)])
    assert not (tmp_path / "cut.npy.partial").exists()


def test_view_writes_a_gif(npy_file, tmp_path):
    p, _ = npy_file
    out = tmp_path / "x.gif"
    assert main(["view", str(p), "--out", str(out), "--window", "0.25"]) == 0
    assert out.is_file() and out.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    from PIL import Image
    with Image.open(out) as im:
        assert im.n_frames == 4 and im.size == (64, 48)


def test_warnings_are_one_line(tmp_path):
    ev = encoders.make_events(np.arange(1000) * 10, np.arange(1000) % 50, np.arange(1000) % 40, np.ones(1000))
    ev["t"][500] += 10**9                      # one glitched time: dropped, counted, warned about
    p = tmp_path / "g.npy"
    encoders.write(p, ev)
    r = subprocess.run([sys.executable, "-m", "mahowald", "info", str(p)], capture_output=True, text=True)
    assert r.returncode == 0 and "time_glitch: 1" in r.stdout
    lines = r.stderr.strip().splitlines()
    assert lines and all(line.startswith("warning: ") for line in lines), r.stderr
    assert "warnings.warn" not in r.stderr and ".py:" not in r.stderr
