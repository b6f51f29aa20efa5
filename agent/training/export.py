"""Export a trained PPO actor to ONNX, with the metadata the flight side checks.

The exported graph is the actor's deterministic action in flight units::

    obs [m] (batch, 9) -> Gemm -> Tanh -> Gemm -> Tanh -> Gemm -> Clip -> action [m/s] (batch, 3)

The training-time observation scaling is folded into the first Gemm and the action scale into
the last one, so the graph is a plain MLP that both onnxruntime and the compiled executor of
`agent.priors.informed` run. The batch axis is dynamic.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import numpy as np
import onnx
import torch
from torch import nn

from agent.priors.layout import ACT_DIM, OBS_DIM, OBS_LAYOUT

_SOURCES = [
    "agent/training/env.py",
    "agent/training/train.py",
    "agent/training/export.py",
    "agent/priors/layout.py",
    "agent/planner/dynamics.py",
]


def source_hash() -> str:
    """SHA-256 (first 16 hex digits) of the files that define training and the layout."""
    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256()
    for rel in _SOURCES:
        h.update(rel.encode())
        h.update((root / rel).read_bytes())
    return h.hexdigest()[:16]


def flight_actor(
    policy: nn.Module, *, obs_scale_m: float, action_scale_mps: float
) -> nn.Sequential:
    """The deterministic actor of an SB3 ``ActorCriticPolicy`` as one Sequential in flight units.

    ``clip(action_net(pi(obs / L)), -1, 1) * a`` equals
    ``clip(a * action_net(pi(obs / L)), -a, a)``, so the scales fold into the first and last
    Linear layers exactly.
    """
    layers = [m for m in policy.mlp_extractor.policy_net] + [policy.action_net]
    out: list[nn.Module] = []
    linears = [m for m in layers if isinstance(m, nn.Linear)]
    for m in layers:
        if isinstance(m, nn.Linear):
            lin = nn.Linear(m.in_features, m.out_features)
            w, b = m.weight.detach().clone(), m.bias.detach().clone()
            if m is linears[0]:
                w = w / obs_scale_m
            if m is linears[-1]:
                w, b = w * action_scale_mps, b * action_scale_mps
            lin.weight.data.copy_(w)
            lin.bias.data.copy_(b)
            out.append(lin)
        elif isinstance(m, nn.Tanh | nn.ReLU):
            out.append(type(m)())
        else:
            raise TypeError(f"flight_actor: unsupported layer {type(m).__name__} in the policy net")
    out.append(nn.Hardtanh(-action_scale_mps, action_scale_mps))
    return nn.Sequential(*out).eval()


def export_onnx(actor: nn.Module, path: str | Path, *, metadata: dict[str, str]) -> Path:
    """Write ``actor`` as ONNX (dynamic batch axis) and store ``metadata`` in the model.

    Returns:
        The path written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    dummy = torch.zeros(1, OBS_DIM)
    # The TorchScript exporter (dynamo=False) gives the plain Gemm/Tanh/Clip graph the compiled
    # executor reads, without the onnxscript dependency; torch is pinned, so its deprecation
    # notice is silenced here rather than shown to every user.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        _export(actor, dummy, path)
    model = onnx.load(str(path))
    onnx.helper.set_model_props(model, {k: str(v) for k, v in metadata.items()})
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def _export(actor: nn.Module, dummy: torch.Tensor, path: Path) -> None:
    torch.onnx.export(
        actor,
        (dummy,),
        str(path),
        input_names=["obs"],
        output_names=["action"],
        dynamic_axes={"obs": {0: "batch"}, "action": {0: "batch"}},
        opset_version=17,
        dynamo=False,
    )


def standard_metadata(
    *,
    obs_scale_m: float,
    action_scale_mps: float,
    dt_s: float,
    seed: int,
    total_steps: int,
    net_arch: list[int],
) -> dict[str, str]:
    """The metadata every exported prior carries (read back by `agent.priors.informed`)."""
    return {
        "informed_br.format": "1",
        "obs_layout": OBS_LAYOUT,
        "obs_units": "m",
        "obs_dim": str(OBS_DIM),
        "act_dim": str(ACT_DIM),
        "action_scale_mps": repr(float(action_scale_mps)),
        "train_obs_scale_m": repr(float(obs_scale_m)),
        "dt_s": repr(float(dt_s)),
        "train_seed": str(seed),
        "train_steps": str(total_steps),
        "net_arch": json.dumps(net_arch),
        "source_sha256": source_hash(),
    }


def torch_actions(actor: nn.Module, obs: np.ndarray) -> np.ndarray:
    """The actor's actions for (N, 9) observations in metres, computed by torch."""
    with torch.no_grad():
        return actor(torch.as_tensor(np.asarray(obs, dtype=np.float32))).numpy()
