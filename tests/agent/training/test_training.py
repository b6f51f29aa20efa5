"""Training the informed prior: environment, PPO determinism, export, the shipped model."""

import subprocess

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from agent.planner import Limits, clip_speed
from agent.priors.informed import default_model_path, load_policy_model
from agent.priors.layout import OBS_LAYOUT
from agent.training.env import EnvConfig, GoalReachEnv
from agent.training.evaluate import evaluate_policy
from agent.training.export import export_onnx, flight_actor, standard_metadata, torch_actions
from agent.training.train import TrainConfig, export_trained, train
from tests.support.clis import console


def test_environment_follows_the_gymnasium_api_and_the_planner_dynamics():
    env = GoalReachEnv()
    check_env(env, skip_render_check=True)
    assert env.observation_space.contains(env.reset(seed=1)[0])
    obs, info = env.reset(seed=0)
    c = env.config
    assert c.limits == Limits(
        dt_s=0.2, speed_min_mps=0.0, speed_max_mps=1.0
    )  # the train scenario's
    np.testing.assert_allclose(
        obs * c.obs_scale_m,
        np.r_[info["position"], info["goal"], info["goal"] - info["position"]],
        rtol=1e-6,
    )
    a = np.array([1.0, -0.5, 0.2], dtype=np.float32)
    _, r, *_, info2 = env.step(a)
    expected = info["position"] + c.limits.dt_s * clip_speed(a.astype(float), c.limits)
    np.testing.assert_allclose(info2["position"], expected)
    d0 = np.linalg.norm(info["goal"] - info["position"])
    d1 = np.linalg.norm(info["goal"] - expected)
    assert r == pytest.approx(d0 - d1 - c.step_cost)


def untrained_model(seed=0):
    from stable_baselines3 import PPO

    return PPO(
        "MlpPolicy",
        GoalReachEnv(),
        seed=seed,
        device="cpu",
        n_steps=64,
        batch_size=64,
        policy_kwargs={"net_arch": {"pi": [16, 16], "vf": [16, 16]}},
    )


def test_exported_onnx_matches_torch(tmp_path):
    import onnxruntime as ort

    model = untrained_model()
    c = EnvConfig.from_train_scenario()
    actor = flight_actor(model.policy, obs_scale_m=c.obs_scale_m, action_scale_mps=1.0)
    meta = standard_metadata(
        obs_scale_m=c.obs_scale_m,
        action_scale_mps=1.0,
        dt_s=0.2,
        seed=0,
        total_steps=0,
        net_arch=[16, 16],
    )
    path = export_onnx(actor, tmp_path / "p.onnx", metadata=meta)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert sess.get_inputs()[0].shape == ["batch", 9]  # the batch axis is dynamic
    assert dict(sess.get_modelmeta().custom_metadata_map)["obs_layout"] == OBS_LAYOUT
    obs = np.random.default_rng(0).uniform(-3, 13, (500, 9)).astype(np.float32)
    (ort_out,) = sess.run(None, {"obs": obs})
    np.testing.assert_allclose(ort_out, torch_actions(actor, obs), atol=1e-5)
    # ... and the folded actor is SB3's own deterministic action, in m/s.
    sb3, _ = model.policy.predict(obs / c.obs_scale_m, deterministic=True)
    np.testing.assert_allclose(torch_actions(actor, obs), np.clip(sb3, -1, 1), atol=1e-5)


def test_same_seed_gives_the_same_model():
    cfg = TrainConfig(
        seed=3, steps=1024, n_envs=2, n_steps=256, batch_size=128, hidden=16, progress=False
    )
    a, b = train(cfg), train(cfg)
    c = train(TrainConfig(**{**cfg.__dict__, "seed": 4}))
    sa, sb, sc = (m.policy.state_dict() for m in (a, b, c))
    assert all(np.array_equal(sa[k].numpy(), sb[k].numpy()) for k in sa)
    assert not all(np.array_equal(sa[k].numpy(), sc[k].numpy()) for k in sa)


def test_a_ci_sized_training_run_improves_the_return(tmp_path):
    cfg = TrainConfig(
        seed=0, steps=30_000, n_envs=8, hidden=32, out=tmp_path / "ci.onnx", progress=False
    )
    before = load_policy_model(export_trained(untrained_model(), cfg)).run_onnxruntime
    after = load_policy_model(export_trained(train(cfg), cfg)).run_onnxruntime
    e0 = evaluate_policy(before, episodes=60, seed=777)
    e1 = evaluate_policy(after, episodes=60, seed=777)
    assert e1.mean_return > e0.mean_return + 1.0, (e0, e1)
    assert e1.success_rate > e0.success_rate


def test_shipped_policy_reaches_the_goal_in_95_percent_of_random_episodes():
    pm = load_policy_model(default_model_path())
    ev = evaluate_policy(pm.run_onnxruntime, episodes=200, seed=2024)
    assert ev.success_rate >= 0.95, ev


def test_train_cli_writes_a_loadable_model_with_its_metadata(tmp_path):
    out = tmp_path / "cli.onnx"
    cmd = console("train-prior", "agent.training.train")
    proc = subprocess.run(
        [
            *cmd,
            "--seed",
            "1",
            "--steps",
            "1024",
            "--n-envs",
            "2",
            "--hidden",
            "16",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    assert proc.returncode == 0, proc.stderr
    assert "PPO" in proc.stderr  # the progress bar
    meta = load_policy_model(out).metadata
    assert meta["train_seed"] == "1" and meta["train_steps"] == "1024"
    assert len(meta["source_sha256"]) == 16
    bad = subprocess.run([*cmd, "--steps", "0"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--steps" in bad.stderr


def test_the_shipped_model_was_made_by_the_current_training_code():
    from agent.training.export import source_hash

    meta = load_policy_model(default_model_path()).metadata
    assert meta["source_sha256"] == source_hash(), (
        "training code changed: retrain the shipped model (docs/informed-prior.md)"
    )
    assert (meta["train_seed"], meta["train_steps"], meta["net_arch"]) == (
        "0",
        "300000",
        "[32, 32]",
    )


@pytest.mark.slow
def test_the_documented_command_reproduces_the_shipped_model(tmp_path):
    # docs/informed-prior.md: train-prior --seed 0 --steps 300000 (about two minutes).
    shipped = load_policy_model(default_model_path())
    cfg = TrainConfig(seed=0, steps=300_000, out=tmp_path / "again.onnx", progress=False)
    again = load_policy_model(export_trained(train(cfg), cfg))
    for name in ("W1", "b1", "W2", "b2", "W3", "b3"):
        np.testing.assert_array_equal(getattr(again.mlp, name), getattr(shipped.mlp, name))
