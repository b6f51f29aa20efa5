"""Benchmark the best-response update (the planner's hot path) against pytorch_mppi.

Both sides solve the same problem: one agent, D samples over H steps, peers' predicted
trajectories, 20 spheres, the same single-integrator dynamics and the same reward (goal distance,
sphere, bound and peer penalties). Ours is `agent.planner.best_response` with the uniform prior;
the reference is ``pytorch_mppi.MPPI.command()``. They are timed in alternating blocks in one
run, so machine noise hits both alike, and the table reports the ratio.

    python benchmarks/planner.py            # table
    python benchmarks/planner.py --json     # {"cases": [{"name", "D", "H", "agents", ...}]}
    python benchmarks/planner.py --quick    # fewer repetitions
    python benchmarks/planner.py --no-reference   # ours only (no torch needed)

The informed prior's update is measured the same way against its own reference: the same model
run by onnxruntime once per rollout step (the executor for any model) against the compiled
executor fused into the rollout kernel, for the shipped 2x32 policy and for a 2x64 one.

The pytorch_mppi reference needs the ``bench`` extra: ``pip install -e '.[bench]'``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.planner import AgentProblem, Limits, Obstacles, UtilityWeights, best_response
from agent.priors import UniformPrior
from agent.priors.informed import InformedPrior, default_model_path


@dataclass(frozen=True)
class Case:
    name: str
    D: int
    H: int
    agents: int
    spheres: int = 20


def make_problem(case: Case, seed: int = 0) -> tuple[AgentProblem, np.ndarray]:
    """A seeded problem: the agent crosses a 10 x 10 x 4 m world with spheres and peers.

    The peers fly along the agent's own route, within a metre of it, so every peer is near the
    sample cloud and really costs work: this is the crowded case, not one that pruning hides.
    """
    rng = np.random.default_rng(seed)
    spheres = np.c_[
        rng.uniform(1, 9, (case.spheres, 2)),
        rng.uniform(0.5, 3.5, case.spheres),
        rng.uniform(0.3, 0.8, case.spheres),
    ]
    obstacles = Obstacles(spheres=spheres, bounds=[0, 0, 0, 10, 10, 4])
    x0, goal = np.array([1.0, 1.0, 1.5]), np.array([9.0, 9.0, 2.0])
    steps = np.arange(1, case.H + 1)[None, :, None]
    heading = (goal - x0) / np.linalg.norm(goal - x0)
    offsets = rng.uniform(-1.0, 1.0, (case.agents - 1, 1, 3))
    speeds = rng.uniform(0.3, 1.0, (case.agents - 1, 1, 1))
    peers = np.ascontiguousarray(x0 + offsets + 0.2 * speeds * steps * heading)
    problem = AgentProblem(
        x0=x0,
        goal=goal,
        obstacles=obstacles,
        limits=Limits(),
        weights=UtilityWeights(),
        peers=peers,
    )
    A_bar = rng.uniform(-0.5, 0.5, (case.H, 3))
    return problem, A_bar


def ours(case: Case, beta: float = 0.1) -> Callable[[], None]:
    problem, A_bar = make_problem(case)
    prior = UniformPrior()
    rng = np.random.default_rng(1)
    state = {"A": A_bar}

    def step() -> None:
        state["A"] = best_response(state["A"], problem, prior, beta, case.D, rng).A_bar

    return step


def reference(case: Case, beta: float = 0.1) -> Callable[[], None]:
    import torch  # the bench extra
    from pytorch_mppi import MPPI

    problem, A_bar = make_problem(case)
    dtype = torch.float32
    lim, w, obs = problem.limits, problem.weights, problem.obstacles
    goal = torch.tensor(problem.goal, dtype=dtype)
    centres = torch.tensor(obs.spheres[:, :3], dtype=dtype)
    R2 = torch.tensor((obs.spheres[:, 3] + w.safety_radius_m) ** 2, dtype=dtype)
    lo = torch.tensor(obs.bounds[:3] + w.safety_radius_m, dtype=dtype)
    hi = torch.tensor(obs.bounds[3:] - w.safety_radius_m, dtype=dtype)
    peers = torch.tensor(problem.peers, dtype=dtype)  # (P, H, 3)
    S2 = w.separation_m**2

    def dynamics(state, u, t):
        n = torch.linalg.norm(u, dim=1, keepdim=True)
        u = u * torch.clamp(lim.speed_max_mps / n.clamp_min(1e-12), max=1.0)
        return state + lim.dt_s * u

    def running_cost(state, u, t):
        c = w.goal_weight * torch.linalg.norm(state - goal, dim=1)
        d2 = ((state[:, None, :] - centres[None]) ** 2).sum(-1)
        c = c + w.collision_weight * torch.where(d2 < R2, 1 + (R2 - d2) / R2, 0).sum(1)
        c = c + w.collision_weight * ((state < lo) | (state > hi)).any(1)
        if peers.shape[0]:
            q2 = ((state[:, None, :] - peers[:, int(t)][None]) ** 2).sum(-1)
            c = c + w.collision_weight * torch.where(q2 < S2, 1 + (S2 - q2) / S2, 0).sum(1)
        return c

    sigma = 1.0 / np.sqrt(3.0)  # the standard deviation of our uniform(-1, 1) prior
    mppi = MPPI(
        dynamics,
        running_cost,
        nx=3,
        noise_sigma=torch.eye(3, dtype=dtype) * sigma**2,
        num_samples=case.D,
        horizon=case.H,
        lambda_=1.0 / beta,
        u_min=torch.full((3,), -1.0, dtype=dtype),
        u_max=torch.full((3,), 1.0, dtype=dtype),
        U_init=torch.tensor(A_bar, dtype=dtype),
        step_dependent_dynamics=True,
    )
    x0 = torch.tensor(problem.x0, dtype=dtype)

    def step() -> None:
        mppi.command(x0, shift_nominal_trajectory=False)

    return step


def informed(case: Case, model: Path, executor: str, beta: float = 0.1) -> Callable[[], None]:
    problem, A_bar = make_problem(case)
    prior = InformedPrior(model=model, sigma_mps=0.5, executor=executor)
    rng = np.random.default_rng(1)
    state = {"A": A_bar}

    def step() -> None:
        state["A"] = best_response(state["A"], problem, prior, beta, case.D, rng).A_bar

    return step


def random_mlp_onnx(path: Path, hidden: int, seed: int = 0) -> Path:
    """A 9-hidden-hidden-3 tanh MLP in the exported graph shape, with random weights."""
    rng = np.random.default_rng(seed)
    dims, inits, nodes, prev = [9, hidden, hidden, 3], [], [], "obs"
    for i in range(3):
        W = rng.normal(0, 1 / np.sqrt(dims[i]), (dims[i + 1], dims[i])).astype(np.float32)
        inits += [
            numpy_helper.from_array(W, f"W{i}"),
            numpy_helper.from_array(np.zeros(dims[i + 1], np.float32), f"b{i}"),
        ]
        nodes.append(helper.make_node("Gemm", [prev, f"W{i}", f"b{i}"], [f"g{i}"], transB=1))
        prev = f"g{i}"
        if i < 2:
            nodes.append(helper.make_node("Tanh", [prev], [f"t{i}"]))
            prev = f"t{i}"
    inits += [
        numpy_helper.from_array(np.array(v, np.float32), n) for n, v in (("lo", -1.0), ("hi", 1.0))
    ]
    nodes.append(helper.make_node("Clip", [prev, "lo", "hi"], ["action"]))
    graph = helper.make_graph(
        nodes,
        "policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", 9])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", 3])],
        initializer=inits,
    )
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(path))
    return path


def time_alternating(
    fns: dict[str, Callable[[], None]], reps: int, blocks: int
) -> dict[str, float]:
    """Median milliseconds per call, measured in alternating blocks of ``reps`` calls."""
    for f in fns.values():  # warm-up: JIT compilation, allocator, caches
        for _ in range(20):
            f()
    samples: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(blocks):
        for name, f in fns.items():
            for _ in range(reps):
                t0 = time.perf_counter()
                f()
                samples[name].append(time.perf_counter() - t0)
    return {k: 1e3 * statistics.median(v) for k, v in samples.items()}


MAIN = Case("main (D=400, H=20, 5 agents, 20 spheres)", 400, 20, 5)
SWEEP_D = [Case(f"D={d}", d, 20, 5) for d in (100, 200, 400, 800, 1600)]
SWEEP_N = [Case(f"agents={n}", 400, 20, n) for n in (1, 2, 5, 10, 20)]


def fit_linear(x: list[float], y: list[float]) -> tuple[float, float, float]:
    """Least-squares line y = a + b x; returns (a, b, r2)."""
    b, a = np.polyfit(x, y, 1)
    pred = a + b * np.asarray(x)
    ss_res = float(np.sum((np.asarray(y) - pred) ** 2))
    ss_tot = float(np.sum((np.asarray(y) - np.mean(y)) ** 2))
    return float(a), float(b), 1.0 - ss_res / ss_tot if ss_tot else 1.0


def _reference_missing() -> str:
    """Why the reference cannot run ("" if it can): pytorch_mppi and torch are the bench extra."""
    try:
        import pytorch_mppi  # noqa: F401  (the bench extra)
        import torch  # noqa: F401  (the bench extra)
    except ImportError as e:
        return str(e)
    return ""


def time_cases(with_ref: bool, reps: int, blocks: int) -> list[dict]:
    """Ours (and pytorch_mppi with ``with_ref``) on `MAIN`, `SWEEP_D` and `SWEEP_N` [ms]."""
    cases = []
    for case in [MAIN, *SWEEP_D, *SWEEP_N]:
        fns = {"ours": ours(case)}
        if with_ref:
            fns["ref"] = reference(case)
        t = time_alternating(fns, reps, blocks)
        ref = t.get("ref")
        cases.append(
            {
                "name": case.name,
                "D": case.D,
                "H": case.H,
                "agents": case.agents,
                "ours_ms": round(t["ours"], 4),
                "pytorch_mppi_ms": None if ref is None else round(ref, 4),
                "ratio": None if ref is None else round(ref / t["ours"], 2),
            }
        )
    return cases


def time_informed(reps: int, blocks: int) -> list[dict]:
    """The informed prior on `MAIN`, compiled against onnxruntime, for two model sizes [ms]."""
    informed_cases = []
    with tempfile.TemporaryDirectory() as tmp:
        models = [
            ("shipped 2x32", default_model_path(), 32),
            ("2x64 (random weights)", random_mlp_onnx(Path(tmp) / "mlp64.onnx", 64), 64),
        ]
        for label, model, hidden in models:
            fns = {
                "compiled": informed(MAIN, model, "compiled"),
                "onnxruntime": informed(MAIN, model, "onnxruntime"),
            }
            t = time_alternating(fns, reps, blocks)
            informed_cases.append(
                {
                    "name": f"informed {label}",
                    "D": MAIN.D,
                    "H": MAIN.H,
                    "agents": MAIN.agents,
                    "hidden": hidden,
                    "compiled_ms": round(t["compiled"], 4),
                    "onnxruntime_ms": round(t["onnxruntime"], 4),
                    "ratio": round(t["onnxruntime"] / t["compiled"], 2),
                }
            )
    return informed_cases


def print_table(cases: list[dict], informed_cases: list[dict], lin_d: tuple, lin_n: tuple) -> None:
    print(f"{'case':<44} {'ours ms':>9} {'pytorch_mppi ms':>16} {'ratio':>7}")
    for c in cases:
        ref = "-" if c["pytorch_mppi_ms"] is None else f"{c['pytorch_mppi_ms']:.3f}"
        ratio = "-" if c["ratio"] is None else f"{c['ratio']:.1f}x"
        print(f"{c['name']:<44} {c['ours_ms']:>9.3f} {ref:>16} {ratio:>7}")
    head = "informed prior (D=400, H=20, 5 agents)"
    print(f"\n{head:<44} {'compiled ms':>11} {'onnxruntime ms':>15} {'ratio':>7}")
    for c in informed_cases:
        ms = f"{c['compiled_ms']:>11.3f} {c['onnxruntime_ms']:>15.3f}"
        print(f"{c['name']:<44} {ms} {c['ratio']:>6.1f}x")
    print(
        f"\nours vs D:      {lin_d[0]:.3f} ms + {1e3 * lin_d[1]:.3f} us/sample, "
        f"R^2 = {lin_d[2]:.4f}"
    )
    print(
        f"ours vs agents: {lin_n[0]:.3f} ms + {1e3 * lin_n[1]:.3f} us/agent,  R^2 = {lin_n[2]:.4f}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (noisier)")
    ap.add_argument("--no-reference", action="store_true", help="time ours only")
    args = ap.parse_args(argv)
    reps, blocks = (10, 3) if args.quick else (40, 5)
    with_ref = not args.no_reference
    if with_ref and (missing := _reference_missing()):
        print(
            f"benchmark: the reference needs the bench extra ({missing}); "
            "pip install -e '.[bench]', or pass --no-reference",
            file=sys.stderr,
        )
        return 2
    cases = time_cases(with_ref, reps, blocks)
    informed_cases = time_informed(reps, blocks)
    by = {c["name"]: c for c in cases}
    lin_d = fit_linear([c.D for c in SWEEP_D], [by[c.name]["ours_ms"] for c in SWEEP_D])
    lin_n = fit_linear([c.agents for c in SWEEP_N], [by[c.name]["ours_ms"] for c in SWEEP_N])
    if args.json:
        linear = ("a_ms", "b_ms", "r2")
        print(
            json.dumps(
                {
                    "cases": cases,
                    "informed_cases": informed_cases,
                    "linear_in_D": dict(zip(linear, lin_d, strict=True)),
                    "linear_in_agents": dict(zip(linear, lin_n, strict=True)),
                }
            )
        )
        return 0
    print_table(cases, informed_cases, lin_d, lin_n)
    return 0


if __name__ == "__main__":
    sys.exit(main())
