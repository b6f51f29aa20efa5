import itertools

import numpy as np
import pytest

from agent.planner import (
    AgentParams,
    EpisodeConfig,
    Obstacles,
    agent_rng,
    best_response,
    iterated_best_response,
    plan_rollout,
    run_episode,
    trajectory_utility,
)
from agent.priors import GaussianPrior, UniformPrior
from scenario import World, evaluate_trajectory
from tests.agent.planner.toys import LIMITS, OPEN, WEIGHTS, GoalSeekingPrior, open_problem


def plan_utility(problem, A_bar, prior):
    _, pos = plan_rollout(problem.x0, A_bar, prior, problem.goal, problem.limits)
    return trajectory_utility(pos, problem.goal, problem.obstacles, problem.weights)


@pytest.mark.parametrize("prior", [UniformPrior(), GaussianPrior(sigma_mps=0.5)], ids=str)
def test_utility_improves_over_updates_on_a_toy_problem(prior):
    # Hovering 3 m from the goal in open space: every update should move the plan toward it.
    problem = open_problem(goal=(4.0, 1.0, 1.0))
    histories = []
    for seed in range(5):
        rng = np.random.default_rng(seed)
        A = np.zeros((20, 3))
        h = [plan_utility(problem, A, prior)]
        for _ in range(10):
            A = best_response(A, problem, prior, 0.1, 100, rng).A_bar
            h.append(plan_utility(problem, A, prior))
        histories.append(h)
    mean = np.mean(histories, axis=0)
    assert all(b >= a - 5 for a, b in itertools.pairwise(mean)), mean
    assert mean[-1] > mean[0] + 150
    assert all(h[-1] > h[0] for h in histories)


def test_plan_goes_round_an_obstacle_on_the_line():
    obstacles = Obstacles(spheres=[[3.0, 1.0, 1.0, 0.5]], bounds=[0, 0, 0, 10, 10, 4])
    problem = open_problem(obstacles=obstacles)
    prior = UniformPrior()
    rng = np.random.default_rng(7)
    A = np.zeros((20, 3))
    for _ in range(12):
        A = best_response(A, problem, prior, 0.1, 400, rng).A_bar
    _, pos = plan_rollout(problem.x0, A, prior, problem.goal, LIMITS)
    assert np.linalg.norm(pos - [3.0, 1.0, 1.0], axis=1).min() - 0.5 > 0.1  # clear of the sphere
    assert pos[-1, 0] > 3.0  # and past it
    assert plan_utility(problem, A, prior) > plan_utility(problem, np.zeros((20, 3)), prior) + 200


def test_same_seed_gives_the_same_plan():
    problem = open_problem()
    runs = [
        best_response(
            np.zeros((20, 3)), problem, UniformPrior(), 0.1, 200, agent_rng(5, "cf1", 3)
        ).A_bar
        for _ in range(2)
    ]
    np.testing.assert_array_equal(runs[0], runs[1])
    other = best_response(
        np.zeros((20, 3)), problem, UniformPrior(), 0.1, 200, agent_rng(5, "cf2", 3)
    )
    assert not np.array_equal(runs[0], other.A_bar)


def test_closed_loop_prior_plugs_in_and_is_not_counted_twice():
    # The policy alone flies to the goal; the mean is a residual, so with beta = 0 (uniform
    # weights) and a zero-mean perturbation the residual stays near zero rather than
    # accumulating the policy's action update after update.
    prior = GoalSeekingPrior(gain=1.0, sigma=0.3)
    problem = open_problem(goal=(3.0, 1.0, 1.0))
    rng = np.random.default_rng(0)
    A = np.zeros((20, 3))
    for _ in range(10):
        A = best_response(A, problem, prior, 0.0, 4000, rng).A_bar
    assert np.abs(A).max() < 0.05
    actions, pos = plan_rollout(problem.x0, A, prior, problem.goal, LIMITS)
    assert np.linalg.norm(pos[-1] - problem.goal) < 0.1
    assert np.linalg.norm(actions, axis=1).max() <= LIMITS.speed_max_mps + 1e-12


def head_on(order, seed):
    ids = ["cf1", "cf2"]
    starts = np.array([[1.0, 5.0, 2.0], [9.0, 5.0, 2.0]])
    goals = starts[::-1].copy()
    agents = [AgentParams(beta=0.1, prior=UniformPrior(), num_samples=200) for _ in ids]
    cfg = EpisodeConfig(steps=80, n_ibr=3, n_up=1, order=order, seed=seed)
    return run_episode(ids, starts, goals, agents, OPEN, LIMITS, WEIGHTS, cfg), goals


@pytest.mark.parametrize("order", ["sequential", "simultaneous"])
@pytest.mark.parametrize("seed", [0, 1])
def test_both_orders_resolve_a_head_on_crossing(order, seed):
    result, goals = head_on(order, seed)
    metrics = evaluate_trajectory(World(OPEN, 0.07), result.positions, goals)
    assert (result.reached_step > 0).all(), result.positions[-1]
    assert metrics.collision_steps.sum() == 0
    # They kept their distance all the way, not just the physical minimum.
    gaps = np.linalg.norm(result.positions[:, 0] - result.positions[:, 1], axis=1)
    assert gaps.min() > 0.3


def test_orders_differ_and_each_is_deterministic():
    seq1, _ = head_on("sequential", 0)
    seq2, _ = head_on("sequential", 0)
    sim, _ = head_on("simultaneous", 0)
    np.testing.assert_array_equal(seq1.positions, seq2.positions)
    assert not np.array_equal(seq1.positions, sim.positions)


def test_sequential_round_sees_earlier_agents_updates():
    # One round, agent 0 first: in sequential order agent 1 answers agent 0's *new* plan, so
    # its result differs from the simultaneous one, while agent 0's result is the same.
    states = np.array([[1.0, 5.0, 2.0], [3.0, 5.0, 2.0]])
    goals = np.array([[5.0, 5.0, 2.0], [-0.0 + 1.5, 5.0, 2.0]])
    agents = [AgentParams(0.1, UniformPrior(), 300)] * 2
    out = {}
    for order in ("sequential", "simultaneous"):
        rngs = [agent_rng(0, "a", 0), agent_rng(0, "b", 0)]
        out[order] = iterated_best_response(
            states,
            goals,
            np.zeros((2, 20, 3)),
            agents,
            OPEN,
            LIMITS,
            WEIGHTS,
            rngs,
            n_ibr=1,
            n_up=1,
            order=order,
        )
    np.testing.assert_array_equal(out["sequential"].A_bars[0], out["simultaneous"].A_bars[0])
    assert not np.array_equal(out["sequential"].A_bars[1], out["simultaneous"].A_bars[1])


def test_episode_shifts_the_plan_and_stops_at_the_goal():
    agents = [AgentParams(0.1, UniformPrior(), 200)]
    cfg = EpisodeConfig(steps=80, n_ibr=1, n_up=2, seed=0, goal_tolerance_m=0.3)
    res = run_episode(
        ["cf1"],
        np.array([[1.0, 1.0, 1.0]]),
        np.array([[4.0, 1.0, 1.0]]),
        agents,
        OPEN,
        LIMITS,
        WEIGHTS,
        cfg,
    )
    assert 15 <= res.steps < 80  # 3 m at <= 1 m/s takes at least 15 steps of 0.2 s
    assert res.reached_step[0] == res.steps
    assert res.positions.shape == (res.steps + 1, 1, 3)
    np.testing.assert_allclose(np.diff(res.positions, axis=0), LIMITS.dt_s * res.actions)


def test_bad_arguments_are_refused():
    problem = open_problem()
    with pytest.raises(ValueError, match="D must be"):
        best_response(np.zeros((20, 3)), problem, UniformPrior(), 0.1, 0, np.random.default_rng())
    with pytest.raises(ValueError, match="order"):
        iterated_best_response(
            np.zeros((1, 3)),
            np.ones((1, 3)),
            np.zeros((1, 20, 3)),
            [AgentParams(0.1, UniformPrior(), 10)],
            OPEN,
            LIMITS,
            WEIGHTS,
            [np.random.default_rng()],
            order="random",
        )
