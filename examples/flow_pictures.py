"""The pictures of docs/flow.md: flow arrows on simulated scenes and on the DAVIS240C recording, and
lifetime images beside 1 ms and 30 ms count frames.

    python examples/flow_pictures.py [--out docs/img] [--tiny]

``--tiny``: short scenes and no DAVIS recording (the test suite runs it, so the example cannot rot).
"""
import argparse
import os
from pathlib import Path

import encoders
from encoders import scenes
from tasks.flow import apply_thinning, lifetime_figure, make_estimator
from tasks.flow.pictures import flow_arrows, write_png

DATA = Path(os.environ.get("MAHOWALD_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


def scene_pictures(out, tiny=False):
    short = 0.4 if tiny else 1.0   # the scenes' durations: 80 / 120 ms instead of 200 / 300 ms
    sc = scenes.get("leaves", motion="translation", speed=150.0, direction=30.0, duration=0.2 * short)
    ev = sc.events().read().events
    t = int(ev["t"][-1]) - 50_000
    for m in ("snn", "planefit"):
        fl = make_estimator(m, sc.width, sc.height).process(ev)
        write_png(out / f"flow_leaves_{m}.png", flow_arrows(ev, fl, t, sc.width, sc.height, window_us=10_000,
                                                              title=f"leaves 150 px/s at 30 deg, {m}"))
    sc = scenes.get("pinwheel", duration=0.3 * short)
    ev = sc.events().read().events
    fl = make_estimator("snn", sc.width, sc.height).process(ev)
    write_png(out / "flow_pinwheel_snn.png", flow_arrows(ev, fl, int(ev["t"][-1]) - 20_000, sc.width, sc.height,
                                                         title="pinwheel 2 rad/s, snn"))
    sc = scenes.get("bars", duration=0.3 * short)
    ev = sc.events().read().events
    fl = make_estimator("planefit", sc.width, sc.height).process(ev)
    write_png(out / "lifetime_bars.png", lifetime_figure(ev, apply_thinning(fl, ev["t"]), int(ev["t"][len(ev) // 2]),
                                                         sc.width, sc.height, title="bars, planefit N=5"))


def davis_pictures(out):
    p = DATA / "inivation/davis240c_translboxes_imu.aedat"
    if not p.exists():
        print(f"{p}: not there, no DAVIS pictures")
        return
    rec = encoders.read(p)
    ev = rec.events
    t = int(ev["t"][0]) + 1_000_000
    fl = make_estimator("planefit", rec.width, rec.height, mu_rel=0.3).process(ev)
    write_png(out / "lifetime_davis.png", lifetime_figure(ev, apply_thinning(fl, ev["t"]), t, rec.width, rec.height,
                                                          title="DAVIS240C boxes, planefit N=5 (mu_rel 0.3)"))
    fl = make_estimator("snn", rec.width, rec.height, mu_rel=0.4, agree=0.5).process(ev)
    write_png(out / "flow_davis_snn.png", flow_arrows(ev, fl, t, rec.width, rec.height, window_us=100_000, cell=8,
                                                      arrow_s=0.5, title="DAVIS240C boxes, snn (mu_rel 0.4, agree 0.5)"))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "img"))
    ap.add_argument("--tiny", action="store_true", help="short scenes, no DAVIS recording (a quick check)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scene_pictures(out, tiny=args.tiny)
    if not args.tiny:
        davis_pictures(out)
    print(f"pictures -> {out}")


if __name__ == "__main__":
    main()
