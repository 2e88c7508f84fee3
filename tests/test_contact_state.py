"""Tests of the contact state: switches, hysteresis, kinematics, refinement, touchdowns."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from test_estimate import make_state, planar_biped

from cfest.contact_kinematics import contact_kinematics
from cfest.contact_state import (
    contact_from_force,
    contact_from_kinematics,
    contact_from_switches,
    detect_contact,
    extend_contact,
    hysteresis,
    refine_contact,
    remove_short_runs,
    touchdown_windows,
)
from cfest.errors import DataError
from cfest.forces import ForceEstimate

MS = 1_000_000


def stamps(t: int) -> np.ndarray:
    return np.arange(t, dtype=np.int64) * MS  # 1 kHz


def test_switches_accept_bool_and_01() -> None:
    """Switches as bools or 0/1 floats give the same bool matrix; other shapes are refused."""
    switch = np.array([[0.0, 1.0], [1.0, 1.0]])
    np.testing.assert_array_equal(contact_from_switches(switch), switch > 0.5)
    np.testing.assert_array_equal(contact_from_switches(switch > 0.5), switch > 0.5)
    with pytest.raises(DataError, match=r"contact_switch must be \(T, C\)"):
        contact_from_switches(np.zeros(3))
    with pytest.raises(DataError, match="non-finite"):
        contact_from_switches(np.array([[np.nan]]))


def test_hysteresis_two_thresholds() -> None:
    """On above `on`, off below `off`, unchanged in between; NaN counts as low."""
    x = np.array([0, 5, 11, 7, 5, 3, 7, 12, np.nan, 7])[:, None]
    expected = np.array([0, 0, 1, 1, 1, 0, 0, 1, 0, 0], dtype=bool)[:, None]
    np.testing.assert_array_equal(hysteresis(x, on=10.0, off=4.0), expected)


def test_short_runs_removed() -> None:
    """Runs shorter than min_on and gaps shorter than min_off vanish; runs at the ends stay."""
    x = np.zeros((40, 1), dtype=bool)
    x[0:3] = True  # touches the start: kept
    x[10:13] = True  # 3 ms stance: dropped
    x[20:30] = True
    x[31:36] = True  # 1 ms gap at 30: filled
    out = remove_short_runs(x, stamps(40), min_on_s=0.005, min_off_s=0.002)
    expected = np.zeros(40, dtype=bool)
    expected[0:3] = expected[20:36] = True
    np.testing.assert_array_equal(out[:, 0], expected)


def test_contact_from_force_uses_body_weight_fractions() -> None:
    """Thresholds are fractions of the body weight."""
    force = np.zeros((60, 1))
    force[10:50] = 30.0
    force[30:32] = 3.0  # dips below 2 % of 250 N only for 2 ms
    state = contact_from_force(force, stamps(60), weight=250.0, min_off_s=0.005)
    np.testing.assert_array_equal(np.flatnonzero(state[:, 0]), np.arange(10, 50))
    with pytest.raises(DataError, match="off_fraction <= on_fraction"):
        contact_from_force(force, stamps(60), 250.0, on_fraction=0.01, off_fraction=0.02)


def test_touchdown_windows() -> None:
    """Windows cover window_s after each touchdown, in stance; an initial stance is not one."""
    contact = np.zeros((100, 2), dtype=bool)
    contact[:30, 0] = True
    contact[50:60, 0] = True  # shorter than the window
    contact[40:90, 1] = True
    td = touchdown_windows(contact, stamps(100), 0.02)
    np.testing.assert_array_equal(np.flatnonzero(td[:, 0]), np.arange(50, 60))
    np.testing.assert_array_equal(np.flatnonzero(td[:, 1]), np.arange(40, 60))


def test_extend_contact() -> None:
    """Each stance is kept after_s longer (the candidate set of the two-pass flow)."""
    contact = np.zeros((50, 1), dtype=bool)
    contact[10:20] = True
    out = extend_contact(contact, stamps(50), after_s=0.005)
    np.testing.assert_array_equal(np.flatnonzero(out[:, 0]), np.arange(10, 25))


def _estimate(normal: np.ndarray, contact: np.ndarray, weight: float) -> ForceEstimate:
    t, c = contact.shape
    split = np.zeros((t, c, 3))
    split[..., 2] = normal
    return ForceEstimate(
        stamp_ns=stamps(t),
        contact_names=tuple(f"c{i}" for i in range(c)),
        total_force_world=split.sum(axis=1),
        total_moment_world=np.zeros((t, 3)),
        contact_force_world=split,
        observable=contact,
        split_force_world=split,
        contact=contact,
        touchdown=np.zeros((t, c), dtype=bool),
        metadata={"weight": weight},
    )


def test_refine_contact_ends_at_the_real_liftoff() -> None:
    """An extended stance ends where the estimated normal force drops; a rebound is ignored."""
    weight = 250.0
    switch = np.zeros((80, 1), dtype=bool)
    switch[10:40] = True  # commanded liftoff at 40
    candidate = extend_contact(switch, stamps(80), after_s=0.015)  # 10..54
    normal = np.zeros((80, 1))
    normal[10:48] = 100.0  # the foot stays loaded until 48
    normal[48:55] = 0.0
    normal[51:53] = 60.0  # the estimate rebounds once the foot is in the air: ignored
    refined = refine_contact(candidate, _estimate(normal, candidate, weight))
    np.testing.assert_array_equal(np.flatnonzero(refined[:, 0]), np.arange(10, 48))


def test_refine_contact_never_adds_stance() -> None:
    """Refinement only removes samples from the candidate stance."""
    rng = np.random.default_rng(0)
    candidate = rng.random((200, 3)) < 0.5
    normal = rng.uniform(0, 50, (200, 3))
    refined = refine_contact(
        candidate, _estimate(normal, candidate, 250.0), min_on_s=0.0, min_off_s=0.0
    )
    assert not np.any(refined & ~candidate)


def _first_runs_by_loop(inner: np.ndarray, outer: np.ndarray) -> np.ndarray:
    """The first run of `inner` in each run of `outer`, found run by run."""
    out = np.zeros_like(outer)
    for c in range(outer.shape[1]):
        col = np.concatenate([[False], outer[:, c], [False]]).astype(np.int8)
        edges = np.flatnonzero(np.diff(col))
        for s, e in zip(edges[::2], edges[1::2], strict=True):
            on = inner[s:e, c]
            if on.any():
                first = int(np.argmax(on))
                length = int(np.argmin(on[first:])) if not on[first:].all() else e - s - first
                out[s + first : s + first + length, c] = True
    return out


@pytest.mark.parametrize("seed", range(5))
def test_refine_keeps_the_first_loaded_run_of_each_stance(seed: int) -> None:
    """The vectorized pick equals the run-by-run definition on random runs of both states,
    runs touching either end of the log included."""
    from cfest.contact_state import _first_runs_within

    rng = np.random.default_rng(seed)

    def runs(t: int, c: int, mean: float) -> np.ndarray:
        """(t, c) alternating runs of random length (mean `mean`), each column's first at random."""
        cols = []
        for _ in range(c):
            values = (np.arange(t) + rng.integers(2)) % 2 == 1
            cols.append(np.repeat(values, rng.geometric(1.0 / mean, size=t))[:t])
        return np.stack(cols, axis=1)

    outer = runs(3000, 3, 40.0)
    inner = runs(3000, 3, 7.0) & outer
    got = _first_runs_within(inner, outer)
    np.testing.assert_array_equal(got, _first_runs_by_loop(inner, outer))
    assert got.sum() > 100 and got.sum() < inner.sum()  # both kept and dropped runs occur


def test_contact_from_kinematics_synthetic() -> None:
    """A point near the ground and still is in stance; lifted or sliding fast it is not."""
    t = 100
    point = np.zeros((t, 1, 3))
    velocity = np.zeros((t, 1, 3))
    point[40:70, 0, 2] = 0.05  # lifted
    velocity[80:90, 0, 0] = 1.0  # sliding fast
    state = contact_from_kinematics(point, velocity, stamps(t), ground_height=0.0)
    expected = np.ones(t, dtype=bool)
    expected[40:70] = expected[80:90] = False
    np.testing.assert_array_equal(state[:, 0], expected)


def test_detect_contact_on_a_model(tmp_path: Path) -> None:
    """With the right foot on the ground and the left lifted, only the right is detected."""
    robot = planar_biped(tmp_path)
    q0 = pin.neutral(robot.model)
    q0[1] = 0.63  # body height: ball bottoms at z = 0.63 - 0.1 - 0.6 - 0.03 = -0.1
    t = 50
    q = np.repeat(q0[None], t, axis=0)
    q[:, robot.model.joints[robot.model.getJointId("left_knee")].idx_q] = (
        1.0  # fold the left knee: foot up
    )
    q[::2, 1] += 1e-4  # tiny jitter
    v = np.zeros((t, robot.nv))
    state = make_state(q, v, np.zeros_like(v), np.zeros((t, 2), bool))
    kin = contact_kinematics(robot, q, v)
    detected = detect_contact(robot, state, ground_height=float(kin.point_world[0, 1, 2]))
    assert detected[:, 1].all() and not detected[:, 0].any()


def test_hysteresis_equals_the_last_crossing() -> None:
    """Each sample takes the state of the last threshold crossing (NaN and inf count as
    below off), on long random columns."""
    rng = np.random.default_rng(2)
    x = rng.normal(7.0, 4.0, size=(20_000, 3))
    x[rng.random(x.shape) < 0.01] = np.nan
    x[rng.random(x.shape) < 0.005] = np.inf
    x[:50, 1] = 10.0  # exactly at `on`: not a crossing
    finite = np.where(np.isfinite(x), x, -np.inf)
    event = np.where(finite > 10.0, 1, np.where(finite < 4.0, -1, 0))
    expected = np.zeros(x.shape, dtype=bool)
    for c in range(x.shape[1]):
        state = False
        for k in range(len(x)):
            state = True if event[k, c] == 1 else False if event[k, c] == -1 else state
            expected[k, c] = state
    got = hysteresis(x, on=10.0, off=4.0)
    np.testing.assert_array_equal(got, expected)
    assert 0.2 < got.mean() < 0.8 and not got[:50, 1].any()
