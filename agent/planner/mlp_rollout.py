"""Compiled closed-loop rollouts for priors whose policy is a two-hidden-layer MLP.

Algorithm 1 (lines 11-12) asks the policy for an action at every step of every sample. Calling
onnxruntime once per step costs about 1.4 ms per update at D=400, H=20; this kernel runs the
same MLP inside the rollout, fused with the dynamics and the step costs. onnxruntime stays the
reference executor for any model; `agent.priors.informed` extracts the weights only from graphs
of exactly this shape, and the tests check that both executors agree.

The policy's observation is ``[p, g, g - p]`` (`agent.priors.layout`), so its first layer is
``p @ (W1[0:3] - W1[6:9]) + g @ (W1[3:6] + W1[6:9]) + b1``: the goal part is the same for every
sample and is computed once per update, leaving a 3 -> hidden layer per sample and step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np

from agent.planner.utility import add_step_cost, speed_scale

# Rational approximation of tanh on float32: Eigen's `generic_fast_tanh_float`
# (Eigen/src/Core/MathFunctionsImpl.h), a 13/6 odd rational minimax fit on [-7.9053, 7.9053],
# clamped outside. Measured here: max abs error 4e-7 against float64 tanh. Unlike libm's tanhf it
# vectorises, and tanh is most of the MLP's non-matmul cost.
_TANH_CLAMP = np.float32(7.90531110763549805)
_A = [
    np.float32(c)
    for c in (
        4.89352455891786e-03,
        6.37261928875436e-04,
        1.48572235717979e-05,
        5.12229709037114e-08,
        -8.60467152213735e-11,
        2.00018790482477e-13,
        -2.76076847742355e-16,
    )
]
_B = [
    np.float32(c)
    for c in (
        4.89352518554385e-03,
        2.26843463243900e-03,
        1.18534705686654e-04,
        1.19825839466702e-06,
    )
]
A1, A3, A5, A7, A9, A11, A13 = _A
B0, B2, B4, B6 = _B


@nb.njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def fast_tanh(x):
    x = min(max(x, -_TANH_CLAMP), _TANH_CLAMP)
    x2 = x * x
    p = A13
    p = p * x2 + A11
    p = p * x2 + A9
    p = p * x2 + A7
    p = p * x2 + A5
    p = p * x2 + A3
    p = p * x2 + A1
    q = B6
    q = q * x2 + B4
    q = q * x2 + B2
    q = q * x2 + B0
    return x * p / q


@dataclass(frozen=True)
class MLPWeights:
    """A policy ``obs (9) -> h1 -> h2 -> action (3)``, weights stored as ``x @ W + b``.

    Attributes:
        W1: (9, n1) float32. b1: (n1,). W2: (n1, n2). b2: (n2,). W3: (n2, 3). b3: (3,).
        relu: hidden activation is ReLU if True, tanh otherwise.
        clip_mps: the output is clipped to ``[-clip_mps, clip_mps]`` per component (inf: none).
    """

    W1: np.ndarray
    b1: np.ndarray
    W2: np.ndarray
    b2: np.ndarray
    W3: np.ndarray
    b3: np.ndarray
    relu: bool = False
    clip_mps: float = np.inf

    def __post_init__(self) -> None:
        for name in ("W1", "b1", "W2", "b2", "W3", "b3"):
            object.__setattr__(
                self, name, np.ascontiguousarray(getattr(self, name), dtype=np.float32)
            )
        n1, n2 = self.W1.shape[1], self.W2.shape[1]
        shapes = {
            "W1": (9, n1),
            "b1": (n1,),
            "W2": (n1, n2),
            "b2": (n2,),
            "W3": (n2, 3),
            "b3": (3,),
        }
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise ValueError(
                    f"MLPWeights: {name} has shape {getattr(self, name).shape}, expected {shape}"
                )

    def first_layer(self, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(3, n1) weights on p and (n1,) offset for ``goal``: the folded first layer."""
        W1 = self.W1.astype(np.float64)
        Wp = W1[0:3] - W1[6:9]
        c = np.asarray(goal, dtype=np.float64) @ (W1[3:6] + W1[6:9]) + self.b1
        return np.ascontiguousarray(Wp, dtype=np.float32), np.ascontiguousarray(c, dtype=np.float32)

    def policy(self, goal: np.ndarray) -> MLPPolicy:
        """The kernels' arguments for this policy steering to ``goal``."""
        Wp, c1 = self.first_layer(goal)
        clip = np.float32(min(self.clip_mps, 3e38))
        return MLPPolicy(Wp, c1, self.W2, self.b2, self.W3, self.b3, self.relu, clip)


class MLPPolicy(NamedTuple):
    """An `MLPWeights` policy with its first layer folded for one goal, as the kernels take it.

    Attributes:
        Wp: (3, n1) float32 weights on the position. c1: (n1,) float32 goal part and bias.
        W2, b2, W3, b3: the other layers (float32). relu: ReLU hidden layers, else tanh.
        clip: float32 per-component output clip [m/s].
    """

    Wp: np.ndarray
    c1: np.ndarray
    W2: np.ndarray
    b2: np.ndarray
    W3: np.ndarray
    b3: np.ndarray
    relu: bool
    clip: np.float32


@nb.njit(cache=True, fastmath=True, error_model="numpy", nogil=True)
def _activate(h, b, relu):
    # Flat loops over contiguous memory, one per activation, so that each vectorises.
    n, m = h.shape
    f = h.reshape(-1)
    if relu:
        for d in range(n):
            for j in range(m):
                f[d * m + j] = max(f[d * m + j] + b[j], np.float32(0.0))
    else:
        for d in range(n):
            for j in range(m):
                f[d * m + j] = fast_tanh(f[d * m + j] + b[j])


@nb.njit(cache=True, fastmath=True, error_model="numpy", nogil=True)
def _forward(px, py, pz, policy, h1, h2, out):
    """out (D, 3) = the MLP's actions at positions (px, py, pz) (float64 [m])."""
    Wp, c1, W2, b2, W3, b3, relu, clip = policy
    D = px.shape[0]
    n1 = Wp.shape[1]
    for d in range(D):
        x, y, z = np.float32(px[d]), np.float32(py[d]), np.float32(pz[d])
        for j in range(n1):
            h1[d, j] = x * Wp[0, j] + y * Wp[1, j] + z * Wp[2, j]
    _activate(h1, c1, relu)
    np.dot(h1, W2, h2)
    _activate(h2, b2, relu)
    np.dot(h2, W3, out)
    for d in range(D):
        for c in range(3):
            out[d, c] = min(max(out[d, c] + b3[c], -clip), clip)


@nb.njit(cache=True, fastmath=True, error_model="numpy", nogil=True)
def mlp_policy_actions(P, policy):
    """Policy actions for positions P (N, 3) float64 [m]; returns (N, 3) float64 [m/s]."""
    N = P.shape[0]
    h1 = np.empty((N, policy.Wp.shape[1]), np.float32)
    h2 = np.empty((N, policy.W2.shape[1]), np.float32)
    out = np.empty((N, 3), np.float32)
    _forward(P[:, 0].copy(), P[:, 1].copy(), P[:, 2].copy(), policy, h1, h2, out)
    return out.astype(np.float64)


@nb.njit(cache=True, fastmath=True, error_model="numpy", nogil=True)
def mlp_closed_loop_utilities(x0, A_bar, dA, goal, policy, world, dyn, rew):
    """Utilities of D closed-loop rollouts ``a = pi(s) + A_bar + dA`` (Algorithm 1, l.8-16).

    Args:
        x0: (3,) start [m]. A_bar: (H, 3) residual mean [m/s]. dA: (H, 3, D) perturbations.
        goal: (3,) [m]. policy: `MLPPolicy` folded for this goal. world, dyn, rew: as in
            `agent.planner.utility.open_loop_utilities`.

    Returns:
        (D,) float64 utilities.
    """
    dt, vmin, vmax = dyn
    H = A_bar.shape[0]
    D = dA.shape[2]
    px = np.full(D, x0[0])
    py = np.full(D, x0[1])
    pz = np.full(D, x0[2])
    U = np.zeros(D)
    h1 = np.empty((D, policy.Wp.shape[1]), np.float32)
    h2 = np.empty((D, policy.W2.shape[1]), np.float32)
    pi = np.empty((D, 3), np.float32)
    for k in range(H):
        _forward(px, py, pz, policy, h1, h2, pi)  # l.11: pi(s, g)
        mx, my, mz = A_bar[k, 0], A_bar[k, 1], A_bar[k, 2]
        for d in range(D):  # l.12: a = pi(s, g) + A_bar + eps
            ax = pi[d, 0] + mx + dA[k, 0, d]
            ay = pi[d, 1] + my + dA[k, 1, d]
            az = pi[d, 2] + mz + dA[k, 2, d]
            s = speed_scale(ax, ay, az, dt, vmin, vmax)
            px[d] += s * ax
            py[d] += s * ay
            pz[d] += s * az
        add_step_cost(k, px, py, pz, U, goal, world, rew)
    return U


# Not fastmath: the commands must equal `clip_speed`'s to the last bit, because the world clips
# what it executes again and a lockstep run must reproduce the in-process one exactly.
@nb.njit(cache=True, error_model="numpy", nogil=True)
def mlp_closed_loop_plan(x0, A_bar, policy, dyn):
    """The plan a residual mean stands for under an MLP policy: ``a = clip(pi(s) + A_bar)``
    step by step from ``x0``; the same floats as `plan_rollout`'s loop through `Prior.act` and
    `clip_speed`, in one call.

    Returns:
        ``(actions, positions)``: (H, 3) feasible commands [m/s] and (H, 3) positions [m].
    """
    dt, vmin, vmax = dyn
    H = A_bar.shape[0]
    px, py, pz = np.full(1, x0[0]), np.full(1, x0[1]), np.full(1, x0[2])
    h1 = np.empty((1, policy.Wp.shape[1]), np.float32)
    h2 = np.empty((1, policy.W2.shape[1]), np.float32)
    pi = np.empty((1, 3), np.float32)
    actions = np.empty((H, 3))
    positions = np.empty((H, 3))
    for k in range(H):
        _forward(px, py, pz, policy, h1, h2, pi)
        ax = np.float64(pi[0, 0]) + A_bar[k, 0]
        ay = np.float64(pi[0, 1]) + A_bar[k, 1]
        az = np.float64(pi[0, 2]) + A_bar[k, 2]
        n = np.sqrt(ax * ax + ay * ay + az * az)
        scale = 1.0
        if n > vmax:
            scale = vmax / n
        elif n < vmin and n > 0.0:
            scale = vmin / n
        ax, ay, az = ax * scale, ay * scale, az * scale
        actions[k, 0], actions[k, 1], actions[k, 2] = ax, ay, az
        px[0] = px[0] + dt * ax
        py[0] = py[0] + dt * ay
        pz[0] = pz[0] + dt * az
        positions[k, 0], positions[k, 1], positions[k, 2] = px[0], py[0], pz[0]
    return actions, positions
