"""Train the informed prior with PPO (stable-baselines3) and export it to ONNX.

    train-prior --seed 0 --steps 300000 --out agent/priors/models/informed-v1.onnx

That is the exact command that made the shipped model. Two tanh layers of 32 are the default: the
obstacle-free goal-reaching policy needs no more (100% success either way), and the prior runs
inside every rollout step, where 2x64 costs about three times as much (docs/informed-prior.md).

A given seed gives the same model on the same machine: torch runs on one thread, and every
generator (PyTorch, NumPy, the environments) is seeded from ``--seed``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from agent.training.env import EnvConfig, GoalReachEnv


@dataclass(frozen=True)
class TrainConfig:
    """Options of `train-prior`; each docstring line below is its --help text.

    Attributes:
        seed: seed of every generator in training.
        steps: total environment steps of PPO.
        out: where to write the ONNX model.
        n_envs: parallel environments (in one process).
        n_steps: rollout length per environment between updates.
        batch_size: PPO minibatch size.
        learning_rate: Adam step size.
        hidden: width of each of the two hidden layers (tanh).
        progress: show a progress bar.
    """

    seed: int = 0
    steps: int = 300_000
    out: Path = Path("informed.onnx")
    n_envs: int = 8
    n_steps: int = 256
    batch_size: int = 256
    learning_rate: float = 3e-4
    hidden: int = 32
    progress: bool = True


def train(cfg: TrainConfig):
    """Train and return the stable-baselines3 PPO model (not yet exported)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.utils import set_random_seed

    torch.set_num_threads(1)
    set_random_seed(cfg.seed)
    env_cfg = EnvConfig.from_train_scenario()
    env = make_vec_env(lambda: GoalReachEnv(config=env_cfg), n_envs=cfg.n_envs, seed=cfg.seed)
    model = PPO(
        "MlpPolicy",
        env,
        seed=cfg.seed,
        device="cpu",
        verbose=0,
        n_steps=cfg.n_steps,
        batch_size=cfg.batch_size,
        learning_rate=cfg.learning_rate,
        gamma=0.99,
        gae_lambda=0.95,
        ent_coef=0.0,
        policy_kwargs={
            "net_arch": {"pi": [cfg.hidden] * 2, "vf": [cfg.hidden] * 2},
            "activation_fn": torch.nn.Tanh,
        },
    )
    callback = None
    if cfg.progress:
        callback = _progress_callback(cfg.steps)
    model.learn(total_timesteps=cfg.steps, callback=callback)
    return model


def _progress_callback(total: int):
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class Progress(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, unit="step", desc="PPO", file=sys.stderr)

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return Progress()


def export_trained(model, cfg: TrainConfig) -> Path:
    """Export the trained actor to ``cfg.out`` with the standard metadata."""
    from agent.training.export import export_onnx, flight_actor, standard_metadata

    env_cfg = EnvConfig.from_train_scenario()
    a = env_cfg.limits.speed_max_mps
    actor = flight_actor(model.policy, obs_scale_m=env_cfg.obs_scale_m, action_scale_mps=a)
    meta = standard_metadata(
        obs_scale_m=env_cfg.obs_scale_m,
        action_scale_mps=a,
        dt_s=env_cfg.limits.dt_s,
        seed=cfg.seed,
        total_steps=cfg.steps,
        net_arch=[cfg.hidden, cfg.hidden],
    )
    return export_onnx(actor, cfg.out, metadata=meta)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `train-prior` console script."""
    p = argparse.ArgumentParser(
        prog="train-prior",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    d = TrainConfig()
    p.add_argument("--seed", type=int, default=d.seed, help="seed of every generator in training")
    p.add_argument("--steps", type=int, default=d.steps, help="total environment steps of PPO")
    p.add_argument("--out", type=Path, default=d.out, help="where to write the ONNX model")
    p.add_argument("--n-envs", type=int, default=d.n_envs, help="parallel environments")
    p.add_argument("--hidden", type=int, default=d.hidden, help="width of the two hidden layers")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = p.parse_args(argv)
    if args.seed < 0 or args.steps < 1 or args.n_envs < 1 or args.hidden < 1:
        p.error("--seed must be >= 0 and --steps, --n-envs, --hidden >= 1")
    cfg = dataclasses.replace(
        d,
        seed=args.seed,
        steps=args.steps,
        out=args.out,
        n_envs=args.n_envs,
        hidden=args.hidden,
        progress=not args.no_progress,
    )
    try:
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError as e:
        print(
            f"train-prior: needs the train extra ({e}): pip install -e '.[train]'", file=sys.stderr
        )
        return 2
    model = train(cfg)
    path = export_trained(model, cfg)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
