"""Swing-joint accelerations for eq. (25): commanded (eq. 24), measured, or both fused.

The paper replaces the swing joints' measured accelerations by their
references, ``theta_S'' ~ d theta_S''`` (eq. 24), which holds for a stiff
position servo. `reference_acceleration` takes them from the log's commands:
as logged when the command carries accelerations, otherwise by smoothed
differentiation (Savitzky-Golay, per segment) of the commanded velocities or
positions. Which one was used is recorded in `ReferenceAcceleration.metadata`.
`measured_acceleration` gives the reconstructed joint accelerations
(``--swing-acc measured``), better for a soft servo or a swing leg shaken by
impacts (EQUATIONS.md). `fused_acceleration` (``--swing-acc fused``) takes the
commanded accelerations as the known input of the joint Kalman model and
smooths only the servo's tracking error from the encoders: reference plus
measured correction.

Measured on the bundled biped's 10 s jogs (realistic noise, headline window,
total force RMSE / max error in % of body weight, x then z; with the
simulator's true swing accelerations the floor is 0.20 / 0.7-0.8):

==========  =====================  =====================  =====================
mode        0 m/s                  0.5 m/s                1.0 m/s
==========  =====================  =====================  =====================
reference   0.36/2.2, 0.32/1.7     0.36/1.9, 0.30/1.4     0.49/2.0, 0.37/1.5
measured    0.21/0.9, 0.22/1.0     0.21/0.8, 0.21/0.9     0.22/0.8, 0.22/0.9
fused       0.21/0.9, 0.21/1.0     0.22/0.8, 0.21/0.8     0.24/1.2, 0.22/0.9
==========  =====================  =====================  =====================

The commands miss the swing leg's ringing after each touchdown of the other
foot (the servo's own dynamics, 20-30 ms after touchdown) and its lag behind
steps of the commanded acceleration. Measured and fused are equal in the body
of a log; fused keeps the commands' information where the encoders have
little: at the ends of a log, where a smoother sees one side only (at one
log's last sample measured reached 1.7 %, fused 0.9 %), and with coarser
encoders (x RMSE at 0.5 and 1.0 m/s: 14 bits, reference 0.36 and 0.49 %,
measured 0.33 and 0.45 %, fused 0.33 and 0.42 %; 12 bits, reference 0.37 and
0.50 %, measured 0.39 and 0.64 %, fused 0.38 and 0.51 %). Fused is the
default for that reason; it is worse than measured only where a commanded
acceleration steps faster than the servo follows (1.2 % against 0.8 % max at
1.0 m/s).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cfest.errors import DataError
from cfest.joint_motion import smoothed_acceleration, touchdown_cuts
from cfest.model import RobotModel
from cfest.reconstruct import noise_figures
from cfest.signals import SignalSet
from cfest.state import RobotState

DEFAULT_WINDOW_S = 0.02  # Savitzky-Golay window [s]
DEFAULT_POLYORDER = 3


@dataclass(frozen=True, slots=True)
class ReferenceAcceleration:
    """Joint accelerations for the swing joints, and where they came from.

    Attributes:
        acceleration: (T, J) joint accelerations [rad/s^2 or m/s^2], `joint_names` order.
        source: ``command_acceleration``, ``command_velocity``, ``command_position``
            (the reference, also of a fused estimate) or ``measured``.
        method: ``logged``, ``savgol``, ``state`` or ``fused``.
        window_s: Savitzky-Golay window used [s] (0 when not differentiated).
        polyorder: Savitzky-Golay polynomial order (0 when not differentiated).
    """

    acceleration: np.ndarray
    source: str
    method: str
    window_s: float = 0.0
    polyorder: int = 0

    @property
    def metadata(self) -> dict[str, Any]:
        """What a `ForceEstimate` records about its swing accelerations."""
        return {
            "swing_acceleration_source": self.source,
            "swing_acceleration_method": self.method,
            "swing_acceleration_window_s": self.window_s,
            "swing_acceleration_polyorder": self.polyorder,
        }


def _segments(signals: SignalSet) -> np.ndarray:
    if signals.segments is not None and len(signals.segments):
        return np.asarray(signals.segments, dtype=int)
    return np.array([[0, len(signals)]])


def smoothed_derivative(
    x: np.ndarray, dt: float, order: int, segments: np.ndarray, window_s: float, polyorder: int
) -> np.ndarray:
    """(T, J) `order`-th derivative of (T, J) `x` sampled every `dt` [s], segment by segment.

    Savitzky-Golay: a least-squares polynomial of degree `polyorder` over a
    centred window of ``window_s`` (odd sample count), differentiated; the
    ends of each segment use the polynomial fitted to the end window. A
    segment too short for the window uses the longest odd window it holds,
    and one of fewer than ``order + 2`` samples gets zeros.
    """
    from scipy.signal import savgol_filter  # here: only logs without accelerations pay its import

    out = np.zeros_like(x, dtype=float)
    for start, stop in segments:
        n = stop - start
        window = min(round(window_s / dt) | 1, n if n % 2 else n - 1)
        if window < order + 2:
            continue
        poly = min(polyorder, window - 1)
        out[start:stop] = savgol_filter(
            x[start:stop], window, poly, deriv=order, delta=dt, axis=0, mode="interp"
        )
    return out


def reference_acceleration(
    signals: SignalSet, *, window_s: float = DEFAULT_WINDOW_S, polyorder: int = DEFAULT_POLYORDER
) -> ReferenceAcceleration:
    """Commanded joint accelerations (eq. 24): logged, or differentiated from the commands.

    Args:
        signals: The aligned signals (commands in `joint_names` order).
        window_s: Savitzky-Golay window for differentiated commands [s].
        polyorder: Savitzky-Golay polynomial order.

    Raises:
        DataError: The log has no joint commands, or they are not finite.
    """
    for source, order in (
        ("command_acceleration", 0),
        ("command_velocity", 1),
        ("command_position", 2),
    ):
        value = getattr(signals, source)
        if value is None:
            continue
        bad = np.flatnonzero(~np.isfinite(value).all(axis=1))
        if len(bad):
            raise DataError(f"{source} is non-finite at {len(bad)} samples (first: index {bad[0]})")
        if order == 0:
            return ReferenceAcceleration(np.asarray(value, dtype=float), source, "logged")
        acc = smoothed_derivative(value, signals.dt, order, _segments(signals), window_s, polyorder)
        return ReferenceAcceleration(acc, source, "savgol", window_s, polyorder)
    raise DataError(
        "the log has no joint commands (command position, velocity or acceleration); "
        "map topics.joint_commands in the robot config, or use the measured swing accelerations"
    )


def measured_acceleration(robot: RobotModel, state: RobotState) -> ReferenceAcceleration:
    """The reconstructed joint accelerations ``state.a`` as swing accelerations."""
    return ReferenceAcceleration(
        np.array(state.a[:, robot.joint_idx_v], dtype=float), "measured", "state"
    )


def fused_acceleration(
    robot: RobotModel,
    signals: SignalSet,
    state: RobotState,
    reference: ReferenceAcceleration | None = None,
    *,
    position_noise: float | None = None,
    snap_noise: float | None = None,
) -> ReferenceAcceleration:
    """Commanded accelerations plus the smoothed tracking error seen by the encoders.

    Per kept segment of `state`, the joint Kalman model takes the commanded
    accelerations ``u`` as its known input, ``x_{k+1} = F x_k + B u_k``, and
    its process noise models only the servo's tracking error ``d = q'' - u``
    (`cfest.joint_motion.smoothed_acceleration`). The result is ``u + d``.
    Like the state's joint smoothers it restarts at each touchdown of
    ``state.contact`` (none when the state is causal). Samples outside the
    kept segments keep ``u``.

    Args:
        robot: The model (its noise figures, `cfest.reconstruct.noise_figures`).
        signals: The aligned signals.
        state: The reconstructed state; its segments and causal mode are used.
        reference: The commanded accelerations; default `reference_acceleration`.
        position_noise: Encoder noise std [rad]; default the robot's figure.
        snap_noise: Tracking-error white snap density [rad/s^4/sqrt(Hz)];
            default ``NoiseFigures.tracking_error_snap``.

    Raises:
        DataError: The log has no joint commands, or they are not finite.
    """
    reference = reference if reference is not None else reference_acceleration(signals)
    figures = noise_figures(robot, joint_position=position_noise, tracking_error_snap=snap_noise)
    causal = bool(state.metadata.get("causal", False))
    out = np.array(reference.acceleration, dtype=float)
    for start, stop in np.asarray(state.segments, dtype=int):
        dt = float(np.median(np.diff(signals.stamp_ns[start:stop]))) * 1e-9
        out[start:stop], _ = smoothed_acceleration(
            signals.joint_position[start:stop],
            dt,
            () if causal else touchdown_cuts(state.contact[start:stop]),
            position_noise=figures.joint_position,
            snap_noise=figures.tracking_error_snap,
            input_acceleration=reference.acceleration[start:stop],
            causal=causal,
        )
    return ReferenceAcceleration(
        out, reference.source, "fused", reference.window_s, reference.polyorder
    )
