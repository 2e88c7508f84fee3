"""Benchmark: the compiled filters + RTS smoothers of `cfest.filtering` vs filterpy's per-step run.

Signals: 10 minutes at 1 kHz. Three problems, each shaped like the pipeline's:

* ``smooth_shared``: 4 joints, sums of sines through a 17-bit encoder,
  constant-acceleration model (the joint velocity smoother).
* ``smooth_pieces``: the same, restarted every ~0.36 s as at the touchdowns of
  a jog (filterpy restarted at the same samples).
* ``smooth_switching``: base velocity fusion as in `cfest.leg_odometry.fuse_linear`
  (3 states, odometry velocity in stance only, accelerometer always, 2 axes)
  with 0.1 s flight phases (filterpy updated with the available rows only).

filterpy's per-step ``predict/update`` + ``rts_smoother`` is timed on a slice
(1 minute by default) and scaled linearly to the full length (it is a
per-sample loop, so its cost is linear); the outputs on that slice are
compared. The first call of each function (compiling its kernels, or loading
them from numba's cache) is timed apart. Nothing is asserted about time.

Usage::

    python benchmarks/bench_filter.py            # 10 min signal, 1 min filterpy slice
    python benchmarks/bench_filter.py --short    # CI smoke run (20 s, 2 s slice)
"""

from __future__ import annotations

import argparse
import itertools
import math
import time

import numpy as np
from filterpy.kalman import KalmanFilter, rts_smoother

from cfest.filtering import kinematic_model, smooth_pieces, smooth_shared, smooth_switching

RATE_HZ = 1000.0
JOINTS = 4
STEP = 2 * math.pi / 2**17
PIECE_S = 0.36  # touchdown to touchdown of a jog
FLIGHT_S, STANCE_S = 0.1, 0.26


def encoder_signal(duration_s: float, rng: np.random.Generator) -> np.ndarray:
    """(T, 4) quantized sums of sines [rad]."""
    t = np.arange(int(duration_s * RATE_HZ)) / RATE_HZ
    freq = rng.uniform(0.3, 4.0, (3, JOINTS))
    phase = rng.uniform(0, 2 * np.pi, (3, JOINTS))
    amp = rng.uniform(0.1, 0.6, (3, JOINTS))
    signal = (amp * np.sin(2 * np.pi * freq * t[:, None, None] + phase)).sum(axis=1)
    return np.round(signal / STEP) * STEP


def filterpy_run(model, x0: np.ndarray, P0: np.ndarray, z: np.ndarray) -> np.ndarray:
    """(T, K, n) smoothed states by filterpy, channel by channel, step by step."""
    kf = model.filterpy()
    n = len(x0[0])
    out = np.empty((len(z), z.shape[1], n))
    for c in range(z.shape[1]):
        kf.x, kf.P = x0[c][:, None].copy(), P0.copy()
        xs, ps = np.empty((len(z), n, 1)), np.empty((len(z), n, n))
        for k, zk in enumerate(z[:, c]):
            kf.predict()
            kf.update(zk)
            xs[k], ps[k] = kf.x, kf.P
        out[:, c] = rts_smoother(xs, ps, [kf.F] * len(z), [kf.Q] * len(z))[0][:, :, 0]
    return out


def switching_problem(duration_s: float, rng: np.random.Generator) -> dict:
    """Arguments of `smooth_switching` for a fuse_linear-like base velocity fusion."""
    t = int(duration_s * RATE_HZ)
    kf = kinematic_model(2, 1.0 / RATE_HZ, 500.0, 1.0)
    F, Q = np.eye(3), np.zeros((3, 3))
    F[:2, :2], Q[:2, :2], Q[2, 2] = kf.F, kf.Q, 1e-6 / RATE_HZ
    period = int((FLIGHT_S + STANCE_S) * RATE_HZ)
    stance = np.arange(t) % period >= FLIGHT_S * RATE_HZ
    available = np.stack([stance, np.ones(t, dtype=bool)], axis=1)
    r = np.array([0.05**2, 0.3**2])
    z = rng.normal(size=(t, 2, 2)).cumsum(axis=0) * 0.01
    return {
        "F": F,
        "Q": Q,
        "H": np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]]),
        "r": r,
        "z": z,
        "available": available,
        "x0": np.zeros((2, 3)),
        "P0": np.diag([0.25, 100.0, 0.01]),
    }


def filterpy_switching(p: dict, t: int) -> np.ndarray:
    """(t, K, 3) smoothed states by filterpy, updating with the available rows only."""
    kf = KalmanFilter(dim_x=3, dim_z=2)
    kf.F, kf.Q = p["F"], p["Q"]
    out = np.empty((t, p["z"].shape[1], 3))
    for c in range(p["z"].shape[1]):
        kf.x, kf.P = p["x0"][c][:, None].copy(), p["P0"].copy()
        xs, ps = np.empty((t, 3, 1)), np.empty((t, 3, 3))
        for k in range(t):
            kf.predict()
            rows = np.flatnonzero(p["available"][k])
            kf.update(p["z"][k, c, rows][:, None], R=np.diag(p["r"][rows]), H=p["H"][rows])
            xs[k], ps[k] = kf.x, kf.P
        out[:, c] = rts_smoother(xs, ps, [kf.F] * t, [kf.Q] * t)[0][:, :, 0]
    return out


def _timed(fn):
    start = time.perf_counter()
    result = fn()
    return time.perf_counter() - start, result


def _report(name: str, t_first: float, t_fast: float, t_slow: float, diff: float, n: int) -> None:
    print(
        f"{name}: first call {t_first:.2f} s, then {t_fast:.3f} s "
        f"({t_fast / n * 1e6:.2f} us/sample); filterpy (scaled) {t_slow:.1f} s; "
        f"speed-up {t_slow / t_fast:.0f}x; max difference {diff:.1e} of each state's range"
    )


def _difference(fast: np.ndarray, slow: np.ndarray) -> float:
    return float(np.max(np.abs(fast - slow) / np.abs(slow).max(axis=(0, 1))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--short", action="store_true", help="CI smoke run")
    args = parser.parse_args()
    duration, slice_s = (20.0, 2.0) if args.short else (600.0, 60.0)
    rng = np.random.default_rng(0)
    z = encoder_signal(duration, rng)
    n_slice = int(slice_s * RATE_HZ)
    scale = len(z) / n_slice
    print(f"signals: {duration:.0f} s at {RATE_HZ:.0f} Hz ({len(z)} samples)")

    kf = kinematic_model(3, 1.0 / RATE_HZ, 2000.0, STEP / math.sqrt(12))
    P0 = np.diag([1.0, 100.0, 1e6])
    kf.P = P0.copy()
    x0 = np.zeros((JOINTS, 3))
    x0[:, 0] = z[0]
    t_first, _ = _timed(lambda: smooth_shared(kf, x0, z[:n_slice]))
    t_fast, _ = _timed(lambda: smooth_shared(kf, x0, z))
    t_slow, slow = _timed(lambda: filterpy_run(kf, x0, P0, z[:n_slice]))
    kf.P = P0.copy()
    diff = _difference(smooth_shared(kf, x0, z[:n_slice]).mean, slow)
    _report(f"smooth_shared ({JOINTS} joints)", t_first, t_fast, t_slow * scale, diff, len(z))

    cuts = tuple(range(int(PIECE_S * RATE_HZ), len(z) - 20, int(PIECE_S * RATE_HZ)))
    x0s = np.zeros((len(cuts) + 1, JOINTS, 3))
    x0s[:, :, 0] = z[[0, *cuts]]
    t_first, _ = _timed(lambda: smooth_pieces(kf, x0s[:1], z[:n_slice], ()))
    t_fast, _ = _timed(lambda: smooth_pieces(kf, x0s, z, cuts))
    edges = [e for e in (0, *cuts) if e < n_slice] + [n_slice]
    start = time.perf_counter()
    slow = np.concatenate(
        [filterpy_run(kf, x0s[i], P0, z[a:b]) for i, (a, b) in enumerate(itertools.pairwise(edges))]
    )
    t_slow = time.perf_counter() - start
    kf.P = P0.copy()
    fast = smooth_pieces(kf, x0s[: len(edges) - 1], z[:n_slice], tuple(edges[1:-1]))
    diff = _difference(fast.mean, slow)
    _report(f"smooth_pieces ({len(cuts)} restarts)", t_first, t_fast, t_slow * scale, diff, len(z))

    p = switching_problem(duration, rng)
    short = {k: v[:n_slice] if k in ("z", "available") else v for k, v in p.items()}
    t_first, _ = _timed(lambda: smooth_switching(**short))
    t_fast, fast = _timed(lambda: smooth_switching(**p))
    t_slow, slow = _timed(lambda: filterpy_switching(p, n_slice))
    diff = _difference(smooth_switching(**short).mean, slow)
    _report("smooth_switching (2 axes)", t_first, t_fast, t_slow * scale, diff, len(z))


if __name__ == "__main__":
    main()
