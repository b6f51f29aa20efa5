"""Poses are evidence, not truth: the plausibility gate and the order of world states."""

import numpy as np
import pytest

from runtime.poses import PoseGate, StateOrder


def flight(speed_mps=1.0, rate_hz=100.0, seconds=1.0, noise_m=0.002, seed=0):
    """A straight flight at ``speed_mps`` sampled like motion capture, with jitter."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, seconds, 1 / rate_hz)
    p = np.c_[1.0 + speed_mps * t, np.full_like(t, 2.0), np.full_like(t, 1.0)]
    return t, p + rng.normal(0, noise_m, p.shape)


def test_a_real_flight_passes_whole():
    gate = PoseGate(3.0, 20.0)
    for t, p in zip(*flight(speed_mps=1.0), strict=True):
        assert gate.check(p, t), gate.reason
    assert gate.rejected == 0


@pytest.mark.parametrize("jump_m", [0.3, 1.0, 7.0])
def test_a_jump_is_rejected_and_the_last_good_pose_kept(jump_m):
    gate = PoseGate(3.0, 20.0)
    ts, ps = flight()
    for t, p in zip(ts[:50], ps[:50], strict=True):
        gate.check(p, t)
    good = gate.last.copy()
    assert not gate.check(ps[50] + [jump_m, 0, 0], ts[50])
    assert "jump" in gate.reason and gate.rejected == 1
    np.testing.assert_array_equal(gate.last, good)
    assert gate.check(ps[51], ts[51]), "the real poses go on being taken"


def test_the_reach_grows_with_the_gap_but_not_beyond_the_tracking_lost_time():
    gate = PoseGate(3.0, 20.0, max_gap_s=0.3)
    gate.check(np.zeros(3), 0.0)
    assert gate.check(np.array([0.4, 0, 0]), 0.2)  # 2 m/s over a 0.2 s gap: plausible
    # A persistent 1.5 m offset never becomes plausible: the reach stops at 0.3 s x 3 m/s.
    assert not any(gate.check(np.array([2.0, 0, 0]), 0.2 + dt) for dt in (0.3, 1.0, 5.0))


def test_a_sudden_change_of_velocity_is_rejected():
    gate = PoseGate(3.0, 5.0)
    for k in range(20):  # 2 m/s along x, poses at 10 Hz
        assert gate.check(np.array([0.2 * k, 0, 1]), 0.1 * k), gate.reason
    # Within the speed limit, but reversed within 0.1 s: 40 m/s^2.
    assert not gate.check(np.array([3.8 - 0.2, 0, 1]), 2.0)
    assert "off its track" in gate.reason


def test_non_finite_and_out_of_order_poses_are_rejected():
    gate = PoseGate(3.0, 20.0)
    gate.check(np.zeros(3), 1.0)
    assert not gate.check(np.array([np.nan, 0, 0]), 1.01)
    assert not gate.check(np.zeros(3), 0.5)
    assert gate.rejected == 2


def test_states_must_grow_within_an_epoch_and_be_fresh():
    o = StateOrder(max_age_s=0.5)
    now = 10_000_000_000
    assert o.check(7, 1, now, now) == ""
    assert o.check(7, 2, now, now) == ""
    assert o.check(7, 2, now, now) == ""  # a repeat goes on to the pose gates
    assert o.check(7, 1, now, now) == "out-of-order"
    assert o.check(7, 3, now - 600_000_000, now) == "stale"
    assert (o.out_of_order, o.stale) == (1, 1)


def test_a_restart_is_followed_once_the_old_world_is_quiet_and_a_second_source_is_not():
    o = StateOrder(max_age_s=0.5)
    t = 10_000_000_000
    assert o.check(7, 100, t, t) == ""
    # Another epoch while epoch 7 still publishes: a foreign source.
    assert o.check(9, 1, t + 100_000_000, t + 100_000_000) == "foreign-epoch"
    assert o.check(7, 101, t + 100_000_000, t + 100_000_000) == ""
    # Epoch 7 goes quiet; epoch 9 (its ticks from 0, its seq from 1) is a restart.
    later = t + 1_000_000_000
    assert o.check(9, 1, later, later) == ""
    assert o.check(9, 2, later, later) == "" and o.restarts == 1
    assert o.check(7, 102, later, later) == "old-epoch"
