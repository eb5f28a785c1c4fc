"""The Ray driver on a local Ray cluster: a plan of 2 structures x 2 seeds at a tiny budget,
one job's worker killed mid-run, and the report identical to a local `reproduce` of the plan."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
IMFLOCO = os.environ.get("IMFLOCO_BIN", str(ROOT / "target" / "debug" / "imfloco"))
BUDGET = 16000  # 500 PPO iterations of 4 worlds x 8 steps: a few seconds per job


def tiny_configs(dst: Path) -> Path:
    """`tiny_flat.toml` and `tiny_imf_flat.toml`: the shipped hand-crafted config with 4
    worlds, small networks and one checkpoint at the end of training (so a job killed before
    it starts over, and one killed after it only evaluates again: either way the same run)."""
    configs = dst / "configs"
    configs.mkdir(parents=True)
    text = (ROOT / "configs" / "hand_crafted_flat.toml").read_text()
    assert "num_worlds = 512" in text and "mini_batches = 2" in text and "[rewards.weights]" not in text
    text = text.replace("num_worlds = 512", "num_worlds = 4").replace("mini_batches = 2", "mini_batches = 1")
    text = text.replace(
        "[ppo]\n", "[ppo]\nsteps_per_env = 8\nlearning_epochs = 1\nactor_hidden = [16]\ncritic_hidden = [16]\n"
    )
    text += f'\n[robot]\nmodel = "{ROOT}/models/husky/husky.xml"\n\n[sim]\nthreads = 2\n\n[train]\nsave_interval = 1000000\n'
    (configs / "tiny_flat.toml").write_text(text)
    # `[rewards.weights]` merges over Table I: the IMF structure lists its one extra term.
    (configs / "tiny_imf_flat.toml").write_text(text + "\n[rewards.weights]\nimf = 0.15\n")
    return configs


def imfloco(*args: str) -> subprocess.CompletedProcess:
    out = subprocess.run([IMFLOCO, *args], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out


def log_rows(run_dir: Path) -> int:
    try:
        return sum(1 for line in (run_dir / "log.jsonl").read_text().splitlines() if '"iteration"' in line)
    except OSError:
        return 0


@pytest.fixture(scope="module")
def plan(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("study")
    configs = tiny_configs(tmp)
    plan = tmp / "plan.jsonl"
    imfloco(
        "reproduce", "--structures", "tiny,tiny_imf", "--seeds", "2", "--budget", str(BUDGET),
        "--eval-worlds", "4", "--last-checkpoints", "1", "--cores-per-job", "2",
        "--configs", str(configs), "--out", str(tmp / "local"), "--plan", str(plan),
    )  # fmt: skip
    return tmp, plan


def test_a_killed_worker_is_retried_and_the_report_matches_a_local_reproduce(plan):
    tmp, plan_path = plan
    jobs = [json.loads(line) for line in plan_path.read_text().splitlines()]
    assert len(jobs) == 4 and all(j["cores"] == 2 for j in jobs)
    imfloco("reproduce", "--jobs", str(plan_path), "--out", str(tmp / "local"))

    scratch, results = tmp / "scratch", tmp / "ray"
    env = dict(os.environ)
    driver = subprocess.Popen(
        [
            sys.executable, "-m", "imfloco.ray_study", "--plan", str(plan_path), "--results", str(results),
            "--num-cpus", "2", "--repo", str(ROOT), "--imfloco", IMFLOCO, "--scratch", str(scratch),
            "--poll", "1",
        ],  # fmt: skip
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    # Kill the worker of the first job once it is training (and before it is done).
    victim = scratch / "flat" / "tiny" / "seed_1"
    deadline = time.time() + 300
    while log_rows(victim) < 20:
        assert driver.poll() is None, driver.stdout.read()
        assert time.time() < deadline, "the first job never started training"
        time.sleep(0.05)
    rows_at_kill = log_rows(victim)
    assert rows_at_kill < BUDGET // 32, "killed after training ended: not mid-run"
    os.kill(int((victim / "worker.pid").read_text()), signal.SIGKILL)
    output, _ = driver.communicate(timeout=600)
    assert driver.returncode == 0, output
    assert (victim / "attempts").read_text() == "2", output
    assert "done 4 / running 0 / failed 0" in output, output
    for j in jobs:
        run = results / j["terrain"] / j["structure"] / f"seed_{j['seed']}"
        assert (run / "eval" / "eval.json").is_file() and (run / "policy.safetensors").is_file()
        assert not (run / "checkpoints").exists(), "checkpoints stay on the worker"
    assert (results / "report.md").read_text() == (tmp / "local" / "report.md").read_text()


def test_a_damaged_plan_line_is_an_error_naming_the_line(plan, tmp_path):
    _, plan_path = plan
    bad = tmp_path / "bad.jsonl"
    lines = plan_path.read_text().splitlines()
    bad.write_text("\n".join([lines[0], "{not json"]) + "\n")
    env = dict(os.environ)
    out = subprocess.run(
        [sys.executable, "-m", "imfloco.ray_study", "--plan", str(bad)], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert out.returncode != 0 and f"{bad} line 2: not a job" in out.stderr, out.stderr


def driver(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "imfloco.ray_study", *args], cwd=ROOT, capture_output=True, text=True)


def test_a_plan_line_cannot_reach_outside_the_results(plan, tmp_path):
    _, plan_path = plan
    victims = tmp_path / "victims"
    victims.mkdir()
    (victims / "keep.txt").write_text("mine")
    job = json.loads(plan_path.read_text().splitlines()[0])
    for terrain in ("../victims", str(victims), ".."):
        bad = tmp_path / "bad.jsonl"
        bad.write_text(json.dumps({**job, "terrain": terrain}) + "\n")
        out = driver("--plan", str(bad), "--results", str(tmp_path / "results"), "--scratch", str(tmp_path / "scratch"))
        assert out.returncode != 0 and "`terrain`" in out.stderr and "Traceback" not in out.stderr, out.stderr
    assert [p.name for p in victims.iterdir()] == ["keep.txt"] and not (tmp_path / "results").exists()


def test_bad_plans_and_impossible_requests_fail_in_one_line(plan, tmp_path):
    _, plan_path = plan
    out = driver("--plan", str(tmp_path / "missing.jsonl"))
    assert out.returncode != 0 and "cannot read the plan" in out.stderr and "Traceback" not in out.stderr, out.stderr
    job = json.loads(plan_path.read_text().splitlines()[0])
    for field, value in (("run_dir", "seed_1"), ("cores", 0), ("seed", "one")):
        bad = tmp_path / "bad.jsonl"
        bad.write_text(json.dumps({**job, field: value}) + "\n")
        out = driver("--plan", str(bad))
        assert out.returncode != 0 and f"`{field}`" in out.stderr and "Traceback" not in out.stderr, out.stderr
    # Two cores asked of a one-CPU Ray: refused before anything is submitted, not a wait forever.
    out = driver("--plan", str(plan_path), "--results", str(tmp_path / "r"), "--num-cpus", "1")
    assert out.returncode != 0 and "asks for 2 cores" in out.stderr and "Traceback" not in out.stderr, out.stderr
    assert not (tmp_path / "r").exists()


def test_a_record_short_of_the_jobs_budget_is_not_finished(plan, tmp_path):
    from imfloco.ray_study import finished

    _, plan_path = plan
    job = json.loads(plan_path.read_text().splitlines()[0])
    run = tmp_path / "run"
    assert not finished(run, job)
    (run / "eval").mkdir(parents=True)
    for steps, done in ((job["budget"] // 2, False), (job["budget"], True), (job["budget"] + 8, True)):
        (run / "eval" / "eval.json").write_text(json.dumps({"train_env_steps": steps}))
        assert finished(run, job) is done, steps
