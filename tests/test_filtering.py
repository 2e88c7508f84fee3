"""Tests of cfest.filtering: the compiled filters and smoothers equal filterpy's."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from conftest import fresh_python
from filterpy.kalman import rts_smoother

from cfest.filtering import (
    kinematic_model,
    process_noise,
    smooth_pieces,
    smooth_shared,
    smooth_switching,
)

DT = 1e-3
STEP = 2 * math.pi / 2**17


def _quantized_sines(t_samples: int, channels: int) -> np.ndarray:
    t = np.arange(t_samples) * DT
    waves = [np.sin(2 * np.pi * (0.7 + 0.9 * c) * t + c) for c in range(channels)]
    return np.round(np.stack(waves, axis=1) / STEP) * STEP


def _filterpy(model, x0: np.ndarray, P0: np.ndarray, z: np.ndarray):
    """Per-step filterpy filter and RTS smoother of one channel: (means, covs) x2."""
    kf = model.filterpy()
    kf.x, kf.P = x0[:, None].copy(), P0.copy()
    xs, ps = [], []
    for zk in z:
        kf.predict()
        kf.update(zk)
        xs.append(kf.x.copy())
        ps.append(kf.P.copy())
    xs, ps = np.array(xs), np.array(ps)
    sm, sp, _, _ = rts_smoother(xs, ps, [kf.F] * len(z), [kf.Q] * len(z))
    return xs[:, :, 0], ps, sm[:, :, 0], sp


def _std(covs: np.ndarray) -> np.ndarray:
    return np.sqrt(np.diagonal(covs, axis1=1, axis2=2))


CUTS = {
    "long and short": (3000, (3, 40, 700, 1040, 2000, 2990)),
    # order 3: two pieces long enough to share the steady stds; order 4: none
    "short": (200, (30, 61, 100, 101, 150)),
}


@pytest.mark.parametrize("causal", [False, True])
@pytest.mark.parametrize(("order", "noise"), [(3, 2000.0), (4, 1e4)])
@pytest.mark.parametrize("pieces", CUTS)
def test_pieces_equal_separate_runs(order, noise, causal, pieces):
    """smooth_pieces equals smooth_shared run on each piece alone, short pieces included."""
    t, cuts = CUTS[pieces]
    z = _quantized_sines(t, 3)
    kf = kinematic_model(order, DT, noise, STEP / math.sqrt(12))
    kf.P = np.diag([1.0] + [10.0 ** (2 * i) for i in range(1, order)])
    edges = (0, *cuts, len(z))
    x0 = np.zeros((len(edges) - 1, 3, order))
    x0[:, :, 0] = z[list(edges[:-1])]
    joined = smooth_pieces(kf, x0, z, cuts, causal=causal)
    for i, (a, b) in enumerate(itertools.pairwise(edges)):
        alone = smooth_shared(kf, x0[i], z[a:b], causal=causal)
        np.testing.assert_allclose(joined.mean[a:b], alone.mean, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(joined.std[a:b], alone.std, rtol=1e-12)


@pytest.mark.parametrize(("order", "noise"), [(3, 2000.0), (3, 20.0), (4, 1e5), (2, 100.0)])
def test_shared_equals_filterpy(order, noise):
    """Filter and RTS smoother equal filterpy's per-step run to 1e-9 of each state's scale."""
    z = _quantized_sines(2000, 4)
    kf = kinematic_model(order, DT, noise, STEP / math.sqrt(12))
    P0 = np.diag([1.0] + [10.0 ** (2 * i) for i in range(1, order)])
    kf.P = P0.copy()
    x0 = np.zeros((4, order))
    x0[:, 0] = z[0]
    smoothed = smooth_shared(kf, x0, z)
    filtered = smooth_shared(kf, x0, z, causal=True)
    assert 0 < smoothed.transient < 1500  # the steady gains and stds are reached
    for c in range(4):
        xf, pf, xs, ps = _filterpy(kf, x0[c], P0, z[:, c])
        scale = np.abs(xs).max(axis=0)
        assert np.all(np.abs(filtered.mean[:, c] - xf) <= 1e-9 * scale)
        assert np.all(np.abs(smoothed.mean[:, c] - xs) <= 1e-9 * scale)
    np.testing.assert_allclose(filtered.std, _std(pf), rtol=1e-9)
    np.testing.assert_allclose(smoothed.std, _std(ps), rtol=1e-9)


def test_kinematic_model_is_exact_discretization():
    """F integrates a polynomial exactly, Q is the continuous white-noise integral."""
    kf = kinematic_model(3, 0.01, 2.0, 1.0)
    x = np.array([1.0, 2.0, 3.0])
    assert np.allclose(kf.F @ x, [1 + 0.02 + 1.5e-4, 2 + 0.03, 3])
    assert kf.Q[2, 2] == pytest.approx(4.0 * 0.01)
    assert kf.Q[0, 0] == pytest.approx(4.0 * 0.01**5 / 20)


@pytest.mark.parametrize("order", [2, 3, 4])
@pytest.mark.parametrize("dt", [1e-3, 0.01, 0.3])
def test_process_noise_is_filterpys(order, dt):
    """The process noise is filterpy's Q_continuous_white_noise, bit for bit, and
    the model's filterpy filter carries the same matrices."""
    from filterpy.common import Q_continuous_white_noise

    np.testing.assert_array_equal(
        process_noise(order, dt, 7.0), Q_continuous_white_noise(order, dt, 7.0)
    )
    model = kinematic_model(order, dt, 3.0, 0.5)
    model.P = np.diag(np.arange(1.0, order + 1))
    kf = model.filterpy()
    for name in ("F", "Q", "H", "R", "P"):
        np.testing.assert_array_equal(getattr(kf, name), getattr(model, name))
    assert kf.Q is not model.Q  # a copy: stepping the filter leaves the model as it was


def test_process_noise_runs_filterpys_module_without_its_package():
    """In a fresh interpreter the process noise comes from filterpy's discretization
    module run alone, equal bit for bit to filterpy's function imported afterwards."""
    probe = (
        "import sys, numpy as np\n"
        "from cfest.filtering import _filterpy_discretization, process_noise\n"
        "ours = [process_noise(k, dt, 7.0) for k in (2, 3, 4) for dt in (1e-3, 0.3)]\n"
        "name, loaded = _filterpy_discretization().__name__, 'filterpy' in sys.modules\n"
        "from filterpy.common import Q_continuous_white_noise as q\n"
        "theirs = [q(k, dt, 7.0) for k in (2, 3, 4) for dt in (1e-3, 0.3)]\n"
        "print(name, loaded, all(np.array_equal(a, b) for a, b in zip(ours, theirs)))"
    )
    assert fresh_python(probe) == "cfest._filterpy_discretization False True"


def test_short_signal_without_steady_state():
    """A signal shorter than the transient runs time-varying throughout and still matches."""
    z = _quantized_sines(30, 2)
    kf = kinematic_model(3, DT, 2.0, STEP)
    P0 = np.diag([1.0, 100.0, 1e6])
    kf.P = P0.copy()
    x0 = np.zeros((2, 3))
    res = smooth_shared(kf, x0, z)
    assert res.transient == 30
    _, _, xs, ps = _filterpy(kf, x0[0], P0, z[:, 0])
    np.testing.assert_allclose(res.mean[:, 0], xs, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(res.std, _std(ps), rtol=1e-9)


@pytest.mark.parametrize("order", [3, 4])
def test_pieces_equal_filterpy(order):
    """Each piece's means and stds equal filterpy's run on it alone to 1e-9 of their scale."""
    z = _quantized_sines(2500, 2)
    kf = kinematic_model(order, DT, 2000.0 if order == 3 else 1e4, STEP / math.sqrt(12))
    P0 = np.diag([1.0] + [10.0 ** (2 * i) for i in range(1, order)])
    kf.P = P0.copy()
    cuts = (25, 400, 800, 1900)  # a short piece, then long ones sharing the steady stds
    edges = (0, *cuts, len(z))
    x0 = np.zeros((len(edges) - 1, 2, order))
    x0[:, :, 0] = z[list(edges[:-1])]
    res = smooth_pieces(kf, x0, z, cuts)
    for i, (a, b) in enumerate(itertools.pairwise(edges)):
        for c in range(2):
            _, _, xs, ps = _filterpy(kf, x0[i, c], P0, z[a:b, c])
            scale = np.abs(xs).max(axis=0)
            assert np.all(np.abs(res.mean[a:b, c] - xs) <= 1e-9 * scale)
        np.testing.assert_allclose(res.std[a:b], _std(ps), rtol=1e-9)


def test_switching_equals_filterpy_with_missing_rows():
    """smooth_switching equals filterpy's update with only the available rows, then RTS."""
    rng = np.random.default_rng(1)
    t = 300
    kf = kinematic_model(3, DT, 50.0, 0.01).filterpy()
    H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    r = np.array([1e-4, 4e-4])
    z = rng.normal(size=(t, 2, 2))
    available = np.ones((t, 2), dtype=bool)
    available[50:120, 0] = False
    x0, P0 = np.zeros((2, 3)), np.diag([1.0, 10.0, 100.0])
    res = smooth_switching(kf.F, kf.Q, H, r, z, available, x0, P0)
    for c in range(2):
        kf.x, kf.P = x0[c][:, None].copy(), P0.copy()
        xs, ps = [], []
        for k in range(t):
            kf.predict()
            rows = np.flatnonzero(available[k])
            kf.update(z[k, c, rows][:, None], R=np.diag(r[rows]), H=H[rows])
            xs.append(kf.x.copy())
            ps.append(kf.P.copy())
        sm, sp, _, _ = rts_smoother(np.array(xs), np.array(ps), [kf.F] * t, [kf.Q] * t)
        np.testing.assert_allclose(res.mean[:, c], sm[:, :, 0], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(res.std, _std(sp), rtol=1e-7)


def _switching_reference(F, Q, H, r, z, available, x0, P0):
    """Plain per-sample filter and RTS smoother: (filtered means, stds), (smoothed means, stds)."""
    t = len(z)
    x = np.empty((t, z.shape[1], len(F)))
    p_post = np.empty((t, *F.shape))
    xk, P = x0.copy(), P0.copy()
    for k in range(t):
        xk, P = xk @ F.T, F @ P @ F.T + Q
        for i in np.flatnonzero(available[k]):
            ph = P @ H[i]
            gain = ph / (H[i] @ ph + r[k, i])
            xk = xk + (z[k, :, i] - xk @ H[i])[:, None] * gain
            P = P - np.outer(gain, ph)
        x[k], p_post[k] = xk, P
    xs, Ps = np.empty_like(x), np.empty_like(p_post)
    xs[-1], Ps[-1] = x[-1], p_post[-1]
    for k in range(t - 2, -1, -1):
        Pp = F @ p_post[k] @ F.T + Q
        C = p_post[k] @ F.T @ np.linalg.inv(Pp)
        xs[k] = x[k] + (xs[k + 1] - x[k] @ F.T) @ C.T
        Ps[k] = p_post[k] + C @ (Ps[k + 1] - Pp) @ C.T
    return (x, _std(p_post)), (xs, _std(Ps))


@pytest.mark.parametrize("order", [2, 3, 4])
def test_switching_equals_per_sample_recursion(order):
    """smooth_switching equals the plain per-sample recursion to 1e-9 of each state's range."""
    rng = np.random.default_rng(7)
    t = 3001
    kf = kinematic_model(order, DT, 500.0, 0.05)
    H = np.zeros((2, order))
    H[0, 0], H[1, 1], H[1, -1] = 1.0, 1.0, 1.0
    runs = rng.integers(1, 400, size=40)
    stance = np.repeat(np.arange(len(runs)) % 2 == 0, runs)[:t]
    count = np.where(stance, rng.integers(1, 3, size=t), 0)
    available = np.stack([count > 0, rng.random(t) > 0.01], axis=1)
    r = np.stack([0.05**2 / np.maximum(count, 1), np.full(t, 0.3**2)], axis=1)
    z = rng.normal(size=(t, 3, 2)).cumsum(axis=0) * 0.01
    z[~available[:, None, :].repeat(3, axis=1)] = np.nan  # absent rows are never read
    x0, P0 = np.zeros((3, order)), np.diag([0.25, *[100.0] * (order - 2), 1e-4])
    want = _switching_reference(kf.F, kf.Q, H, r, z, available, x0, P0)
    for causal, (mean, std) in zip((True, False), want, strict=True):
        res = smooth_switching(kf.F, kf.Q, H, r, z, available, x0, P0, causal=causal)
        scale = np.abs(mean).max(axis=(0, 1))
        assert np.all(np.abs(res.mean - mean) <= 1e-9 * scale)
        np.testing.assert_allclose(res.std, std, rtol=1e-9)


def test_switching_rejects_mismatched_shapes():
    """smooth_switching names the expected and the found shapes when they disagree."""
    kf = kinematic_model(3, DT, 50.0, 0.01).filterpy()
    H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    z, available = np.zeros((10, 2, 2)), np.ones((10, 2), dtype=bool)
    with pytest.raises(ValueError, match=r"found .* x0 \(2, 2\)"):
        smooth_switching(kf.F, kf.Q, H, np.ones(2), z, available, np.zeros((2, 2)), np.eye(3))
    with pytest.raises(ValueError, match=r"available \(9, 2\)"):
        smooth_switching(kf.F, kf.Q, H, np.ones(2), z, available[:9], np.zeros((2, 3)), np.eye(3))
