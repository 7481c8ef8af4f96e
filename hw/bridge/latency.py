"""End-to-end latency: from a word's arrival in the transport to the network's output spike.

Each output spike is matched to the transport packet that carried the input at its time (``core.arrival_of``);
its latency is the host time when the engine returned it minus that packet's arrival.

Frame-phase model (E. Mueggler, "Event-based Vision for High-Speed Robotics", 2017): when inputs are
gathered for a frame period ``dt`` before they are processed, the measured delay is ``Y = X + U`` with the
phase ``U`` uniform on [0, dt), independent of the system's own delay ``X``. So

    mu = E[Y] - dt / 2,        sigma^2 = Var[Y] - dt^2 / 12

recover the mean and spread of ``X``. Here ``dt`` is the bridge's batching period (``--batch``; 0 when each
packet is fed as it arrives).
"""
from __future__ import annotations

import numpy as np


def frame_phase_model(y_us: np.ndarray, dt_us: float) -> tuple[float, float]:
    """(mu, sigma) of the delay without the frame phase, from samples ``y_us`` and frame period ``dt_us``."""
    y = np.asarray(y_us, np.float64)
    if not len(y):
        return float("nan"), float("nan")
    mu = float(y.mean()) - dt_us / 2.0
    var = float(y.var()) - dt_us ** 2 / 12.0
    return mu, float(np.sqrt(max(var, 0.0)))


class LatencyRecorder:
    def __init__(self, dt_s: float = 0.0, max_samples: int = 5_000_000):
        self.dt_us = float(dt_s) * 1e6
        self._parts: list = []
        self._n = 0
        self.max_samples = max_samples
        self.unmatched = 0

    def add(self, now_ns: int, arrival_ns: np.ndarray):
        a = np.asarray(arrival_ns, np.int64)
        ok = a >= 0
        self.unmatched += int((~ok).sum())
        if self._n >= self.max_samples:
            return
        y = (now_ns - a[ok]) / 1000.0
        self._parts.append(y)
        self._n += len(y)

    @property
    def samples_us(self) -> np.ndarray:
        return np.concatenate(self._parts) if self._parts else np.empty(0)

    def summary(self) -> dict:
        y = self.samples_us
        if not len(y):
            return {"samples": 0}
        mu, sigma = frame_phase_model(y, self.dt_us)
        return {"samples": int(len(y)), "median_us": float(np.median(y)), "p99_us": float(np.percentile(y, 99)),
                "mean_us": float(y.mean()), "std_us": float(y.std()), "min_us": float(y.min()),
                "max_us": float(y.max()), "frame_us": self.dt_us, "model_mu_us": mu, "model_sigma_us": sigma,
                "unmatched": self.unmatched}

    def histogram_text(self, bins: int = 12, width: int = 40) -> str:
        """A terminal histogram (log-spaced bins in us)."""
        y = self.samples_us
        if not len(y):
            return "latency: no output spikes"
        lo, hi = max(float(y.min()), 1.0), max(float(y.max()), 2.0)
        edges = np.geomspace(lo, hi * 1.0001, bins + 1)
        h, _ = np.histogram(np.clip(y, lo, None), edges)
        top = max(int(h.max()), 1)
        lines = []
        for c, a, b in zip(h, edges[:-1], edges[1:]):
            lines.append(f"{a:9.1f} - {b:9.1f} us  {'#' * int(round(width * c / top)):<{width}} {c}")
        return "\n".join(lines)

    def plot(self, path, title="end-to-end latency"):
        """PNG histogram with the median, p99 and the frame-phase model's mu."""
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        y = self.samples_us
        s = self.summary()
        fig, ax = plt.subplots(figsize=(7, 4))
        if len(y):
            ax.hist(y, bins=np.geomspace(max(y.min(), 1.0), max(y.max(), 2.0) * 1.001, 60), color="tab:blue",
                    label=f"{len(y):,} spikes")
            ax.axvline(s["median_us"], color="k", label=f"median {s['median_us']:.0f} us")
            ax.axvline(s["p99_us"], color="tab:red", ls="--", label=f"p99 {s['p99_us']:.0f} us")
            ax.axvline(max(s["model_mu_us"], 1.0), color="tab:green", ls=":",
                       label=f"model mu {s['model_mu_us']:.0f} us (frame {s['frame_us']:.0f} us)")
            ax.set_xscale("log")
        ax.set_xlabel("latency: packet arrival -> output spike (us)")
        ax.set_ylabel("spikes")
        ax.set_title(title)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return path
