"""Train the informed prior with PPO (stable-baselines3) and export it to ONNX.

    train-prior --seed 0 --steps 300000 --out agent/priors/models/informed-v1.onnx

That is the exact command that made the shipped model. Two tanh layers of 32 are the default: the
obstacle-free goal-reaching policy needs no more (100% success either way), and the prior runs
inside every rollout step, where 2x64 costs about three times as much (docs/informed-prior.md).

A given seed gives the same model on the same machine: torch runs on one thread, and every
generator (PyTorch, NumPy, the environments) is seeded from ``--seed``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import tyro
from tqdm import tqdm

from agent.training.env import EnvConfig, GoalReachEnv

if TYPE_CHECKING:  # the annotations only: stable-baselines3 is the train extra
    from stable_baselines3 import PPO


@dataclass(frozen=True)
class TrainConfig:
    """Options of `train-prior`; each field's docstring is its --help text."""

    seed: int = 0
    """seed of every generator in training"""
    steps: int = 300_000
    """total environment steps of PPO"""
    out: Path = Path("informed.onnx")
    """where to write the ONNX model"""
    n_envs: int = 8
    """parallel environments (in one process)"""
    n_steps: int = 256
    """rollout length per environment between updates"""
    batch_size: int = 256
    """PPO minibatch size"""
    learning_rate: float = 3e-4
    """Adam step size"""
    hidden: int = 32
    """width of each of the two hidden layers (tanh)"""
    progress: Annotated[bool, tyro.conf.arg(help_behavior_hint="(default: shown)")] = True
    """the progress bar on stderr; this flag hides it"""

    def __post_init__(self) -> None:
        """Refuses sizes that PPO cannot run with, naming the flags.

        Raises:
            ValueError: a negative seed, or a size or step that is not positive.
        """
        if self.seed < 0 or self.steps < 1 or self.n_envs < 1 or self.hidden < 1:
            raise ValueError("--seed must be >= 0 and --steps, --n-envs, --hidden >= 1")
        if self.n_steps < 1 or self.batch_size < 1 or not self.learning_rate > 0:
            raise ValueError("--n-steps and --batch-size must be >= 1 and --learning-rate > 0")


def train(cfg: TrainConfig) -> PPO:
    """Train and return the stable-baselines3 PPO model (not yet exported)."""
    import torch  # the train extra, as stable-baselines3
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
    from stable_baselines3.common.callbacks import BaseCallback  # the train extra

    class Progress(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, unit="step", desc="PPO", file=sys.stderr)

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return Progress()


def export_trained(model: PPO, cfg: TrainConfig) -> Path:
    """Export the trained actor to ``cfg.out`` with the standard metadata."""
    from agent.training.export import (  # imports torch: the train extra
        export_onnx,
        flight_actor,
        standard_metadata,
    )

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
    """Entry point of the `train-prior` console script: exit 2 on a bad flag or without the
    train extra."""
    cfg = tyro.cli(
        TrainConfig,
        args=argv,
        prog="train-prior",
        description=__doc__,
        config=(tyro.conf.FlagCreatePairsOff,),
    )
    try:  # the train extra, said once here rather than as a traceback later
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
