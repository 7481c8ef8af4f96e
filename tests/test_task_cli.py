"""``snn task list|run|eval``: outputs, files and error paths (in-process)."""
import json

import pytest

from mahowald.cli import main

EVAL_KEYS_SLOT = {"env", "controller", "episodes", "success_pct", "mean_lap_s", "control_hz",
                  "cpu_pct_of_one_core", "sim_speed_x_realtime"}
EVAL_KEYS_LINE = EVAL_KEYS_SLOT - {"mean_lap_s"} | {"mean_abs_lateral_error"}


def test_list(capsys):
    assert main(["task", "list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    names = {r["env"]: r for r in rows}
    assert {"SlotCar-v0", "LineFollow-v0"} <= set(names)
    assert set(names["SlotCar-v0"]["controllers"]) == {"classical", "snn", "human"}
    assert main(["task", "list"]) == 0
    assert "mahowald/LineFollow-v0" in capsys.readouterr().out


def test_eval_prints_exactly_the_listed_keys(capsys):
    assert main(["task", "eval", "SlotCar-v0", "--controller", "classical", "--episodes", "1",
                 "--env-arg", "max_seconds=0.3", "--latency", "2ms", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == EVAL_KEYS_SLOT
    assert out["episodes"] == 1 and out["success_pct"] == 0.0 and out["control_hz"] == pytest.approx(666.667)
    assert out["cpu_pct_of_one_core"] > 0 and out["sim_speed_x_realtime"] > 0
    assert main(["task", "eval", "mahowald/LineFollow-v0", "--controller", "classical", "--episodes", "1",
                 "--env-arg", 'line={"length_m": 3.0}', "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == EVAL_KEYS_LINE and out["success_pct"] == 100.0
    assert 0 < out["mean_abs_lateral_error"] < 0.05


def test_eval_against_another_controller_adds_win_pct(capsys):
    assert main(["task", "eval", "SlotCar-v0", "--controller", "classical", "--episodes", "1", "--against",
                 "human", "--env-arg", "laps=1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == EVAL_KEYS_SLOT | {"win_pct"} and out["win_pct"] in (0.0, 100.0)


def test_run_writes_mp4_pngs_and_summary(tmp_path, capsys):
    import cv2
    d = tmp_path / "run"
    assert main(["task", "run", "LineFollow-v0", "--controller", "snn", "--episodes", "2", "--seed", "3",
                 "--env-arg", 'line={"length_m": 3.0}', "--out", str(d)]) == 0
    msg = capsys.readouterr().out
    assert "wrote" in msg and "summary.json" in msg
    s = json.loads((d / "summary.json").read_text())
    assert s["env"] == "LineFollow-v0" and len(s["episodes"]) == 2 and s["episodes"][0]["seed"] == 3
    assert {"episode.mp4", "lateral_error.png", "path.png"} <= set(s["files"])
    for f in s["files"]:
        assert (d / f).stat().st_size > 1000
    cap = cv2.VideoCapture(str(d / "episode.mp4"))
    assert cap.read()[0]
    d2 = tmp_path / "slot"
    assert main(["task", "run", "SlotCar-v0", "--controller", "human", "--env-arg", "max_seconds=0.5",
                 "--out", str(d2), "--no-video"]) == 0
    s = json.loads((d2 / "summary.json").read_text())
    assert {"speed_profile.png", "lap_times.png", "track_speed.png"} == set(s["files"])


@pytest.mark.parametrize("argv, msg", [
    (["task", "eval", "Pong-v0"], "unknown task"),
    (["task", "eval", "SlotCar-v0", "--controller", "autopilot"], "no controller"),
    (["task", "eval", "SlotCar-v0", "--episodes", "0"], "--episodes"),
    (["task", "eval", "SlotCar-v0", "--env-arg", "laps"], "KEY=VALUE"),
    (["task", "eval", "SlotCar-v0", "--env-arg", "wheels=4", "--episodes", "1"], "bad parameter"),
    (["task", "eval", "SlotCar-v0", "--env-arg", "control_hz=-5", "--episodes", "1"], "control_hz"),
])
def test_errors_are_one_line(argv, msg, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("snn task: error:") and msg in err and "\n" not in err


def test_run_fps_sets_the_video_frame_rate(tmp_path, capsys):
    """--fps reaches the runner: five times the frames per simulated second give about five times the frames."""
    import cv2
    frames = {}
    for fps in (20, 100):
        d = tmp_path / f"fps{fps}"
        assert main(["task", "run", "LineFollow-v0", "--controller", "classical", "--episodes", "1",
                     "--env-arg", 'line={"length_m": 3.0}', "--fps", str(fps), "--out", str(d)]) == 0
        cap = cv2.VideoCapture(str(d / "episode.mp4"))
        n = 0
        while cap.read()[0]:
            n += 1
        frames[fps] = n
    capsys.readouterr()
    assert frames[20] >= 2 and 4.0 <= frames[100] / frames[20] <= 6.0, frames
