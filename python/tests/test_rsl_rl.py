"""rsl_rl (rsl-rl-lib 5.x) on imfloco's environment: what its runner receives — observation
groups, rewards equal to the Rust environment's, time-outs on truncation —, two iterations of its
``OnPolicyRunner``, and its actor saved as a policy file that imfloco runs to the same actions."""

import numpy as np
import pytest
import torch
from rsl_rl.runners import OnPolicyRunner

import imfloco
from imfloco.rsl_rl import RslRlVecEnv, save_policy, train_cfg
from test_package import ROOT, tiny_config


def test_rsl_rl_receives_the_rust_environments_steps(tmp_path):
    config = tiny_config(tmp_path)  # 0.2 s episodes: a time-out every 10 steps
    env = RslRlVecEnv(config, num_envs=4, seed=3)
    peer = imfloco.VecEnv(config, num_envs=4, seed=3)
    obs = env.get_observations()
    assert list(obs.keys()) == ["policy"] and obs["policy"].shape == (4, 56)
    np.testing.assert_array_equal(obs["policy"].numpy(), peer.reset()[0])
    assert env.max_episode_length == 10 and env.num_actions == 12 and env.device == "cpu"
    rng = np.random.default_rng(1)
    for k in range(10):
        a = rng.uniform(-0.5, 0.5, (4, 12)).astype(np.float32)
        obs, rew, dones, extras = env.step(torch.from_numpy(a))
        p_obs, p_rew, term, trunc, info = peer.step(a)
        np.testing.assert_array_equal(rew.numpy(), p_rew)
        np.testing.assert_array_equal(obs["policy"].numpy(), p_obs)
        np.testing.assert_array_equal(dones.numpy().astype(bool), term | trunc)
        np.testing.assert_array_equal(extras["time_outs"].numpy(), trunc)
    # The tenth step ends every episode that did not fall by its time limit.
    assert dones.all() and extras["time_outs"][~torch.from_numpy(term)].all()
    logged = extras["log"]
    assert set(logged) == {f"/Episode_Reward/{t}" for t in env.reward_terms}
    ended = info["_final_obs"]
    t0 = env.reward_terms[0]
    assert logged[f"/Episode_Reward/{t0}"] == pytest.approx(np.mean(info[f"episode_{t0}"][ended]) / 0.2)
    # rsl_rl's init_at_random_ep_len reaches the worlds.
    env.episode_length_buf = torch.tensor([0, 3, 6, 9])
    np.testing.assert_array_equal(env.episode_length_buf.numpy(), [0, 3, 6, 9])


def test_on_policy_runner_trains_and_its_actor_runs_in_imfloco(tmp_path):
    config = tiny_config(tmp_path)
    env = RslRlVecEnv(config, num_envs=8, seed=3)
    cfg = train_cfg(env.cfg)
    assert cfg["actor"]["hidden_dims"] == [16] and cfg["num_steps_per_env"] == 8
    assert cfg["obs_groups"] == {"actor": ["policy"], "critic": ["policy"]}
    runner = OnPolicyRunner(env, cfg, log_dir=str(tmp_path / "rsl"), device="cpu")
    before = {k: v.clone() for k, v in runner.alg.actor.state_dict().items()}
    runner.learn(2)
    after = runner.alg.actor.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before), "two iterations changed nothing"
    path = save_policy(runner.alg.actor, config, tmp_path / "policy.safetensors", iteration=2, env_steps=128)
    obs = env.get_observations()
    with torch.no_grad():
        expected = runner.alg.actor(obs).numpy()
    np.testing.assert_allclose(imfloco.policy_actions(path, obs["policy"].numpy()), expected, rtol=1e-5, atol=1e-5)
    record = imfloco.evaluate(path, worlds=2, speeds=[1.0])
    assert np.isfinite(record["results"][0]["mean_speed"])


def test_a_critic_observation_reaches_rsl_rls_critic_and_amp_is_refused(tmp_path):
    text = tiny_config(tmp_path).read_text()
    (tmp_path / "critic.toml").write_text(text + '\n[observations]\npolicy = "amp"\ncritic = "full"\n')
    env = RslRlVecEnv(tmp_path / "critic.toml", num_envs=4, seed=3)
    obs = env.get_observations()
    assert obs["policy"].shape == (4, 50) and obs["critic"].shape == (4, 56)
    cfg = train_cfg(env.cfg)
    assert cfg["obs_groups"] == {"actor": ["policy"], "critic": ["critic"]}
    runner = OnPolicyRunner(env, cfg, log_dir=None, device="cpu")
    assert runner.alg.critic.obs_dim == 56 and runner.alg.actor.obs_dim == 50
    with pytest.raises(ValueError, match="AMP config"):
        RslRlVecEnv(ROOT / "configs" / "amp_flat.toml", num_envs=2, seed=1)
