"""The pictures of docs/tasks.md: one side-by-side frame (world | events) of each environment mid-episode.

    python examples/task_pictures.py [--out docs/images] [--tiny]

``--tiny`` stops each episode after 0.2 s (the test suite runs it, so the example cannot rot).
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2  # noqa: E402
import gymnasium  # noqa: E402

import tasks  # noqa: E402,F401
from tasks.envs.registry import make_controller  # noqa: E402


def frame(task, controller, seconds, out, **env_kw):
    env = gymnasium.make(f"mahowald/{task}", render_mode="rgb_array", **env_kw)
    ctl = make_controller(task, controller, env)
    obs, info = env.reset(seed=0)
    ctl.reset(env, 0)
    for _ in range(int(seconds / env.unwrapped.dt)):
        obs, _, term, trunc, info = env.step(ctl.act(obs, info))
        if term or trunc:
            break
    img = env.render()
    cv2.imwrite(out, img[:, :, ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print("wrote", out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "images"))
    ap.add_argument("--tiny", action="store_true", help="0.2 s of each episode (a quick check)")
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    frame("SlotCar-v0", "snn", 0.2 if a.tiny else 2.2, os.path.join(a.out, "slotcar.png"))
    frame("LineFollow-v0", "snn", 0.2 if a.tiny else 6.0, os.path.join(a.out, "linefollow.png"))


if __name__ == "__main__":
    main()
