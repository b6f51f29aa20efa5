"""The compiled kernels against the plain NumPy reference, on random inputs."""

import numpy as np
import pytest

from agent.planner import Limits, Obstacles, UtilityWeights, rollout, trajectory_utility
from agent.planner.best_response import AgentProblem, sample_utilities
from agent.priors import GaussianPrior, UniformPrior
from tests.agent.planner.toys import GoalSeekingPrior


def random_problem(rng, n_spheres=20, n_boxes=4, n_peers=4, H=20):
    spheres = np.c_[rng.uniform(0, 10, (n_spheres, 3)), rng.uniform(0.2, 1.0, n_spheres)]
    lo = rng.uniform(0, 8, (n_boxes, 3))
    boxes = np.c_[lo, lo + rng.uniform(0.2, 2.0, (n_boxes, 3))]
    obstacles = Obstacles(spheres=spheres, boxes=boxes, bounds=[0, 0, 0, 10, 10, 4])
    limits = Limits(
        dt_s=rng.uniform(0.1, 0.3),
        speed_min_mps=rng.choice([0.0, 0.2]),
        speed_max_mps=rng.uniform(0.5, 2.0),
    )
    weights = UtilityWeights(
        goal_weight=rng.uniform(1, 20),
        collision_weight=rng.uniform(10, 500),
        safety_radius_m=rng.uniform(0.1, 0.5),
        separation_m=rng.uniform(0.2, 1.0),
    )
    peers = rng.uniform(0, 10, (n_peers, H, 3)) if n_peers else np.zeros((0, H, 3))
    return AgentProblem(
        x0=rng.uniform(1, 9, 3),
        goal=rng.uniform(1, 9, 3),
        obstacles=obstacles,
        limits=limits,
        weights=weights,
        peers=peers,
    )


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("n_peers", [0, 4])
def test_open_loop_kernel_matches_numpy(seed, n_peers):
    rng = np.random.default_rng(seed)
    H, D = 20, 300
    problem = random_problem(rng, n_peers=n_peers, H=H)
    A_bar = rng.uniform(-1, 1, (H, 3))
    dA = UniformPrior(half_width_mps=1.5).perturbations(rng, D, H)
    U = sample_utilities(A_bar, dA, problem, UniformPrior())
    positions = rollout(problem.x0, A_bar[None] + dA.transpose(2, 0, 1), problem.limits)
    U_ref = trajectory_utility(
        positions, problem.goal, problem.obstacles, problem.weights, problem.peers
    )
    np.testing.assert_allclose(U, U_ref, rtol=1e-10, atol=1e-8)
    # The inputs reach every cost term, so the comparison is not vacuous.
    assert (U_ref < -problem.weights.goal_weight * 50).any()


def test_kernel_covers_points_inside_boxes_and_outside_bounds():
    obstacles = Obstacles(boxes=[[2, 2, 0, 3, 3, 4]], bounds=[0, 0, 0, 10, 10, 4])
    problem = AgentProblem(
        x0=np.array([1.0, 2.5, 1.0]),
        goal=np.array([9.0, 2.5, 1.0]),
        obstacles=obstacles,
        limits=Limits(),
        weights=UtilityWeights(),
    )
    H, D = 30, 64
    A_bar = np.tile([1.0, 0.0, 0.0], (H, 1))  # straight through the box and out of the world
    dA = np.zeros((H, 3, D))
    dA[:, 2, : D // 2] = -0.9  # half of the samples also sink through the floor
    U = sample_utilities(A_bar, np.ascontiguousarray(dA), problem, UniformPrior())
    pos = rollout(problem.x0, A_bar[None] + dA.transpose(2, 0, 1), problem.limits)
    U_ref = trajectory_utility(pos, problem.goal, obstacles, problem.weights)
    np.testing.assert_allclose(U, U_ref, rtol=1e-10)
    assert U[0] < U[-1]  # the sinking samples pay for leaving the bounds


@pytest.mark.parametrize("seed", range(3))
def test_closed_loop_kernel_matches_numpy(seed):
    rng = np.random.default_rng(100 + seed)
    H, D = 15, 128
    problem = random_problem(rng, H=H)
    prior = GoalSeekingPrior(gain=0.8)
    A_bar = rng.uniform(-0.5, 0.5, (H, 3))
    dA = prior.perturbations(rng, D, H)
    U = sample_utilities(A_bar, dA, problem, prior)
    # Reference: the closed loop written out sample by sample.
    from agent.planner import clip_speed

    U_ref = np.empty(D)
    for d in range(D):
        s = problem.x0.copy()
        traj = []
        for k in range(H):
            a = prior.act(s[None], problem.goal)[0] + A_bar[k] + dA[k, :, d]
            s = s + problem.limits.dt_s * clip_speed(a, problem.limits)
            traj.append(s)
        U_ref[d] = trajectory_utility(
            np.array(traj), problem.goal, problem.obstacles, problem.weights, problem.peers
        )
    np.testing.assert_allclose(U, U_ref, rtol=1e-10, atol=1e-8)


def test_gaussian_perturbations_have_the_stated_spread():
    dA = GaussianPrior(sigma_mps=0.5, eps_mps=0.0).perturbations(np.random.default_rng(0), 4000, 20)
    assert dA.shape == (20, 3, 4000) and dA.flags.c_contiguous
    assert dA.std() == pytest.approx(0.5, rel=0.02)


@pytest.mark.parametrize("seed", range(5))
def test_the_plan_kernel_matches_the_closed_loop_step_by_step(seed):
    # plan_rollout runs an MLP prior's closed loop in one kernel call; it must fly the plan
    # that the policy and the residual give step by step through Prior.act.
    from agent.planner.best_response import plan_rollout
    from agent.planner.dynamics import clip_speed
    from agent.priors.spec import parse_prior_spec

    prior = parse_prior_spec("informed:sigma=0.5").load()
    assert prior.compiled_policy(np.zeros(3)) is not None  # the kernel path is the one tested
    rng = np.random.default_rng(seed)
    lim = Limits(dt_s=0.2, speed_min_mps=0.1, speed_max_mps=1.0)
    x0, goal = rng.uniform([1, 1, 0.5], [9, 9, 3.5], (2, 3))
    A = rng.normal(0.0, 0.8, (20, 3))
    actions, positions = plan_rollout(x0, A, prior, goal, lim)
    s = x0.copy()
    for k in range(20):
        a = clip_speed(prior.act(s[None], goal)[0] + A[k], lim)
        s = s + lim.dt_s * a
        # The same floats exactly: the world clips again, and lockstep must equal in-process.
        np.testing.assert_array_equal(actions[k], a)
        np.testing.assert_array_equal(positions[k], s)
