"""The informed prior (paper §IV-B): a goal-conditioned policy run closed-loop, plus noise epsilon.

The policy is an ONNX model (`agent.priors.layout` gives its input and output). It is loaded
with onnxruntime on one thread and checked against what the planner needs before it is used: a
file that is not ONNX, has the wrong input or output size, or gives non-finite actions is refused
with `PriorLoadError`, which names the file and the mismatch.

Two executors run the same model:

- ``onnxruntime``: the reference, for any model that passes the checks;
- ``compiled``: for models that are exactly the exported shape (Gemm, activation, Gemm,
  activation, Gemm, optional Clip), the weights run inside the planner's fused rollout kernel
  (`agent.planner.mlp_rollout`), about an order of magnitude faster. ``auto`` picks it when it
  can and otherwise falls back to onnxruntime.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np
import onnx
import onnxruntime as ort
from onnx import numpy_helper

from agent.planner.exploration import next_sigma
from agent.planner.mlp_rollout import MLPPolicy, MLPWeights, mlp_policy_actions
from agent.priors import sampling
from agent.priors.base import Prior, check_informed
from agent.priors.layout import ACT_DIM, OBS_DIM, OBS_LAYOUT, observation
from ibr_limits import MAX_MODEL_BYTES

Executor = Literal["auto", "compiled", "onnxruntime"]
DEFAULT_MODEL = "informed-v1.onnx"


class PriorLoadError(ValueError):
    """Raised when a model file cannot serve as a prior; the message names the file and why."""


def default_model_path() -> Path:
    """The shipped model, the default for ``informed``."""
    return Path(str(resources.files("agent.priors.models").joinpath(DEFAULT_MODEL)))


def _probe_observations() -> np.ndarray:
    """Positions and goals over a 10 x 10 x 4 m world and beyond, for the output check."""
    rng = np.random.default_rng(0)
    p = rng.uniform([-2, -2, -1], [12, 12, 5], size=(256, 3))
    g = rng.uniform([0, 0, 0], [10, 10, 4], size=(256, 3))
    return np.concatenate([p, g, g - p], axis=1).astype(np.float32)


@dataclass(frozen=True)
class PolicyModel:
    """A loaded, checked policy.

    Attributes:
        path: the file. sha256: its hash (hex). metadata: the model's custom metadata.
        mlp: the extracted weights when the graph has the compiled shape, else None.
    """

    path: Path
    sha256: str
    metadata: dict[str, str]
    mlp: MLPWeights | None
    _session: object = field(repr=False)
    _input: str = field(repr=False)

    def run_onnxruntime(self, obs: np.ndarray) -> np.ndarray:
        """(N, 3) float64 actions for (N, 9) observations, by onnxruntime."""
        (out,) = self._session.run(None, {self._input: np.ascontiguousarray(obs, dtype=np.float32)})
        return np.asarray(out, dtype=np.float64)


def _extract_mlp(model) -> MLPWeights | None:
    """Weights of a Gemm-act-Gemm-act-Gemm[-Clip] graph, or None for any other graph."""
    g = model.graph
    init = {t.name: numpy_helper.to_array(t) for t in g.initializer}
    consts = {}
    for n in g.node:
        if n.op_type == "Constant":
            for a in n.attribute:
                if a.name == "value":
                    consts[n.output[0]] = numpy_helper.to_array(a.t)
    nodes = [n for n in g.node if n.op_type != "Constant"]
    ops = [n.op_type for n in nodes]
    if ops not in (
        ["Gemm", "Tanh", "Gemm", "Tanh", "Gemm"],
        ["Gemm", "Tanh", "Gemm", "Tanh", "Gemm", "Clip"],
        ["Gemm", "Relu", "Gemm", "Relu", "Gemm"],
        ["Gemm", "Relu", "Gemm", "Relu", "Gemm", "Clip"],
    ):
        return None
    # The chain must be linear: each node consumes the previous node's output.
    prev = g.input[0].name
    for n in nodes:
        if n.input[0] != prev:
            return None
        prev = n.output[0]
    if prev != g.output[0].name:
        return None
    layers = []
    for n in (nodes[0], nodes[2], nodes[4]):
        attrs = {a.name: a for a in n.attribute}
        if (attrs.get("alpha", None) and attrs["alpha"].f != 1.0) or (
            attrs.get("beta", None) and attrs["beta"].f != 1.0
        ):
            return None
        if "transA" in attrs and attrs["transA"].i:
            return None
        if len(n.input) < 3 or n.input[1] not in init or n.input[2] not in init:
            return None
        W, b = init[n.input[1]], init[n.input[2]]
        if "transB" in attrs and attrs["transB"].i:
            W = W.T
        layers.append((W, b))
    clip = math.inf
    if ops[-1] == "Clip":
        n = nodes[-1]
        vals = [init.get(name, consts.get(name)) for name in n.input[1:3]]
        if len(vals) != 2 or any(v is None for v in vals):
            return None
        lo, hi = float(vals[0]), float(vals[1])
        if lo != -hi or hi <= 0:
            return None
        clip = hi
    try:
        return MLPWeights(*layers[0], *layers[1], *layers[2], relu=ops[1] == "Relu", clip_mps=clip)
    except ValueError:
        return None


def load_policy_model(path: str | Path) -> PolicyModel:
    """Load an ONNX policy and check it against the planner's needs.

    Raises:
        PriorLoadError: unreadable, not ONNX, wrong input/output, non-finite output, or metadata
            that contradicts the layout; the message names the file.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise PriorLoadError(f"{path}: cannot read model file ({e.strerror})") from None
    if len(data) > MAX_MODEL_BYTES:
        raise PriorLoadError(
            f"{path}: model is {len(data)} bytes, over the {MAX_MODEL_BYTES} byte cap"
        )
    try:
        model = onnx.load_from_string(data)
        onnx.checker.check_model(model)
    except Exception as e:  # onnx raises DecodeError, ValidationError and others
        raise PriorLoadError(
            f"{path}: not a valid ONNX model ({type(e).__name__}: {e})"[:500]
        ) from None
    sess, meta = _checked_session(path, data)
    pm = PolicyModel(
        path=path,
        sha256=hashlib.sha256(data).hexdigest(),
        metadata=meta,
        mlp=_extract_mlp(model),
        _session=sess,
        _input=sess.get_inputs()[0].name,
    )
    probe = _probe_observations()
    try:
        out = pm.run_onnxruntime(probe)
    except Exception as e:
        raise PriorLoadError(
            f"{path}: fails on a batch of {len(probe)} observations ({e})"[:500]
        ) from None
    if out.shape != (len(probe), ACT_DIM):
        raise PriorLoadError(
            f"{path}: output has shape {out.shape} for a batch of {len(probe)}, "
            f"expected ({len(probe)}, 3)"
        )
    bad = ~np.isfinite(out).all(axis=1)
    if bad.any():
        raise PriorLoadError(
            f"{path}: gives non-finite actions (NaN or inf) for {int(bad.sum())} of "
            f"{len(probe)} probe observations"
        )
    return pm


def _checked_session(path: Path, data: bytes) -> tuple[ort.InferenceSession, dict[str, str]]:
    """An onnxruntime session of the model ``data`` (read from ``path``) on one thread, and the
    model's metadata; its one input, its one output and its metadata checked against the layout
    the planner feeds.

    Raises:
        PriorLoadError: onnxruntime cannot load it, or its input, output or metadata do not
            fit `agent.priors.layout`.
    """
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.log_severity_level = 3
    try:
        sess = ort.InferenceSession(data, sess_options=opts, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime's own exception types are not a public hierarchy
        raise PriorLoadError(f"{path}: onnxruntime cannot load it ({e})"[:500]) from None
    ins, outs = sess.get_inputs(), sess.get_outputs()
    if len(ins) != 1 or len(outs) != 1:
        raise PriorLoadError(
            f"{path}: has {len(ins)} inputs and {len(outs)} outputs, expected 1 and 1"
        )
    for kind, arg, size in (("input", ins[0], OBS_DIM), ("output", outs[0], ACT_DIM)):
        shape = list(arg.shape)
        if len(shape) != 2 or shape[1] != size or arg.type != "tensor(float)":
            raise PriorLoadError(
                f"{path}: {kind} '{arg.name}' is {arg.type} of shape {shape}, expected "
                f"tensor(float) of shape [batch, {size}]"
            )
    meta = dict(sess.get_modelmeta().custom_metadata_map)
    if "obs_layout" in meta and meta["obs_layout"] != OBS_LAYOUT:
        raise PriorLoadError(
            f"{path}: obs_layout is {meta['obs_layout']!r}, expected {OBS_LAYOUT!r}"
        )
    if meta.get("obs_units", "m") != "m":
        raise PriorLoadError(f"{path}: obs_units is {meta['obs_units']!r}, expected 'm'")
    return sess, meta


class InformedPrior(Prior):
    """The learned policy pi(s, g) run closed-loop, plus Gaussian exploration noise of ``sigma``.

    Each rollout step executes ``pi(s, g) + A_bar[k] + eps``, ``eps ~ N(0, sigma^2 I)`` [m/s].
    With ``adaptive`` (spec ``sigma=auto``) sigma starts at ``sigma_mps`` and tunes itself after
    every update (`agent.planner.exploration.next_sigma`).
    """

    kind = "informed"
    closed_loop = True

    def __init__(
        self,
        *,
        model: str | Path | PolicyModel | None = None,
        sigma_mps: float = 0.5,
        executor: Executor = "auto",
        adaptive: bool = False,
    ) -> None:
        try:
            check_informed(sigma_mps)
        except ValueError as e:
            raise ValueError(f"InformedPrior: {e}") from None
        super().__init__(eps_mps=sigma_mps)
        if executor not in ("auto", "compiled", "onnxruntime"):
            raise ValueError(
                f"InformedPrior: executor must be auto, compiled or onnxruntime, got {executor!r}"
            )
        pm = (
            model
            if isinstance(model, PolicyModel)
            else load_policy_model(model or default_model_path())
        )
        if executor == "compiled" and pm.mlp is None:
            raise PriorLoadError(
                f"{pm.path}: graph is not the Gemm-act-Gemm-act-Gemm shape "
                "the compiled executor runs"
            )
        self.model = pm
        self.sigma_mps = float(sigma_mps)
        self.adaptive = adaptive  # sigma=auto: `adapt` moves sigma by each update's ESS
        self._sigma0 = self.sigma_mps
        self.executor = "onnxruntime" if executor == "onnxruntime" or pm.mlp is None else "compiled"
        self._folded: tuple[tuple[float, ...], MLPPolicy] | None = None
        # Read on every plan and status: resolve the paths once.
        self._shipped = self.model.path.resolve() == default_model_path().resolve()

    @property
    def prior_id(self) -> str:
        # The same text as the spec it came from: the shipped model goes without a path.
        model = "" if self._shipped else f"model={self.model.path},"
        sigma = "auto" if self.adaptive else f"{self.sigma_mps:g}"
        return f"informed:{model}sigma={sigma}"

    @property
    def spread_mps(self) -> float:
        return self.sigma_mps

    @property
    def model_sha256(self) -> str:
        return self.model.sha256

    def adapt(self, ess: float, D: int) -> None:
        if self.adaptive:
            self.sigma_mps = self.eps_mps = next_sigma(self.sigma_mps, ess, D)

    def reset(self) -> None:
        self.sigma_mps = self.eps_mps = self._sigma0

    def compiled_policy(self, goal: np.ndarray) -> MLPPolicy | None:
        """The folded MLP for the fused kernel (cached for the last goal seen), or None when the
        onnxruntime executor runs the model."""
        if self.executor != "compiled":
            return None
        key = tuple(float(x) for x in np.asarray(goal).reshape(3))
        if self._folded is None or self._folded[0] != key:
            self._folded = (key, self.model.mlp.policy(np.array(key)))
        return self._folded[1]

    def perturbations(self, rng: np.random.Generator, D: int, H: int) -> np.ndarray:
        # Only epsilon: the policy part is computed inside the rollout, step by step.
        if self.eps_mps > 0:
            return sampling.normal(rng, self.eps_mps, (H, 3, D))
        return np.zeros((H, 3, D))

    def act(self, states: np.ndarray, goal: np.ndarray) -> np.ndarray:
        policy = self.compiled_policy(goal)
        if policy is not None:
            P = np.ascontiguousarray(states, dtype=np.float64).reshape(-1, 3)
            return mlp_policy_actions(P, policy)
        return self.model.run_onnxruntime(observation(states, goal))
