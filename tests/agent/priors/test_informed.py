"""The informed prior: loading and checking models, both executors, the spec grammar."""

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from agent.planner import best_response
from agent.priors import PriorSpecError, load_prior, parse_prior_spec
from agent.priors.informed import (
    InformedPrior,
    PriorLoadError,
    default_model_path,
    load_policy_model,
)
from agent.priors.layout import OBS_LAYOUT, observation
from tests.agent.planner.toys import open_problem


def mlp_model(path, *, n_in=9, n_out=3, hidden=8, nan=False, extra_node=False, seed=0):
    """A small Gemm-Tanh-Gemm-Tanh-Gemm-Clip ONNX model written with onnx.helper (no torch)."""
    rng = np.random.default_rng(seed)
    dims = [n_in, hidden, hidden, n_out]
    inits, nodes, prev = [], [], "obs"
    for i in range(3):
        W = rng.normal(0, 0.5, (dims[i + 1], dims[i])).astype(np.float32)
        if nan and i == 2:
            W[0, 0] = np.nan
        b = rng.normal(0, 0.1, dims[i + 1]).astype(np.float32)
        inits += [numpy_helper.from_array(W, f"W{i}"), numpy_helper.from_array(b, f"b{i}")]
        nodes.append(helper.make_node("Gemm", [prev, f"W{i}", f"b{i}"], [f"g{i}"], transB=1))
        prev = f"g{i}"
        if i < 2:
            nodes.append(helper.make_node("Tanh", [prev], [f"t{i}"]))
            prev = f"t{i}"
    inits += [
        numpy_helper.from_array(np.array(-1.0, np.float32), "lo"),
        numpy_helper.from_array(np.array(1.0, np.float32), "hi"),
    ]
    out = "action" if not extra_node else "pre"
    nodes.append(helper.make_node("Clip", [prev, "lo", "hi"], [out]))
    if extra_node:
        inits.append(numpy_helper.from_array(np.array(0.5, np.float32), "half"))
        nodes.append(helper.make_node("Mul", ["pre", "half"], ["action"]))
    graph = helper.make_graph(
        nodes,
        "policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", n_in])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", n_out])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    helper.set_model_props(model, {"obs_layout": OBS_LAYOUT, "obs_units": "m"})
    onnx.save(model, str(path))
    return path


def test_shipped_model_loads_with_its_metadata():
    pm = load_policy_model(default_model_path())
    for key in (
        "obs_layout",
        "action_scale_mps",
        "dt_s",
        "train_seed",
        "train_steps",
        "source_sha256",
    ):
        assert key in pm.metadata, key
    assert pm.metadata["obs_layout"] == OBS_LAYOUT
    assert float(pm.metadata["dt_s"]) == 0.2
    assert pm.mlp is not None, "the shipped model should run on the compiled executor"
    prior = load_prior("informed")
    assert isinstance(prior, InformedPrior) and prior.executor == "compiled"
    assert prior.model_sha256 == pm.sha256 and len(pm.sha256) == 64


def test_policy_flies_toward_the_goal():
    prior = load_prior("informed:sigma=0")
    P = np.array([[1.0, 1.0, 1.0], [9.0, 9.0, 3.0]])
    a = prior.act(P, np.array([5.0, 5.0, 2.0]))
    to_goal = np.array([5.0, 5.0, 2.0]) - P
    cos = (a * to_goal).sum(1) / np.linalg.norm(a, axis=1) / np.linalg.norm(to_goal, axis=1)
    assert (cos > 0.95).all() and (np.linalg.norm(a, axis=1) > 0.8).all()


@pytest.mark.parametrize("path", [None, "mlp"])
def test_compiled_and_onnxruntime_executors_agree(tmp_path, path):
    model = default_model_path() if path is None else mlp_model(tmp_path / "m.onnx", hidden=16)
    fast = InformedPrior(model=model, sigma_mps=0.5, executor="compiled")
    ref = InformedPrior(model=model, sigma_mps=0.5, executor="onnxruntime")
    rng = np.random.default_rng(0)
    for _ in range(5):
        P, g = rng.uniform(-1, 11, (300, 3)), rng.uniform(0, 10, 3)
        np.testing.assert_allclose(fast.act(P, g), ref.act(P, g), atol=1e-5)
        np.testing.assert_allclose(
            ref.act(P, g), ref.model.run_onnxruntime(observation(P, g)), atol=0
        )
    # Whole updates: the fused kernel against the step-by-step onnxruntime rollout.
    problem = open_problem(goal=(6.0, 4.0, 2.0))
    A = rng.uniform(-0.3, 0.3, (20, 3))
    r_fast = best_response(A, problem, fast, 0.1, 200, np.random.default_rng(1))
    r_ref = best_response(A, problem, ref, 0.1, 200, np.random.default_rng(1))
    np.testing.assert_allclose(r_fast.utilities, r_ref.utilities, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(r_fast.A_bar, r_ref.A_bar, atol=1e-4)


def test_graphs_of_another_shape_fall_back_to_onnxruntime(tmp_path):
    path = mlp_model(tmp_path / "mul.onnx", extra_node=True)
    pm = load_policy_model(path)
    assert pm.mlp is None
    prior = InformedPrior(model=path, executor="auto")
    assert prior.executor == "onnxruntime" and prior.compiled_policy(np.zeros(3)) is None
    problem = open_problem()
    res = best_response(np.zeros((20, 3)), problem, prior, 0.1, 50, np.random.default_rng(0))
    assert np.isfinite(res.utilities).all()
    with pytest.raises(
        PriorLoadError, match=r"mul\.onnx: graph is not the Gemm-act-Gemm-act-Gemm shape"
    ):
        InformedPrior(model=path, executor="compiled")


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: p.write_bytes(b"this is not a model"), "not a valid ONNX model"),
        (lambda p: p.write_bytes(b""), "not a valid ONNX model"),
        (
            lambda p: mlp_model(p, n_in=7),
            "input 'obs' is tensor(float) of shape ['batch', 7], expected tensor(float) of shape [batch, 9]",
        ),
        (
            lambda p: mlp_model(p, n_out=2),
            "output 'action' is tensor(float) of shape ['batch', 2], expected tensor(float) of shape [batch, 3]",
        ),
        (
            lambda p: mlp_model(p, nan=True),
            "gives non-finite actions (NaN or inf) for 256 of 256 probe observations",
        ),
    ],
    ids=["not-onnx", "empty", "input-size", "output-size", "nan-output"],
)
def test_bad_models_are_refused_with_a_clear_error(tmp_path, make, message):
    path = tmp_path / "bad.onnx"
    make(path)
    with pytest.raises(PriorLoadError) as info:
        load_policy_model(path)
    assert str(info.value).startswith(f"{path}: ")
    assert message in str(info.value)


def test_missing_model_and_bad_metadata(tmp_path):
    with pytest.raises(PriorLoadError, match=r"nope\.onnx: cannot read model file"):
        load_policy_model(tmp_path / "nope.onnx")
    path = mlp_model(tmp_path / "m.onnx")
    model = onnx.load(str(path))
    helper.set_model_props(model, {"obs_layout": "x,y,z", "obs_units": "m"})
    onnx.save(model, str(path))
    with pytest.raises(PriorLoadError, match="obs_layout is 'x,y,z'"):
        load_policy_model(path)


def test_informed_spec_grammar(tmp_path):
    path = mlp_model(tmp_path / "m.onnx")
    spec = parse_prior_spec(f"informed:model={path},sigma=0.3")
    assert str(spec) == f"informed:model={path},sigma=0.3"
    prior = spec.load()
    assert prior.prior_id == str(spec) and prior.sigma_mps == 0.3
    assert str(parse_prior_spec("informed")) == "informed:sigma=0.5"
    assert parse_prior_spec({"kind": "informed", "sigma": 0.2}).load().sigma_mps == 0.2
    # Parsing builds nothing: a model on another computer parses; loading it is what fails.
    elsewhere = parse_prior_spec(f"informed:model={tmp_path / 'nope.onnx'}")
    assert elsewhere.model == str(tmp_path / "nope.onnx")
    with pytest.raises(
        PriorSpecError, match=r"prior spec 'informed:model=.*nope\.onnx,sigma=0.5': .*cannot read"
    ):
        elsewhere.load()
    with pytest.raises(PriorSpecError, match="sigma must be >= 0"):
        parse_prior_spec("informed:sigma=-1")


def test_exploration_noise_has_the_stated_spread():
    dA = load_prior("informed:sigma=0.4").perturbations(np.random.default_rng(0), 2000, 20)
    assert dA.shape == (20, 3, 2000) and dA.std() == pytest.approx(0.4, rel=0.02)
    assert not load_prior("informed:sigma=0").perturbations(np.random.default_rng(0), 10, 5).any()
