"""The Python package: the IMF against the command line and against the paper's dense formula
on matrices from MuJoCo's own Python bindings, clear errors, the Gymnasium vector env, a
CleanRL-style PPO loop on it, and training / evaluation / export over the experiment API."""

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import imfloco

ROOT = Path(__file__).resolve().parents[2]
HUSKY = ROOT / "models" / "husky" / "husky.xml"
IMFLOCO = os.environ.get("IMFLOCO_BIN", str(ROOT / "target" / "debug" / "imfloco"))
FEET = ["FL_foot", "FR_foot", "RL_foot", "RR_foot"]


def random_states(n, seed=0):
    """Configurations of the husky near its stand pose, and H and the feet's J at each, from
    the `mujoco` package (not from imfloco)."""
    m = mujoco.MjModel.from_xml_path(str(HUSKY))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    stand = m.key("stand").qpos.copy()
    qs, Hs, Js = [], [], []
    for _ in range(n):
        q = stand.copy()
        q[7:] += rng.uniform(-0.3, 0.3, m.nq - 7)
        axis = rng.normal(size=3)
        quat = np.zeros(4)
        mujoco.mju_axisAngle2Quat(quat, axis / np.linalg.norm(axis), rng.uniform(-0.5, 0.5))
        q[3:7] = quat
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        H = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, H)
        J = []
        for f in FEET:
            jp = np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jp, None, m.site(f).id)
            J.append(jp)
        qs.append(q)
        Hs.append(H)
        Js.append(np.stack(J))
    return np.array(qs), np.array(Hs), np.array(Js)


def dense_xi(H, J, n_base=6):
    """The paper's eqs. 5, 6, 10, 11 in a few lines of numpy: Λ = (J H⁻¹ Jᵀ)⁻¹,
    Λ_L = (J_b H_bb⁻¹ J_bᵀ)⁻¹, ξ = det(I − Λ Λ_L⁻¹)."""
    lam = np.linalg.inv(J @ np.linalg.inv(H) @ J.T)
    Jb, Hbb = J[:, :n_base], H[:n_base, :n_base]
    lam_l = np.linalg.inv(Jb @ np.linalg.inv(Hbb) @ Jb.T)
    return np.linalg.det(np.eye(3) - lam @ np.linalg.inv(lam_l)), lam, lam_l


def test_imf_from_matrices_agrees_with_the_dense_formula_and_the_command_line():
    qs, H, J = random_states(6)
    xi, reward, lam, lam_l = imfloco.imf_from_matrices(H, J, return_lambda=True)
    assert xi.shape == reward.shape == (6, 4) and lam.shape == lam_l.shape == (6, 4, 3, 3)
    for i in range(6):
        for f in range(4):
            x, l, ll = dense_xi(H[i], J[i, f])
            assert abs(xi[i, f] - x) < 1e-9
            np.testing.assert_allclose(lam[i, f], l, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(lam_l[i, f], ll, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(reward, -np.log(1.0 - xi), rtol=1e-12)
    # The command line on the same configurations prints the same ξ (7 significant digits).
    for i in (0, 3):
        out = subprocess.run(
            [IMFLOCO, "imf", "--model", str(HUSKY), "--qpos", ",".join(repr(float(v)) for v in qs[i])],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        printed = [float(l.split()[1]) for l in out.stdout.splitlines() if l.split()[:1] and l.split()[0] in FEET]
        np.testing.assert_allclose(printed, xi[i], rtol=1e-6)
    # And imf() on the model gives them too, one configuration or a batch.
    names, xi_m, _ = imfloco.imf(HUSKY, qs)
    assert names == FEET
    np.testing.assert_allclose(xi_m, xi, rtol=1e-10)
    assert imfloco.imf(HUSKY, qs[2])[1].shape == (4,)


def test_imf_from_matrices_gives_clear_errors():
    _, H, J = random_states(3)
    with pytest.raises(ValueError, match=r"J has shape \[3, 4, 2, 22\]"):
        imfloco.imf_from_matrices(H, J[:, :, :2])
    bad = H.copy()
    bad[1, 7, 9] += 1.0
    with pytest.raises(ValueError, match="state 1: H is not symmetric"):
        imfloco.imf_from_matrices(bad, J)
    bad = H.copy()
    bad[2] = -bad[2]
    with pytest.raises(ValueError, match="state 2: H is not positive definite"):
        imfloco.imf_from_matrices(bad, J)
    bad = J.copy()
    bad[0, 3, 1, 5] = np.nan
    with pytest.raises(ValueError, match="state 0: J has a non-finite entry"):
        imfloco.imf_from_matrices(H, bad)
    with pytest.raises(ValueError, match="epsilon"):
        imfloco.imf_from_matrices(H, J, epsilon=0.0)
    with pytest.raises(ValueError, match="n_base"):
        imfloco.imf_from_matrices(H, J, n_base=30)


def test_imf_from_matrices_does_not_depend_on_the_base_parametrisation():
    # An invertible change of the six base coordinates (v' = T v): H' = T⁻ᵀ H T⁻¹,
    # J' = J T⁻¹. ξ depends only on the joints.
    _, H, J = random_states(2, seed=3)
    rng = np.random.default_rng(7)
    T = np.eye(H.shape[1])
    T[:6, :6] = rng.normal(size=(6, 6)) + 3 * np.eye(6)
    Ti = np.linalg.inv(T)
    H2 = np.einsum("ji,njk,kl->nil", Ti, H, Ti)
    H2 = 0.5 * (H2 + H2.transpose(0, 2, 1))
    J2 = J @ Ti
    np.testing.assert_allclose(imfloco.imf_from_matrices(H2, J2)[0], imfloco.imf_from_matrices(H, J)[0], rtol=1e-8)


def tiny_config(tmp_path, episode_s=0.2):
    text = (ROOT / "configs" / "hand_crafted_imf_flat.toml").read_text()
    assert "episode_length_s" not in text
    text = text.replace("num_worlds = 512", "num_worlds = 8").replace("mini_batches = 2", "mini_batches = 1")
    text = text.replace("[ppo]\n", "[ppo]\nsteps_per_env = 8\nlearning_epochs = 1\nactor_hidden = [16]\ncritic_hidden = [16]\n")
    text = text.replace("[env]\n", f"[env]\nepisode_length_s = {episode_s}\n")
    path = tmp_path / "tiny.toml"
    path.write_text(text)
    return path


def test_the_vector_env_follows_gymnasium_with_same_step_autoreset(tmp_path):
    # A config in a folder of its own: the robot path resolves against the repository, as a
    # user's copy of configs/ would.
    env = imfloco.VecEnv(tiny_config(tmp_path), num_envs=4, seed=3)
    assert isinstance(env, gym.vector.VectorEnv)
    assert env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    obs, info = env.reset(seed=3)
    assert obs.shape == (4, env.single_observation_space.shape[0]) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    rng = np.random.default_rng(0)
    trajectory, ended = [], 0
    for t in range(12):  # 0.2 s episodes of 0.02 s steps: every world times out at step 10
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        trajectory.append(obs.copy())
        assert r.shape == (4,) and term.dtype == bool and trunc.dtype == bool
        assert info["xi"].shape == (4, 4) and info["power_abs"].shape == (4,)
        done = term | trunc
        np.testing.assert_array_equal(info["_final_obs"], done)
        for i in np.flatnonzero(done):
            ended += 1
            assert info["episode_length"][i] >= 1
            assert np.isfinite(info["final_obs"][i]).all()
            assert not np.array_equal(info["final_obs"][i], obs[i]), "obs after the reset, final_obs before it"
        assert np.isnan(info["final_obs"][~done]).all()
    assert ended >= 4
    # Same seed, same actions: the same observations.
    env2 = imfloco.VecEnv(tiny_config(tmp_path), num_envs=4, seed=3)
    env2.reset(seed=3)
    rng = np.random.default_rng(0)
    for t in range(12):
        a = rng.uniform(-1, 1, env2.action_space.shape).astype(np.float32)
        obs2 = env2.step(a)[0]
        np.testing.assert_array_equal(obs2, trajectory[t])
    with pytest.raises(ValueError, match=r"actions have shape \[4, 3\]: expected \[4, 12\]"):
        env._env.step(np.zeros((4, 3), np.float32))
    # The batch's shape exactly: 12 × 4 numbers for 4 worlds × 12 joints are not reshaped.
    with pytest.raises(ValueError, match=r"actions have shape \(12, 4\): expected \(4, 12\)"):
        env.step(np.zeros((12, 4), np.float32))
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.step(np.zeros((4, 12), np.float32))


def test_the_vector_env_gives_what_rsl_rl_needs(tmp_path):
    env = imfloco.VecEnv(tiny_config(tmp_path), num_envs=4, seed=3)
    # The first reset keeps the worlds the constructor drew; a later one draws anew.
    drawn = env._env.observations()
    np.testing.assert_array_equal(env.reset()[0], drawn)
    assert env.max_episode_length == 10  # 0.2 s of 0.02 s steps
    # Commands per world, in the observations at once and in the step's info.
    commands = np.array([[0.5, 0.0, 0.0], [1.0, 0.1, 0.0], [1.5, 0.0, 0.2], [2.0, 0.0, -0.2]])
    env.set_commands(commands)
    obs = env._env.observations()
    assert not np.array_equal(obs, drawn)
    obs, r, term, trunc, info = env.step(np.zeros((4, 12), np.float32))
    np.testing.assert_array_equal(info["command"], commands)
    assert info["base_lin_vel"].shape == (4, 3) and np.isfinite(info["base_ang_vel"]).all()
    np.testing.assert_allclose(np.hypot(*info["base_lin_vel"][:, :2].T), info["speed"], rtol=0.2, atol=0.05)
    # Episode progress: set to 7 of 10, every world times out (truncated) 3 steps later.
    np.testing.assert_array_equal(env.episode_length_buf, [1, 1, 1, 1])
    env.set_episode_length_buf([7, 7, 7, 7])
    for k in range(3):
        obs, r, term, trunc, info = env.step(np.zeros((4, 12), np.float32))
    assert (trunc | term).all() and trunc[~term].all()
    with pytest.raises(ValueError, match="must be < the episode length 10"):
        env.set_episode_length_buf([10, 0, 0, 0])
    with pytest.raises(ValueError, match=r"commands have shape \[4, 2\]"):
        env.set_commands(np.zeros((4, 2)))
    # No critic observation of its own here; with `observations.critic = "full"` beside the
    # AMP policy's, the base velocities of the step's end and then the policy's observation.
    assert env.critic_observations() is None
    text = tiny_config(tmp_path).read_text()
    assert "[observations]" not in text
    (tmp_path / "critic.toml").write_text(text + '\n[observations]\npolicy = "amp"\ncritic = "full"\n')
    env = imfloco.VecEnv(tmp_path / "critic.toml", num_envs=4, seed=3)
    obs, r, term, trunc, info = env.step(np.zeros((4, 12), np.float32))
    critic = env.critic_observations()
    assert obs.shape == (4, 50) and critic.shape == (4, 56)
    np.testing.assert_array_equal(critic[:, 6:], obs)
    np.testing.assert_allclose(critic[:, :3], 2.0 * info["base_lin_vel"], rtol=1e-5, atol=1e-5)
    # More worlds than memory holds: an error, not the interpreter ending in MuJoCo's allocator.
    with pytest.raises(ValueError, match="GiB available"):
        imfloco.VecEnv(tiny_config(tmp_path), num_envs=10**7, seed=3)


def test_a_cleanrl_style_ppo_loop_on_the_vector_env_changes_its_return(tmp_path):
    """PPO in numpy (a linear Gaussian policy and value, GAE, the clipped objective): it runs
    on the env, bootstraps time-outs from final_obs, and its return moves."""
    env = imfloco.VecEnv(tiny_config(tmp_path, episode_s=1.0), num_envs=8, seed=1)
    nobs, nact = env.single_observation_space.shape[0], env.single_action_space.shape[0]
    rng = np.random.default_rng(0)
    W, log_std, V = np.zeros((nobs, nact)), np.full(nact, -0.5), np.zeros(nobs)
    obs, _ = env.reset(seed=1)
    returns = []
    for it in range(6):
        O, A, R, D, LP, VAL = [], [], [], [], [], []
        for t in range(16):
            mu = obs @ W
            a = mu + np.exp(log_std) * rng.normal(size=mu.shape)
            lp = -0.5 * (((a - mu) / np.exp(log_std)) ** 2).sum(1) - log_std.sum()
            nxt, r, term, trunc, info = env.step(a.astype(np.float32))
            r = r.astype(np.float64)
            boot = trunc & info["_final_obs"]
            r[boot] += 0.99 * (np.stack(info["final_obs"][boot]) @ V if boot.any() else 0.0)
            O.append(obs), A.append(a), R.append(r), D.append(term | trunc), LP.append(lp), VAL.append(obs @ V)
            obs = nxt
        returns.append(np.mean(R))
        adv, last = np.zeros((16, 8)), np.zeros(8)
        next_v = obs @ V
        for t in reversed(range(16)):
            nonterm = 1.0 - D[t]
            delta = R[t] + 0.99 * next_v * nonterm - VAL[t]
            last = delta + 0.99 * 0.95 * nonterm * last
            adv[t], next_v = last, VAL[t]
        O, A, LP, ret = np.concatenate(O), np.concatenate(A), np.concatenate(LP), (adv + np.array(VAL)).ravel()
        adv = ((adv - adv.mean()) / (adv.std() + 1e-8)).ravel()
        for epoch in range(4):
            mu = O @ W
            ratio = np.exp(-0.5 * (((A - mu) / np.exp(log_std)) ** 2).sum(1) - log_std.sum() - LP)
            active = ((ratio < 1.2) | (adv < 0)) & ((ratio > 0.8) | (adv > 0))
            g = (active * ratio * adv)[:, None] * (A - mu) / np.exp(2 * log_std)
            W += 1e-3 * O.T @ g / len(O)
            V += 1e-3 * O.T @ (ret - O @ V) / len(O)
    assert np.isfinite(returns).all() and np.isfinite(W).all()
    assert np.abs(W).max() > 0 and np.abs(V).max() > 0, "the updates moved the policy and the value"
    assert abs(returns[-1] - returns[0]) > 1e-4, returns


def test_train_evaluate_and_export_over_the_experiment_api(tmp_path):
    run = tmp_path / "run"
    ckpt = imfloco.train(tiny_config(tmp_path), run, iterations=2, progress=False)
    assert ckpt.is_file() and (run / "log.jsonl").is_file()
    rows = [json.loads(l) for l in (run / "log.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2]
    record = imfloco.evaluate(ckpt, worlds=2, speeds=[1.0], out=tmp_path / "eval")
    assert record["results"][0]["speed"] == 1.0 and (tmp_path / "eval" / "eval.md").is_file()
    imfloco.export_onnx(ckpt, tmp_path / "policy.onnx")
    imfloco.export_onnx(ckpt, tmp_path / "policy.safetensors")
    again = imfloco.evaluate(tmp_path / "policy.safetensors", worlds=2, speeds=[1.0])
    assert again["results"][0]["cost_of_transport"] == record["results"][0]["cost_of_transport"]
    assert (tmp_path / "policy.onnx").stat().st_size > 1000
    # The same override rules as `imfloco train` (one path): a budget of 0, or two budgets, refused.
    with pytest.raises(ValueError, match=r"--steps 0"):
        imfloco.train(tiny_config(tmp_path), tmp_path / "none", steps=0, progress=False)
    with pytest.raises(ValueError, match="not both"):
        imfloco.train(tiny_config(tmp_path), tmp_path / "none", steps=100, iterations=2, progress=False)
    assert not (tmp_path / "none").exists()
    with pytest.raises(RuntimeError, match="already holds checkpoints"):
        imfloco.train(tiny_config(tmp_path), run, iterations=2, progress=False)


def test_an_impossible_gemm_backend_is_an_error_in_python_too(tmp_path):
    """`IMFLOCO_GEMM` naming no backend is refused where training starts (the choice is made
    once per process, so in a fresh interpreter)."""
    code = (f"import imfloco; imfloco.train({str(tiny_config(tmp_path))!r}, {str(tmp_path / 'run')!r}, "
            "iterations=1, progress=False)")
    env = {**os.environ, "IMFLOCO_GEMM": "bogus"}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert r.returncode != 0 and 'IMFLOCO_GEMM="bogus"' in r.stderr, r.stderr[-2000:]
    assert not list((tmp_path / "run").glob("checkpoints/*.safetensors"))


def _t_cdf_by_quadrature(t: float, dof: float) -> float:
    """Student's t distribution function by the trapezoidal rule on its density (independent of
    the Rust code's incomplete-beta route)."""
    from math import gamma, pi, sqrt
    x = np.linspace(0.0, abs(t), 200001)
    c = gamma((dof + 1) / 2) / (sqrt(dof * pi) * gamma(dof / 2))
    half = np.trapezoid(c * (1 + x * x / dof) ** (-(dof + 1) / 2), x)
    return 0.5 + np.sign(t) * half


def test_welch_and_holm_agree_with_hand_computed_cases():
    # Two groups of 3 with sd 1: difference 1, se √(2/3), Welch–Satterthwaite dof exactly 4.
    w = imfloco.welch([1.0, 2.0, 3.0], [2.0, 3.0, 4.0])
    assert w["runs"] == (3, 3)
    assert w["mean_percent"] == pytest.approx(50.0)
    assert w["dof"] == pytest.approx(4.0)
    se = (2.0 / 3.0) ** 0.5
    assert w["p_value"] == pytest.approx(2 * (1 - _t_cdf_by_quadrature(1.0 / se, 4.0)), abs=1e-6)
    lo, hi = w["t_ci95"]
    # The interval's ends are where the t statistic reaches the 97.5 % point: F(half / se) = 0.975.
    half = (hi - lo) / 2 / 50.0
    assert (lo + hi) / 2 == pytest.approx(50.0)
    assert _t_cdf_by_quadrature(half / se, 4.0) == pytest.approx(0.975, abs=1e-6)
    # Unequal spreads and sizes: dof from the formula by hand.
    a, b = [10.0, 12.0], [20.0, 26.0, 23.0, 29.0]
    va, vb = np.var(a, ddof=1) / 2, np.var(b, ddof=1) / 4
    dof = (va + vb) ** 2 / (va**2 / 1 + vb**2 / 3)
    w = imfloco.welch(a, b)
    assert w["dof"] == pytest.approx(dof)
    assert w["mean_percent"] == pytest.approx(100 * (24.5 - 11.0) / 11.0)
    # One run a side has no interval.
    w = imfloco.welch([1.0], [2.0, 3.0])
    assert w["t_ci95"] is None and np.isnan(w["p_value"])
    # Holm: sorted 0.01, 0.03, 0.04 times 3, 2, 1 = 0.03, 0.06, 0.04, made non-decreasing.
    assert imfloco.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    h = imfloco.holm([0.2, float("nan"), 0.9])
    assert h[0] == pytest.approx(0.4) and np.isnan(h[1]) and h[2] == pytest.approx(0.9)
