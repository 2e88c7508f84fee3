"""Linear Kalman filtering and Rauch-Tung-Striebel smoothing of many channels.

Two kinds of problem share this module:

* `smooth_shared`: many channels (joints, gyro axes) that share one linear
  model ``F, Q, H, R`` with a scalar measurement at every sample. Their
  covariances and gains are common and depend only on the samples since the
  start: they vary for the first samples, then settle to a steady state. They
  are computed once, in Python, until they settle (`_settling_gains`), with
  the RTS gains from them. `smooth_pieces` restarts the filter at given
  samples (joints at each touchdown); every piece starts from the same prior,
  so the pieces share those gains, indexed by ``min(samples since the
  restart, steady)``. The smoothed stds of a piece long enough for its
  backward recursion to settle are a front transient, a constant and a tail,
  the same for all such pieces: they are computed for the longest piece and
  copied to the others.
* `smooth_switching`: channels (base axes) that share a model whose measurement
  rows come and go with time (leg odometry only in stance). Each flight phase
  lets the covariance grow and the next stance shrinks it again: it is not
  stationary, there is no steady state to precompute, and the covariance
  recursion has to run at every sample, as do the gains that follow from it.

Both run as compiled per-sample recursions (`cfest.filter_kernels`, numba):
one forward pass over the samples, all channels at each sample, then one
backward RTS pass over the same arrays. A sample costs a few small
matrix-vector products, so the loop is bound by its data dependencies, not by
interpreter overhead; it is the textbook recursion, so the results equal
filterpy's per-step ``KalmanFilter.predict/update`` then ``rts_smoother`` to
rounding. No (T, n, n) array is formed: the switching smoother keeps each
sample's posterior covariance as an upper triangle for its backward pass and
recomputes the prior from it.

The filter is the standard one. The shared gains use the Joseph-form
covariance update; the switching filter applies its rows one at a time, with
``P ← P − g (P h)ᵀ`` (exact for uncorrelated measurement noise)::

    x⁻ₖ = F xₖ₋₁,            P⁻ₖ = F Pₖ₋₁ Fᵀ + Q
    Kₖ = P⁻ₖ Hᵀ (H P⁻ₖ Hᵀ + R)⁻¹
    xₖ = x⁻ₖ + Kₖ (zₖ − H x⁻ₖ),  Pₖ = (I − KₖH) P⁻ₖ (I − KₖH)ᵀ + Kₖ R Kₖᵀ

and the RTS smoother, backward from ``xˢ_T = x_T``::

    Cₖ = Pₖ Fᵀ (F Pₖ Fᵀ + Q)⁻¹
    xˢₖ = xₖ + Cₖ (xˢₖ₊₁ − F xₖ),  Pˢₖ = Pₖ + Cₖ (Pˢₖ₊₁ − P⁻ₖ₊₁) Cₖᵀ
"""

from __future__ import annotations

import importlib.util
import math
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from cfest import filter_kernels

if TYPE_CHECKING:
    from filterpy.kalman import KalmanFilter

SETTLE_TOL = 1e-15
MAX_TRANSIENT = 200_000


@dataclass(frozen=True, slots=True)
class Smoothed:
    """Filtered or smoothed states of K channels that share one model.

    Attributes:
        mean: (T, K, n) state means.
        std: (T, n) state standard deviations, common to all channels.
        transient: Samples filtered with time-varying gains before the steady state.
    """

    mean: np.ndarray
    std: np.ndarray
    transient: int


@dataclass(slots=True)
class LinearModel:
    """A linear model with a scalar measurement, and the prior its filter starts from.

    The attributes carry filterpy's names and shapes, so `KalmanFilter`'s
    and this are read the same way; `filterpy` gives the equivalent filterpy
    filter, for stepping through with ``predict``/``update``.

    Attributes:
        F: (n, n) transition. Q: (n, n) process noise.
        H: (1, n) measurement row. R: (1, 1) measurement noise.
        P: (n, n) covariance of the state before the first sample.
    """

    F: np.ndarray
    Q: np.ndarray
    H: np.ndarray
    R: np.ndarray
    P: np.ndarray

    def filterpy(self) -> KalmanFilter:
        """filterpy's `KalmanFilter` with this model and prior (x = 0)."""
        from filterpy.kalman import KalmanFilter

        kf = KalmanFilter(dim_x=len(self.F), dim_z=len(self.H))
        kf.F, kf.Q, kf.H, kf.R, kf.P = (m.copy() for m in (self.F, self.Q, self.H, self.R, self.P))
        return kf


def kinematic_model(
    order: int, dt: float, noise_density: float, measurement_std: float
) -> LinearModel:
    """A chain-of-integrators model observing its first state.

    ``order = 3`` is the constant-acceleration model, state ``[x, ẋ, ẍ]`` driven by
    white jerk; ``order = 4`` the constant-jerk model, state ``[x, ẋ, ẍ, x⃛]``
    driven by white snap. ``Q`` is the exact discretization of the continuous
    white noise of spectral density ``noise_density²`` (`process_noise`).

    Args:
        order: State dimension, 2 to 4.
        dt: Sample period [s].
        noise_density: Std spectral density of the white noise on the last state
            [unit/s^order/sqrt(Hz)].
        measurement_std: Measurement noise std [unit].

    Returns:
        The model, with P = I (callers set it).
    """
    if order not in (2, 3, 4):
        raise ValueError(f"order must be 2, 3 or 4, found {order}")
    F = np.array(
        [
            [dt ** (j - i) / math.factorial(j - i) if j >= i else 0.0 for j in range(order)]
            for i in range(order)
        ]
    )
    return LinearModel(
        F=F,
        Q=process_noise(order, dt, noise_density**2),
        H=np.eye(1, order),
        R=np.array([[measurement_std**2]]),
        P=np.eye(order),
    )


def process_noise(order: int, dt: float, spectral_density: float) -> np.ndarray:
    """(order, order) Q of a chain of integrators driven by continuous white noise.

    filterpy's `filterpy.common.Q_continuous_white_noise`, run as filterpy
    defines it (see `_filterpy_discretization`).
    """
    return _filterpy_discretization().Q_continuous_white_noise(order, dt, spectral_density)


@cache
def _filterpy_discretization() -> ModuleType:
    """filterpy's ``filterpy/common/discretization.py``, without filterpy's package ``__init__``.

    ``import filterpy.common`` first runs filterpy's ``__init__``, which imports
    every filterpy module and, with them, scipy.stats, scipy.optimize and
    scipy.ndimage: about 0.9 s of a command's start. The module that
    defines the process noise needs only numpy and scipy.linalg, so it is run
    from its file under a private name. A filterpy already imported, or laid
    out differently, is imported the usual way.
    """
    package = importlib.util.find_spec("filterpy")
    if "filterpy.common.discretization" not in sys.modules and package and package.origin:
        path = Path(package.origin).parent / "common" / "discretization.py"
        if path.is_file():
            spec = importlib.util.spec_from_file_location("cfest._filterpy_discretization", path)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            return module
    from filterpy.common import discretization

    return discretization


def smooth_shared(
    kf: LinearModel,
    x0: np.ndarray,
    z: np.ndarray,
    *,
    causal: bool = False,
    settle_tol: float = SETTLE_TOL,
) -> Smoothed:
    """Filter (and smooth) K channels of scalar measurements through one model.

    Args:
        kf: The shared model (F, Q, H (1, n), R (1, 1)) and initial covariance ``kf.P``.
        x0: (K, n) initial state per channel (the state before the first sample).
        z: (T, K) measurements.
        causal: Return the forward filter only.
        settle_tol: Gains whose relative change per step is below this are steady.

    Returns:
        The filtered (causal) or smoothed states.
    """
    z = np.asarray(z, dtype=float)
    n = len(np.asarray(kf.F))
    x0 = np.asarray(x0, dtype=float)
    if z.ndim != 2 or len(z) == 0 or x0.shape != (z.shape[1], n):
        raise ValueError(f"z must be (T > 0, K) and x0 (K, {n}), found {z.shape}, {x0.shape}")
    t = len(z)
    mean, std, steady = _run_pieces(kf, x0[None], z, np.array([0, t]), causal, settle_tol)
    return Smoothed(mean=mean, std=std, transient=steady if steady + 1 < t else t)


def smooth_pieces(
    kf: LinearModel,
    x0: np.ndarray,
    z: np.ndarray,
    cuts: tuple[int, ...],
    *,
    causal: bool = False,
    settle_tol: float = SETTLE_TOL,
) -> Smoothed:
    """`smooth_shared` restarted at each of `cuts`, every piece from the prior ``kf.P``.

    Equal to `smooth_shared` on each piece alone; the filter gains, smoother
    gains and stds are computed once and shared by the pieces.

    Args:
        kf: The shared model and the prior covariance ``kf.P`` of every piece.
        x0: (P, K, n) initial state of each of the P = len(cuts) + 1 pieces.
        z: (T, K) measurements.
        cuts: Increasing sample indices, inside (0, T), where a piece starts.
        causal: Return the forward filter only.
        settle_tol: Gains whose relative change per step is below this are steady.

    Returns:
        The filtered (causal) or smoothed states; ``transient`` is the number
        of time-varying steps after each restart.
    """
    z = np.asarray(z, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    edges = np.array([0, *cuts, len(z)])
    n = len(np.asarray(kf.F))
    if z.ndim != 2 or np.any(np.diff(edges) < 1) or x0.shape != (len(edges) - 1, z.shape[1], n):
        raise ValueError(f"cuts must increase inside (0, {len(z)}) and x0 be (pieces, K, n)")
    mean, std, steady = _run_pieces(kf, x0, z, edges, causal, settle_tol)
    return Smoothed(mean=mean, std=std, transient=min(steady, int(np.diff(edges).max())))


def _run_pieces(kf, x0, z, edges, causal, tol):
    """(T, K, n) means, (T, n) stds and the steady index of pieces split at `edges`."""
    pieces = PieceSmoother(kf, edges, tol)
    return pieces.means(x0, z, causal), pieces.stds(causal), pieces.steady


class PieceSmoother:
    """The shared gains of `smooth_pieces` for one model, prior and set of pieces.

    Computed once, they serve any number of channel groups: a caller short of
    memory runs `means` one channel at a time and keeps only the states it needs.

    Args:
        kf: The shared model and the prior covariance ``kf.P`` of every piece.
        edges: (P + 1,) piece boundaries, 0 first and T last.
        tol: Gains whose relative change per step is below this are steady.
    """

    def __init__(self, kf: LinearModel, edges: np.ndarray, tol: float = SETTLE_TOL) -> None:
        F, Q, H, R = (np.asarray(m, dtype=float) for m in (kf.F, kf.Q, kf.H, kf.R))
        if H.shape[0] != 1:
            raise ValueError("the shared smoothers take a scalar measurement (H of one row)")
        P0 = np.asarray(kf.P, dtype=float)
        self.edges = np.ascontiguousarray(edges, dtype=np.int64)
        gains, p_post = _settling_gains(F, Q, H, R, P0, int(np.diff(self.edges).max()), tol)
        p_pred = F @ p_post @ F.T + Q  # (L, n, n)
        C = p_post @ F.T @ np.linalg.inv(p_pred)  # (L, n, n) RTS gains
        self.F, self.H, self.gains, self.C, self.p_post, self.p_pred = map(
            _f64, (F, H, gains, C, p_post, p_pred)
        )
        self.steady, self.tol = len(gains) - 1, tol

    def means(self, x0: np.ndarray, z: np.ndarray, causal: bool) -> np.ndarray:
        """(T, K, n) filtered (causal) or smoothed means of (T, K) `z` from (P, K, n) `x0`."""
        tag = (0,) * len(self.F)
        return filter_kernels.pieces_means(
            self.F, self.H[0], self.gains, self.C, _f64(x0), _f64(z), self.edges, causal, tag
        )

    def stds(self, causal: bool) -> np.ndarray:
        """(T, n) state stds, common to all channels."""
        edges, steady = self.edges, self.steady
        if causal:
            since_start = np.arange(edges[-1]) - np.repeat(edges[:-1], np.diff(edges))
            return np.sqrt(np.diagonal(self.p_post, axis1=1, axis2=2))[
                np.minimum(since_start, steady)
            ]
        return filter_kernels.pieces_stds(self.p_post, self.p_pred, self.C, edges, self.tol)


def _f64(a: np.ndarray) -> np.ndarray:
    """A C-contiguous, writable float64 array: the one layout the kernels are compiled for."""
    return np.require(a, dtype=np.float64, requirements=("C", "W"))


def _settling_gains(F, Q, H, R, P0, t, tol):
    """(L, n) gains and (L, n, n) posterior covariances until they settle (last: steady)."""
    n = F.shape[0]
    eye = np.eye(n)
    gains, p_post = [], []
    P = P0
    for k in range(min(t, MAX_TRANSIENT)):
        Pp = F @ P @ F.T + Q
        PHT = Pp @ H.T
        K = PHT @ np.linalg.inv(H @ PHT + R)
        I_KH = eye - K @ H
        P = I_KH @ Pp @ I_KH.T + K @ R @ K.T
        settled = k > 0 and _close(K, gains[-1], tol) and _close(P, p_post[-1], tol)
        gains.append(K)
        p_post.append(P)
        if settled:
            break
    return np.array(gains)[:, :, 0], np.array(p_post)


def _close(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    return bool(np.max(np.abs(a - b)) <= tol * np.max(np.abs(b)))


def smooth_switching(
    F: np.ndarray,
    Q: np.ndarray,
    H: np.ndarray,
    r: np.ndarray,
    z: np.ndarray,
    available: np.ndarray,
    x0: np.ndarray,
    P0: np.ndarray,
    *,
    causal: bool = False,
) -> Smoothed:
    """Filter (and smooth) K channels whose measurement rows come and go.

    At sample k the rows ``i`` with ``available[k, i]`` are applied, one at a time
    (exact for uncorrelated noise). All channels share the availability, so they
    share covariances and gains: one compiled pass per direction runs the
    covariance recursion once per sample and the means of all channels with it
    (`cfest.filter_kernels.switching_smoother`).

    Args:
        F: (n, n) transition. Q: (n, n) process noise.
        H: (m, n) measurement rows. r: (T, m) or (m,) measurement noise variances.
        z: (T, K, m) measurements (ignored where not available).
        available: (T, m) bool, which rows exist at each sample.
        x0: (K, n) state before the first sample. P0: (n, n) its covariance.
        causal: Return the forward filter only.

    Returns:
        The filtered (causal) or smoothed states.
    """
    F, Q, H, P0, x0, z = map(_f64, (F, Q, H, P0, x0, z))
    available = np.require(available, dtype=np.bool_, requirements=("C", "W"))
    n, (t, k, m) = len(F), z.shape if z.ndim == 3 else (-1, -1, -1)
    shapes = (F.shape, Q.shape, P0.shape, H.shape, x0.shape, available.shape)
    if shapes != ((n, n), (n, n), (n, n), (m, n), (k, n), (t, m)):
        raise ValueError(
            f"expected F, Q, P0 (n, n), H (m, n), z (T, K, m), available (T, m), x0 (K, n); "
            f"found F {F.shape}, Q {Q.shape}, P0 {P0.shape}, H {H.shape}, z {z.shape}, "
            f"available {available.shape}, x0 {x0.shape}"
        )
    r = _f64(np.broadcast_to(np.asarray(r, dtype=float), available.shape))
    tag = (0,) * n
    mean, std = filter_kernels.switching_smoother(F, Q, H, r, z, available, x0, P0, causal, tag)
    return Smoothed(mean=mean, std=std, transient=t)
