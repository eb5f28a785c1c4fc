"""Run an imfloco study plan on a Ray cluster.

The plan is what ``imfloco reproduce --plan plan.jsonl`` writes: one job per line, each with
the exact ``imfloco job`` command that trains, exports and evaluates one run. This driver
submits every unfinished job as a Ray task with ``num_cpus`` set to the job's cores (the way
IsaacLab's ``scripts/reinforcement_learning/ray/`` runs its trainer: a subprocess per trial,
progress read from the run's own log), retries a job whose worker died (the job resumes from
its checkpoints where the worker's scratch folder survived), streams progress, copies every
finished run back into the driver's results folder and runs the join
(``imfloco reproduce --report``) at the end.

    python -m imfloco.ray_study --plan plan.jsonl --results results            # a local Ray
    python -m imfloco.ray_study --plan plan.jsonl --results results --address auto   # a cluster

Every node needs the repository, built, at the same path (``--repo``); ``--scratch`` is where
workers keep their run folders (checkpoints included): a shared filesystem there lets a retry
on another node resume instead of starting over.

Security: Ray's dashboard and job API are unauthenticated by default (CVE-2023-48022). Run Ray
only on a trusted, isolated network. A local Ray that this driver starts has no dashboard and
no job server (``include_dashboard=False``); Ray's own GCS and raylet still listen on every
interface (Ray offers no loopback-only mode for them), so firewall the machine's Ray ports.
"""

from __future__ import annotations

import argparse
import ctypes
import io
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tarfile
import time
from pathlib import Path

import ray

# What a finished run keeps (the same files `reproduce` commits; checkpoints stay behind).
KEEP = ("config.toml", "log.jsonl", "training.png", "policy.safetensors", "eval")


# A plan's names become folder names: one path component each, never `.` or `..`.
NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


def job_id(job: dict) -> str:
    return f"{job['terrain']}/{job['structure']}/seed_{job['seed']}"


def check_job(job: dict) -> str | None:
    """Why a plan line cannot run here (the field named), or None. A plan is input, not code:
    its names must stay inside the results and scratch folders."""
    for key in ("structure", "terrain", "seed", "cores", "command", "run_dir"):
        if key not in job:
            return f"no `{key}`"
    for key in ("structure", "terrain"):
        if not isinstance(job[key], str) or not NAME.fullmatch(job[key]):
            return f"`{key}` = {job[key]!r} is not a plain name (letters, digits, `_`, `.`, `-`)"
    for key, least in (("seed", 0), ("cores", 1)):
        if type(job[key]) is not int or job[key] < least:
            return f"`{key}` = {job[key]!r} must be an integer >= {least}"
    if not isinstance(job["command"], str) or not isinstance(job["run_dir"], str):
        return "`command` and `run_dir` must be strings"
    if len(Path(job["run_dir"]).parts) < 3:
        return f"`run_dir` = {job['run_dir']!r} is not <results>/<terrain>/<structure>/seed_<k>"
    return None


def read_plan(path: Path) -> list[dict]:
    try:
        text = path.read_text()
    except OSError as e:
        raise SystemExit(f"{path}: cannot read the plan ({e.strerror})")
    jobs = []
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            job = json.loads(line)
        except json.JSONDecodeError as e:
            raise SystemExit(f"{path} line {number}: not a job ({e})")
        why = check_job(job) if isinstance(job, dict) else "not a JSON object"
        if why:
            raise SystemExit(f"{path} line {number}: not a job ({why})")
        jobs.append(job)
    return jobs


def inside(folder: Path, jid: str) -> Path:
    """`folder/jid`, refused unless it stays inside `folder` (symbolic links resolved)."""
    path = (folder / jid).resolve()
    if not path.is_relative_to(folder.resolve()):
        raise SystemExit(f"{jid}: leaves {folder}")
    return path


def worker_argv(job: dict, imfloco: str, run_dir: str) -> list[str]:
    """The job's own command with this node's binary and run folder."""
    argv = shlex.split(job["command"])
    if argv[:2] != ["imfloco", "job"] or "--run-dir" not in argv:
        raise ValueError(f"{job_id(job)}: not an `imfloco job` command: {job['command']}")
    argv[0] = imfloco
    argv[argv.index("--run-dir") + 1] = run_dir
    return argv + ["--quiet"]


def last_iteration(run_dir: Path) -> int | None:
    """The newest iteration in a run's log.jsonl (its last complete line)."""
    try:
        with open(run_dir / "log.jsonl", "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 65536))
            lines = f.read().decode(errors="replace").splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if "iteration" in row:
            return int(row["iteration"])
    return None


def finished(dest: Path, job: dict) -> bool:
    """Whether `dest` holds the job's evaluation at the job's budget: a record short of it is a
    run the job extends (`study::finished`, the same rule)."""
    try:
        record = json.loads((dest / "eval" / "eval.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return int(record.get("train_env_steps", 0)) >= int(job.get("budget", 0))


def pack(run_dir: Path) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for name in KEEP:
            if (run_dir / name).exists():
                tar.add(run_dir / name, arcname=name)
    return buf.getvalue()


def unpack(blob: bytes, dest: Path) -> None:
    """The finished run's files into `dest`, replacing what was there, atomically per run."""
    tmp = dest.with_name(dest.name + ".incoming")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    with tarfile.open(fileobj=io.BytesIO(blob), mode="r:gz") as tar:
        tar.extractall(tmp, filter="data")
    old = dest.with_name(dest.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if dest.exists():
        dest.rename(old)
    tmp.rename(dest)
    shutil.rmtree(old, ignore_errors=True)


def _die_with_parent() -> None:
    """The job's process ends with the worker that started it (PR_SET_PDEATHSIG), so a retry
    never runs beside an orphan writing the same folder."""
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)


@ray.remote(num_cpus=0)
class Progress:
    """Where running jobs report their last iteration."""

    def __init__(self) -> None:
        self.state: dict[str, dict] = {}

    def report(self, jid: str, state: dict) -> None:
        self.state[jid] = state

    def snapshot(self) -> dict[str, dict]:
        return dict(self.state)


@ray.remote
def run_job(job: dict, repo: str, imfloco: str, scratch: str, progress) -> bytes:
    """One plan line on a worker: runs it (resuming from the scratch folder's checkpoints),
    returns the finished run's files."""
    jid = job_id(job)
    run_dir = inside(Path(scratch), jid)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "worker.pid").write_text(str(os.getpid()))
    attempt = int((run_dir / "attempts").read_text()) + 1 if (run_dir / "attempts").exists() else 1
    (run_dir / "attempts").write_text(str(attempt))
    with open(run_dir / "job.stderr", "ab") as err:
        proc = subprocess.Popen(
            worker_argv(job, imfloco, str(run_dir)),
            cwd=repo,
            stdout=subprocess.DEVNULL,
            stderr=err,
            preexec_fn=_die_with_parent,
        )
        while proc.poll() is None:
            progress.report.remote(jid, {"iteration": last_iteration(run_dir), "attempt": attempt})
            time.sleep(1.0)
    if proc.returncode != 0:
        tail = (run_dir / "job.stderr").read_text(errors="replace")[-2000:]
        raise RuntimeError(f"{jid}: imfloco job exited with {proc.returncode}:\n{tail}")
    return pack(run_dir)


def results_dir_of(jobs: list[dict]) -> Path:
    """The results folder of a plan: its run folders are <results>/<terrain>/<structure>/seed_<k>."""
    return Path(jobs[0]["run_dir"]).parents[2]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--plan", type=Path, required=True, help="plan.jsonl from `imfloco reproduce --plan`")
    p.add_argument("--results", type=Path, help="where finished runs go (default: the plan's results folder)")
    p.add_argument("--address", help="a Ray cluster (e.g. `auto`); default: start a local Ray")
    p.add_argument("--num-cpus", type=int, help="CPUs of the local Ray (default: all)")
    p.add_argument("--repo", type=Path, default=Path.cwd(), help="the built repository, same path on every node")
    p.add_argument("--imfloco", help="the imfloco binary on the nodes (default: <repo>/target/release/imfloco)")
    p.add_argument("--scratch", default="/tmp/imfloco-ray", help="workers' run folders (checkpoints)")
    p.add_argument("--max-retries", type=int, default=3, help="retries of a job whose worker died or failed")
    p.add_argument("--poll", type=float, default=5.0, help="seconds between progress lines")
    a = p.parse_args(argv)

    jobs = read_plan(a.plan)
    if not jobs:
        raise SystemExit(f"{a.plan}: no jobs")
    repo = a.repo.resolve()
    imfloco = a.imfloco or str(repo / "target" / "release" / "imfloco")
    results = (a.results or repo / results_dir_of(jobs)).resolve()
    dests = {job_id(j): inside(results, job_id(j)) for j in jobs}
    if a.num_cpus is not None and a.num_cpus < 1:
        raise SystemExit(f"--num-cpus {a.num_cpus}: must be >= 1")
    if a.address:
        ray.init(address=a.address)
    else:
        ray.init(num_cpus=a.num_cpus, include_dashboard=False)
    # A job asking for more cores than any node has would wait forever: refuse it now.
    largest = max((n.get("Resources", {}).get("CPU", 0) for n in ray.nodes() if n.get("Alive")), default=0)
    too_big = [j for j in jobs if j["cores"] > largest]
    if too_big:
        ray.shutdown()
        raise SystemExit(
            f"{job_id(too_big[0])}: asks for {too_big[0]['cores']} cores; the largest node of this cluster has "
            f"{largest:g} ({len(too_big)} such jobs; plan again with --cores-per-job)"
        )

    progress = Progress.remote()
    pending = {}
    done = failed = 0
    for job in jobs:
        dest = dests[job_id(job)]
        if finished(dest, job):
            done += 1
            continue
        ref = run_job.options(
            num_cpus=job["cores"], max_retries=a.max_retries, retry_exceptions=True
        ).remote(job, str(repo), imfloco, a.scratch, progress)
        pending[ref] = job
    print(f"{len(jobs)} jobs: {done} already finished, {len(pending)} submitted", flush=True)
    start = time.time()
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1, timeout=a.poll)
        for ref in ready:
            job = pending.pop(ref)
            try:
                unpack(ray.get(ref), dests[job_id(job)])
                done += 1
                print(f"finished {job_id(job)}", flush=True)
            except ray.exceptions.RayError as e:
                failed += 1
                print(f"FAILED {job_id(job)}: {e}", file=sys.stderr, flush=True)
        state = ray.get(progress.snapshot.remote())
        running = [
            f"{job_id(j)} it {state[job_id(j)]['iteration']} (attempt {state[job_id(j)]['attempt']})"
            for j in pending.values()
            if job_id(j) in state
        ]
        print(
            f"[{time.time() - start:6.0f} s] done {done} / running {len(running)} / failed {failed} / "
            f"waiting {len(pending) - len(running)}" + ("  " + "; ".join(running) if running else ""),
            flush=True,
        )
    ray.shutdown()
    join = subprocess.run(
        [imfloco, "reproduce", "--report", "--results", str(results), "--jobs", str(a.plan.resolve())],
        cwd=repo,
    )
    return 1 if failed or join.returncode else 0


if __name__ == "__main__":
    sys.exit(main())
