"""imfloco from Python.

- :func:`imf_from_matrices` — the Impact Mitigation Factor ξ and the reward r_IMF = −log(1 − ξ)
  (the paper's eqs. 5–12) for any simulator's joint-space inertia matrices and foot Jacobians,
  batched in Rust over threads;
- :func:`imf` — the same for a robot model (MJCF or URDF) in given configurations;
- :class:`VecEnv` — the husky locomotion environment as a ``gymnasium.vector.VectorEnv``;
- :func:`train`, :func:`evaluate`, :func:`policy_actions`, :func:`export_onnx` — the experiment
  API the ``imfloco`` command line uses;
- :func:`welch`, :func:`holm` — the report's statistics for comparing groups of runs;
- :mod:`imfloco.ray_study` — the study's plan on a Ray cluster;
- :mod:`imfloco.rsl_rl` — rsl_rl's PPO on the same environment (``pip install "./python[rsl_rl]"``).
"""

from __future__ import annotations

import json
from os import PathLike
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from . import _imfloco

__all__ = ["imf_from_matrices", "imf", "VecEnv", "train", "evaluate", "policy_actions", "export_onnx",
           "welch", "holm", "DEFAULT_EPSILON"]

DEFAULT_EPSILON: float = _imfloco.DEFAULT_EPSILON


def imf_from_matrices(H, J, n_base: int = 6, epsilon: float = DEFAULT_EPSILON, return_lambda: bool = False):
    """ξ and r_IMF of ``F`` feet in ``N`` states.

    Args:
        H: joint-space inertia matrices ``[N, nv, nv]`` (symmetric positive definite, the
            ``n_base`` base coordinates first), e.g. IsaacLab's
            ``root_physx_view.get_generalized_mass_matrices()``.
        J: foot point Jacobians ``[N, F, 3, nv]`` (linear rows), e.g. the feet's rows of
            ``root_physx_view.get_jacobians()``, in the same velocity coordinates as ``H``.
        n_base: leading base coordinates of ``H`` and ``J`` (6 for a floating base).
        epsilon: floor of ``1 − ξ`` in the reward.
        return_lambda: also return Λ and Λ_L ``[N, F, 3, 3]``.

    Returns:
        ``(xi, reward)``, each ``[N, F]`` float64, or ``(xi, reward, Lambda, Lambda_L)``.

    Raises:
        ValueError: for bad shapes, a non-symmetric or indefinite ``H`` or a non-finite entry
            (naming the state).
    """
    H = np.asarray(H)
    J = np.asarray(J)
    if H.ndim == 2:
        H, J = H[None], J[None]
    if H.ndim != 3 or J.ndim != 4:
        raise ValueError(f"H must be [N, nv, nv] and J [N, F, 3, nv]; got shapes {H.shape} and {J.shape}")
    H = np.ascontiguousarray(H, dtype=np.float64)
    J = np.ascontiguousarray(J, dtype=np.float64)
    return _imfloco.imf_from_matrices(H, J, int(n_base), float(epsilon), bool(return_lambda))


def imf(model: str | PathLike, qpos, feet: Sequence[str] | None = None, armature: float | None = None,
        epsilon: float = DEFAULT_EPSILON):
    """ξ and r_IMF of a robot model's feet (MuJoCo computes H and J).

    Args:
        model: MJCF ``.xml`` or URDF ``.urdf``.
        qpos: one configuration ``[nq]`` or a batch ``[N, nq]`` (base position, quaternion
            w x y z, joints).
        feet: foot frames (sites, bodies or URDF links); default: those named *foot or *toe.
        armature: replaces every joint's armature (kg m²) in H.

    Returns:
        ``(feet, xi, reward)``: the foot names, and ``[F]`` or ``[N, F]`` arrays.
    """
    q = np.asarray(qpos, dtype=np.float64)
    single = q.ndim == 1
    q = np.ascontiguousarray(q[None] if single else q)
    names, xi, reward = _imfloco.imf_of_model(str(model), q, None if feet is None else list(feet), armature,
                                              float(epsilon))
    return (names, xi[0], reward[0]) if single else (names, xi, reward)


try:
    import gymnasium as _gym
    from gymnasium.vector import AutoresetMode as _AutoresetMode
    from gymnasium.vector.utils import batch_space as _batch_space
except ImportError:  # pragma: no cover - gymnasium is a dependency of the package
    _gym = None


class VecEnv(_gym.vector.VectorEnv if _gym else object):
    """The husky locomotion environment of an imfloco config, ``num_envs`` worlds stepped in
    Rust in parallel (``task::LocomotionEnv``).

    Autoreset is ``SAME_STEP`` (``metadata["autoreset_mode"]``), as in IsaacLab and rsl_rl: the
    observation returned for a world whose episode ended is its reset observation; the
    observation it ended in is ``info["final_obs"][i]`` where ``info["_final_obs"][i]``, for
    bootstrapping the value of a time-out (``truncated``). ``info`` also holds, per world,
    ``episode_length`` and ``episode_<term>`` (sums of every reward term of the episode that
    ended, masked by ``_final_obs``), ``xi [N, F]``, ``contact [N, F]``, ``power_abs``,
    ``power_positive``, ``power_signed`` (W), ``speed`` (m/s) and ``blew_up``.
    """

    metadata = {"autoreset_mode": _AutoresetMode.SAME_STEP if _gym else "same-step"}

    def __init__(self, config: str | PathLike, num_envs: int | None = None, seed: int | None = None):
        self._config = str(config)
        self._seed = seed
        self._env = _imfloco.Env(self._config, num_envs, seed)
        self.num_envs = self._env.num_envs
        high = np.float32(self._env.action_clip)
        self.single_observation_space = _gym.spaces.Box(-np.inf, np.inf, (self._env.num_obs,), np.float32)
        self.single_action_space = _gym.spaces.Box(-high, high, (self._env.num_actions,), np.float32)
        self.observation_space = _batch_space(self.single_observation_space, self.num_envs)
        self.action_space = _batch_space(self.single_action_space, self.num_envs)
        self.dt = self._env.dt
        self.reward_terms = self._env.reward_terms

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Resets every world. A new ``seed`` rebuilds the worlds with it; the same seed gives
        the same episodes."""
        env = self._open()
        if seed is not None and seed != self._seed:
            self._seed = seed
            self._env = _imfloco.Env(self._config, self.num_envs, seed)
            return self._env.observations(), {}
        return env.reset(), {}

    def step(self, actions):
        env = self._open()
        a = np.ascontiguousarray(actions, dtype=np.float32)
        expected = (self.num_envs, self.single_action_space.shape[0])
        if a.shape != expected:
            # Exactly the batch's shape: (12, 4) for 4 worlds of 12 joints is not reshaped.
            raise ValueError(f"actions have shape {a.shape}: expected {expected} (worlds, actions)")
        return env.step(a)

    def critic_observations(self):
        """The critic's own observations ``[N, D]`` where the config gives it one
        (``observations.critic``; rsl_rl's ``critic`` observation group, e.g. the base
        velocities an AMP policy does not see), else ``None``: the critic reads ``obs``."""
        return self._open().critic_observations()

    @property
    def max_episode_length(self) -> int:
        """Control steps after which an episode times out."""
        return self._open().max_episode_length

    @property
    def episode_length_buf(self):
        """Each world's control steps into its episode, ``[N]``."""
        return self._open().episode_length_buf

    def set_episode_length_buf(self, steps) -> None:
        """Sets each world's progress into its episode (rsl_rl's ``init_at_random_ep_len``)."""
        self._open().set_episode_length_buf([int(s) for s in np.asarray(steps).reshape(-1)])

    def set_commands(self, commands) -> None:
        """Sets each world's command ``[N, 3]`` (v_x, v_y m/s, yaw rate rad/s); held until the
        config's ``commands.resampling_time`` or the world's next reset."""
        self._open().set_commands(np.ascontiguousarray(commands, dtype=np.float64))

    def _open(self):
        if self._env is None:
            raise RuntimeError("this VecEnv is closed")
        return self._env

    def close(self, **kwargs):
        self._env = None


def train(config: str | PathLike, out: str | PathLike, *, steps: int | None = None, iterations: int | None = None,
          seed: int | None = None, num_envs: int | None = None, resume: bool = False, progress: bool = True) -> Path:
    """Trains a config into ``out`` (``imfloco train``): PPO (± AMP) with its reward structure,
    ``log.jsonl``, ``training.png`` and atomic checkpoints; ``resume`` continues from the
    newest. Returns the final checkpoint."""
    return Path(_imfloco.train(str(config), str(out), steps, iterations, seed, num_envs, resume, progress))


def evaluate(checkpoint: str | PathLike, *, worlds: int | None = None, speeds: Sequence[float] | None = None,
             seed: int | None = None, out: str | PathLike | None = None) -> dict:
    """The paper's evaluation protocol (``imfloco eval``) on a checkpoint or
    ``policy.safetensors``: CoT per speed, velocity RMSE, power, ξ. ``worlds``, ``speeds`` and
    ``seed`` default to the policy's config's ``[eval]`` (the paper's unless it says otherwise:
    100 worlds; 1, 1.5, 2 m/s; seed 1). Returns the record
    (``eval.json``'s content); with ``out`` also writes it, ``eval.md`` and plots there."""
    text = _imfloco.evaluate(str(checkpoint), None if worlds is None else int(worlds),
                             None if speeds is None else [float(s) for s in speeds],
                             None if seed is None else int(seed), None if out is None else str(out))
    return json.loads(text)


def policy_actions(policy: str | PathLike, obs) -> np.ndarray:
    """The deterministic actions ``[N, num_actions]`` of a checkpoint or ``policy.safetensors``
    for raw observations ``[N, num_obs]`` (its observation normaliser applied): what the
    deployed policy does."""
    return _imfloco.policy_actions(str(policy), np.ascontiguousarray(obs, dtype=np.float32))


def export_onnx(checkpoint: str | PathLike, out: str | PathLike) -> None:
    """The actor with its observation normaliser as ONNX (``imfloco export``); a ``.safetensors``
    ``out`` gets the weights-only policy file instead."""
    _imfloco.export_onnx(str(checkpoint), str(out))


def welch(reference: Sequence[float], other: Sequence[float]) -> dict:
    """Welch's unequal-variances t-test of ``other`` against ``reference``, two groups of
    independent runs (e.g. two learners' seeds; the report's one-factor comparisons use the
    same code): ``{"runs", "mean_percent", "t_ci95", "p_value", "dof"}`` — the change of the
    mean in percent of the reference's mean, its 95 % Welch t interval (``None`` below two runs
    a side or without spread), the two-sided p-value and the Welch–Satterthwaite degrees of
    freedom (NaN where the interval is ``None``)."""
    reference, other = [float(v) for v in reference], [float(v) for v in other]
    mean_percent, t_ci95, p_value, dof = _imfloco.welch_change(reference, other)
    return {"runs": (len(reference), len(other)), "mean_percent": mean_percent,
            "t_ci95": None if t_ci95 is None else tuple(t_ci95), "p_value": p_value, "dof": dof}


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment (Holm 1979) of a family of p-values, in their order; a NaN
    stays NaN and does not count in the family's size."""
    return _imfloco.holm([float(p) for p in p_values])
