"""rsl_rl on imfloco: rsl-rl-lib 5.x's ``VecEnv`` over the same Rust environment the ``imfloco``
command line trains on, rsl_rl's training config from an imfloco config's ``[ppo]``, and the
trained actor saved as a policy file ``imfloco eval`` and ``imfloco export`` read.

    pip install "./python[rsl_rl]"
    python scripts/train_rsl_rl.py configs/hand_crafted_flat.toml --iterations 150 --out runs/rsl

What rsl_rl receives (its ``VecEnv`` docstring's contract):

- observations as a ``TensorDict`` with the group ``"policy"`` (the config's policy
  observation) and, where the config gives the critic an observation of its own
  (``observations.critic``, e.g. the base velocities an AMP policy does not see), ``"critic"``;
  :func:`train_cfg`'s ``obs_groups`` map them to the actor and the critic;
- ``dones`` = terminated or truncated; ``extras["time_outs"]`` the truncated ones (rsl_rl adds
  γ·V(s_t) of the step's start state to their reward, as imfloco's own PPO does); the
  observation of a world whose episode ended is its reset observation (same-step autoreset);
- ``extras["log"]``: each reward term's mean episode sum per second of episode over the episodes
  that ended at the step (IsaacLab's ``Episode_Reward/<term>``);
- ``episode_length_buf`` readable and settable (``learn(init_at_random_ep_len=True)``),
  ``max_episode_length`` in control steps, device ``"cpu"``.

AMP configs are refused: rsl_rl has no motion discriminator, and its PPO would train on the
task and IMF terms alone — not the config's reward.
"""

from __future__ import annotations

import tomllib
from os import PathLike
from pathlib import Path

import numpy as np
import torch
from rsl_rl.env import VecEnv as _RslRlVecEnv
from tensordict import TensorDict

from . import VecEnv as _GymVecEnv
from . import _imfloco

__all__ = ["RslRlVecEnv", "effective_config", "train_cfg", "save_policy"]

# rsl_rl's `EmpiricalNormalization` does not clip what it normalises; imfloco's normaliser clips
# at `ppo.obs_clip`. A saved rsl_rl actor gets a clip no observation reaches.
_NO_CLIP = 1e9


def effective_config(config: str | PathLike, num_envs: int | None = None, seed: int | None = None) -> dict:
    """The config with every default filled in (``imfloco train --print-config``), as a dict."""
    return tomllib.loads(_imfloco.effective_config(str(config), num_envs, seed))


def _has_own_critic(cfg: dict) -> bool:
    obs = cfg["observations"]
    return obs.get("critic") not in (None, obs["policy"])


class RslRlVecEnv(_RslRlVecEnv):
    """An imfloco config's environment as rsl_rl's ``VecEnv`` (``num_envs`` worlds, stepped in
    Rust). ``cfg`` is the effective config as a dict."""

    def __init__(self, config: str | PathLike, num_envs: int | None = None, seed: int | None = None):
        self.cfg = effective_config(config, num_envs, seed)
        if self.cfg["amp"]["enabled"]:
            raise ValueError(f"{config}: an AMP config ([amp] enabled); rsl_rl has no motion discriminator "
                             "and would train on the task terms alone. Train it with `imfloco train`.")
        self._env = _GymVecEnv(config, num_envs, seed)
        self.num_envs = self._env.num_envs
        self.num_actions = self._env.single_action_space.shape[0]
        self.max_episode_length = self._env.max_episode_length
        self.device = "cpu"
        self.reward_terms = list(self._env.reward_terms)
        self._episode_s = self.max_episode_length * self._env.dt
        obs, _ = self._env.reset()
        self._obs = self._groups(obs)

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """Each world's control steps into its episode ``[N]``; assigning sets them."""
        return torch.as_tensor(self._env.episode_length_buf.astype(np.int64))

    @episode_length_buf.setter
    def episode_length_buf(self, steps) -> None:
        self._env.set_episode_length_buf(torch.as_tensor(steps).cpu().numpy())

    def _groups(self, obs: np.ndarray) -> TensorDict:
        groups = {"policy": torch.from_numpy(np.ascontiguousarray(obs))}
        critic = self._env.critic_observations()
        if critic is not None:
            groups["critic"] = torch.from_numpy(critic)
        return TensorDict(groups, batch_size=[self.num_envs])

    def get_observations(self) -> TensorDict:
        return self._obs

    def step(self, actions: torch.Tensor):
        obs, reward, terminated, truncated, info = self._env.step(actions.detach().cpu().numpy())
        self._obs = self._groups(obs)
        ended = info["_final_obs"]
        log = {}
        if ended.any():
            for term in self.reward_terms:
                log[f"/Episode_Reward/{term}"] = float(np.mean(info[f"episode_{term}"][ended])) / self._episode_s
        extras = {"time_outs": torch.from_numpy(truncated), "log": log}
        dones = torch.from_numpy((terminated | truncated).astype(np.int64))
        return self._obs, torch.from_numpy(reward), dones, extras

    def close(self) -> None:
        self._env.close()


def train_cfg(config: str | PathLike | dict) -> dict:
    """rsl_rl's ``OnPolicyRunner`` config at the imfloco config's PPO settings: the network
    sizes (ELU), the Gaussian's initial σ (parametrised in log space, as imfloco's), observation
    normalisation, and every PPO hyperparameter of ``[ppo]`` under rsl_rl's name."""
    cfg = config if isinstance(config, dict) else effective_config(config)
    ppo = cfg["ppo"]
    model = {"class_name": "MLPModel", "activation": "elu", "obs_normalization": ppo["normalize_observations"]}
    return {
        "seed": cfg["train"]["seed"],
        "num_steps_per_env": ppo["steps_per_env"],
        "save_interval": cfg["train"]["save_interval"],
        "obs_groups": {"actor": ["policy"], "critic": ["critic" if _has_own_critic(cfg) else "policy"]},
        "actor": {**model, "hidden_dims": list(ppo["actor_hidden"]),
                  "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": ppo["init_noise_std"],
                                       "std_type": "log"}},
        "critic": {**model, "hidden_dims": list(ppo["critic_hidden"])},
        "algorithm": {
            "class_name": "PPO",
            "num_learning_epochs": ppo["learning_epochs"],
            "num_mini_batches": ppo["mini_batches"],
            "clip_param": ppo["clip_param"],
            "gamma": ppo["gamma"],
            "lam": ppo["lambda"],
            "value_loss_coef": ppo["value_loss_coef"],
            "entropy_coef": ppo["entropy_coef"],
            "learning_rate": ppo["learning_rate"],
            "max_grad_norm": ppo["max_grad_norm"],
            "use_clipped_value_loss": ppo["use_clipped_value_loss"],
            "schedule": ppo["schedule"],
            "desired_kl": ppo["desired_kl"],
        },
        "logger": "tensorboard",
    }


def actor_tensors(actor) -> dict[str, np.ndarray]:
    """An rsl_rl ``MLPModel`` actor (Gaussian head) as imfloco's actor tensors: the MLP's
    linear layers (``mlp.<k>`` → ``actor.<k>``, the same Sequential indices), log σ, and the
    observation normaliser (the identity where the actor did not normalise)."""
    state = {k: v.detach().cpu().double().numpy() for k, v in actor.state_dict().items()}
    out = {f"actor.{k[len('mlp.'):]}": v for k, v in state.items() if k.startswith("mlp.")}
    dist = actor.distribution
    std = dist.std_param if getattr(dist, "std_type", "scalar") == "scalar" else dist.log_std_param.exp()
    out["log_std"] = np.log(std.detach().cpu().double().numpy()).reshape(-1)
    n_obs = out["actor.0.weight"].shape[1]
    norm = actor.obs_normalizer
    if hasattr(norm, "_mean"):
        out["obs_normalizer.mean"] = norm._mean.detach().cpu().double().numpy().reshape(-1)
        out["obs_normalizer.var"] = norm._var.detach().cpu().double().numpy().reshape(-1)
        out["obs_normalizer.count"] = np.array([float(norm.count)])
    else:
        # imfloco normalises (x − μ) / (σ + 0.01): μ = 0, σ = 0.99 is the identity.
        out["obs_normalizer.mean"] = np.zeros(n_obs)
        out["obs_normalizer.var"] = np.full(n_obs, 0.99**2)
        out["obs_normalizer.count"] = np.array([0.0])
    return out


def save_policy(actor, config: str | PathLike, out: str | PathLike, *, iteration: int | None = None,
                env_steps: int | None = None) -> Path:
    """Writes an rsl_rl actor trained on ``config``'s environment as an imfloco weights-only
    policy file (``imfloco eval --checkpoint OUT``, ``imfloco export``). Its normaliser is kept
    unclipped, as rsl_rl's. Returns ``out``."""
    _imfloco.write_policy(str(config), actor_tensors(actor), str(out), _NO_CLIP, iteration, env_steps)
    return Path(out)
