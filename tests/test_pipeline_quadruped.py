"""Issue 5's 6-DoF case: the whole pipeline on a simulated Solo-12 that stands, shifts and lifts feet."""

from __future__ import annotations

import numpy as np
import pytest

from cfest.config import parse_config
from cfest.logs import write_log
from cfest.model import load_model
from cfest.pipeline import EstimateOptions, run_estimate
from cfest.scoring import measured_force_world
from cfest.sim.quadruped import simulate_quadruped


@pytest.fixture(scope="module", params=["none", "realistic"])
def quadruped_run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp(f"solo_{request.param}")
    streams, config = simulate_quadruped(duration=16.0, seed=4, noise=request.param)
    write_log(folder / "solo.mcap", streams)
    robot = load_model(parse_config(config, folder / "robot.toml"))
    return request.param, robot, run_estimate(folder / "solo.mcap", robot, EstimateOptions())


def test_total_force_within_one_percent_of_weight(quadruped_run) -> None:
    """Total contact force RMSE < 1 % of body weight per axis over the whole routine, outside touchdowns."""
    noise, robot, result = quadruped_run
    truth = np.nansum(measured_force_world(result.signals, robot, result.state), axis=1)
    keep = ~result.forces.touchdown.any(axis=1)
    err = result.forces.total_force_world[keep] - truth[keep]
    rmse_pct = np.sqrt(np.mean(err**2, axis=0)) / robot.weight * 100
    assert keep.mean() > 0.95
    assert np.all(rmse_pct < 1.0), rmse_pct
    assert np.all(rmse_pct < (0.3 if noise == "none" else 0.6)), rmse_pct


def test_every_foot_lifts_and_the_estimate_follows(quadruped_run) -> None:
    """Each foot is lifted once; while it is up, three feet carry the weight and the total still matches."""
    _, robot, result = quadruped_run
    contact = result.forces.contact
    assert contact.all(axis=1).mean() > 0.5
    for c in range(4):
        lifted = ~contact[:, c]
        assert lifted.sum() * 1e-3 > 0.5, robot.config.contacts[c].name
        assert contact[lifted][:, [k for k in range(4) if k != c]].all()
    fz = result.forces.total_force_world[:, 2]
    assert abs(np.median(fz) - robot.weight) < 0.01 * robot.weight


@pytest.mark.parametrize("change", ["liftoff", "still"])
def test_recycled_free_flyer_state_equals_a_fresh_one(quadruped_run, change) -> None:
    """A second reconstruction recycling the first gives exactly the fresh one; with the
    same still phases it takes the first's attitude and base acceleration as they were."""
    from cfest.reconstruct import reconstruct_state

    _, robot, result = quadruped_run
    signals, refined = result.signals, result.forces.contact
    first_contact = refined.copy()
    lifted = np.flatnonzero(~refined[:, 0])
    first_contact[lifted[0] - 6 : lifted[0], 0] = False  # an earlier liftoff of one foot
    if change == "still":  # all four feet down for 0.3 s more: a still phase longer
        first_contact[lifted[0] : lifted[0] + 300] = True
    first = reconstruct_state(signals, robot, first_contact)
    recycled = reconstruct_state(signals, robot, refined, recycle=first)
    fresh = reconstruct_state(signals, robot, refined)
    assert recycled.q is first.q  # the arrays were reused
    for name in ("q", "v", "a", "v_std", "a_std", "base_linear_velocity_world"):
        assert np.array_equal(getattr(recycled, name), getattr(fresh, name), equal_nan=True), name
    assert np.array_equal(
        recycled.base_linear_acceleration_world, fresh.base_linear_acceleration_world
    )
    start = int(recycled.segments[0, 0])
    attitude = recycled.base_sources[start].attitude, first.base_sources[start].attitude
    assert (attitude[0] is attitude[1]) == (change == "liftoff")


def test_same_filters_compares_the_still_phases(quadruped_run) -> None:
    """For a free-flying base, a foot lifting earlier where all four were down keeps the
    filters' set-up while the robot moved there (given the signals, the still phases are
    computed again and equal), and not when it lifts during a still phase."""
    from cfest.reconstruct import same_filters

    _, robot, result = quadruped_run
    state, signals = result.state, result.signals
    contact = state.contact
    still = state.base_sources[int(state.segments[0, 0])].still
    moving, standing = [], []  # (foot, first and last sample it is lifted earlier)
    for c in range(contact.shape[1]):
        for k in np.flatnonzero(contact[:-1, c] & ~contact[1:, c]) + 1:
            if contact[k - 5 : k].all() and not still[k - 5 : k].any():
                moving.append((c, k - 5, k))
            down = np.flatnonzero(~contact[:k].all(axis=1))  # all four down after its last
            held = np.flatnonzero(still[:k] & (np.arange(k) > (down[-1] if len(down) else -1)))
            if len(held):
                standing.append((c, held[-1], k))
    assert moving and standing
    for (c, a, b), same in ((moving[0], True), (standing[0], False)):
        earlier = contact.copy()
        earlier[a:b, c] = False  # no new touchdown: the liftoff comes earlier
        assert same_filters(state, robot, earlier, signals) is same
        assert not same_filters(state, robot, earlier)  # all-feet-down samples alone differ
