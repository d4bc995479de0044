"""`peg sweep --address` on a Ray cluster of several nodes on this machine (Ray's own
`ray.cluster_utils.Cluster`, as Ray's tests use it): a head with no CPUs for trials and worker
nodes of one CPU each on the loopback address. Trials spread over the nodes; a node killed
mid-sweep has its trial retried on the other one; a killed driver's sweep resumes on rerun."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ray.cluster_utils import Cluster

from faults.faultkit import check_finished_run, check_run_dir, lost_data
from peg.run.rundir import LOCK_NAME
from peg.sweep import is_finished, read_attempts
from sweepkit import PEG, SMOKE, peg

pytestmark = pytest.mark.slow

# Small nodes: 75 MiB is Ray's smallest object store; the trials pass no objects. (They listen on
# the machine's address: Ray turns a 127.0.0.1 in --address into that address.)
NODE = {"object_store_memory": 75 * 2**20}
HEAD = {**NODE, "num_cpus": 0, "include_dashboard": False}


@pytest.fixture(scope="module")
def cluster():
    """A head without CPUs and two worker nodes of one CPU; every Ray process is ended after
    the module's tests."""
    cluster = Cluster(initialize_head=True, head_node_args=HEAD, enable_token_auth=False)
    try:
        for _ in range(2):
            cluster.add_node(num_cpus=1, **NODE)
        cluster.wait_for_nodes()
        yield cluster
    finally:
        cluster.shutdown()
    assert not cluster.list_all_nodes()


def _start_sweep(spec: Path, sweep_dir: Path, address: str) -> subprocess.Popen:
    return subprocess.Popen(
        [*PEG, "sweep", str(spec), "--dir", str(sweep_dir), "--address", address],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )


def _checkpointed(logdir: Path) -> bool:
    return any((logdir / "checkpoints").glob("ckpt-*.pt"))


def _wait(what: str, until, proc: subprocess.Popen, timeout: float = 240):
    """Poll `until()` until it returns something truthy; fail if the sweep ends first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = until()
        if got:
            return got
        assert proc.poll() is None, f"the sweep ended before {what}:\n{proc.stdout.read()}"
        time.sleep(0.2)
    proc.kill()
    raise AssertionError(f"no {what} in {timeout} s")


def _trainer_pid(logdir: Path) -> int:
    """The pid of the `peg train` holding (or last holding) a run directory's lock."""
    return int((logdir / LOCK_NAME).read_text())


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _hard_kill_node(cluster: Cluster, node, trainer_pid: int) -> None:
    """The node and its trial's `peg train` die at once, as when a machine is lost: the trainer
    is frozen (so that it neither writes nor checkpoints on its way out), the node's Ray
    processes are killed without a graceful stop, then the trainer is killed."""
    os.kill(trainer_pid, signal.SIGSTOP)
    try:
        cluster.remove_node(node, allow_graceful=False)
    finally:
        os.kill(trainer_pid, signal.SIGKILL)


@pytest.fixture(scope="module")
def node_killed(cluster, tmp_path_factory):
    """sweeps/smoke.yaml on the cluster; once a worker node has finished a trial and checkpointed
    its next one, that node is killed."""
    from peg.sweep_spec import load_spec

    sweep_dir = tmp_path_factory.mktemp("cluster") / "smoke"
    trials = load_spec(SMOKE).trials()
    steps = 300
    workers = {n.node_id for n in cluster.worker_nodes}
    proc = _start_sweep(SMOKE, sweep_dir, cluster.address)
    try:

        def victim():
            """(trial name, node id) of a running, checkpointed trial whose node has finished
            another trial already."""
            where = {}
            for t in trials:
                attempts = read_attempts(sweep_dir / "logs" / f"{t.name}.attempts.jsonl")
                if attempts:
                    where[t.name] = attempts[-1]["node_id"]
            done = {where[n] for n in where if is_finished(sweep_dir / "trials" / n, steps)}
            for name, node_id in where.items():
                logdir = sweep_dir / "trials" / name
                if node_id in done and _checkpointed(logdir) and not is_finished(logdir, steps):
                    return name, node_id
            return None

        name, node_id = _wait("a checkpointed trial on a node that finished one", victim, proc)
        node = next(n for n in cluster.worker_nodes if n.node_id == node_id)
        logdir = sweep_dir / "trials" / name
        _hard_kill_node(cluster, node, _trainer_pid(logdir))
        killed_at = check_run_dir(logdir)
        assert not is_finished(logdir, steps), "the trial finished before its node was killed"
        out, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    return {
        "dir": sweep_dir,
        "out": out,
        "rc": proc.returncode,
        "killed_trial": name,
        "killed_node": node_id,
        "killed_at": killed_at,
        "workers": workers,
        "state": json.loads((sweep_dir / "sweep.json").read_text())["trials"],
        "steps": steps,
    }


def test_trials_spread_over_the_nodes_and_every_trial_reaches_its_steps(node_killed):
    run = node_killed
    assert run["rc"] == 0, run["out"]
    assert "4 trials: 4 finished" in run["out"]
    rows = run["state"]
    assert len(rows) == 4 and all(r["status"] == "finished" for r in rows)
    for row in rows:
        check_finished_run(run["dir"] / row["logdir"], run["steps"])
        # sweep.json names the node (and host) each trial ran on.
        assert row["node_id"] == row["attempts"][-1]["node_id"] and row["hostname"]
    # Both worker nodes finished trials (the head has no CPU for one).
    assert {r["node_id"] for r in rows} == run["workers"]
    # The report finds every trial where the sweep wrote it.
    report = peg("report", run["dir"])
    assert report.returncode == 0, report.stderr
    html = (run["dir"] / "report" / "report.html").read_text()
    assert all(r["name"] in html for r in rows)


def test_a_killed_nodes_trial_is_retried_on_the_other_node_from_its_checkpoint(node_killed):
    run = node_killed
    rows = {r["name"]: r for r in run["state"]}
    killed = rows[run["killed_trial"]]
    # Two starts: on the killed node, then (retried by Ray Tune) on the surviving one.
    assert [a["node_id"] == run["killed_node"] for a in killed["attempts"]] == [True, False]
    assert all(len(r["attempts"]) == 1 for n, r in rows.items() if n != run["killed_trial"])
    # Resumed, not restarted: every episode file and metrics line written before the kill is
    # still there, untouched (or set aside, past the checkpoint, in metrics.jsonl.cut), each
    # episode and metrics event once (check_finished_run in the test above), and the dead
    # trainer's lock did not block the retry.
    assert not lost_data(run["killed_at"], run["dir"] / killed["logdir"])
    assert run["killed_at"]["episodes"]
    log = (run["dir"] / "logs" / f"{run['killed_trial']}.log").read_text()
    assert log.count("$ peg train") == 2 and "in use by another peg train" not in log


def test_a_killed_driver_is_resumed_by_rerunning_the_same_command(cluster, tmp_path_factory):
    """SIGKILL `peg sweep` once one trial has finished and the other has a checkpoint; the same
    command again skips the first and resumes the second."""
    while len(cluster.worker_nodes) < 2:  # the node the test above killed
        cluster.add_node(num_cpus=1, **NODE)
    cluster.wait_for_nodes()
    tmp = tmp_path_factory.mktemp("driver")
    spec = tmp / "two.yaml"
    spec.write_text(SMOKE.read_text().split("grid:")[0] + "grid: {steps: [200, 500]}\nseeds: [0]\n")
    sweep_dir = tmp / "sweep"
    short = sweep_dir / "trials" / "steps=200-seed=0"
    long = sweep_dir / "trials" / "steps=500-seed=0"
    proc = _start_sweep(spec, sweep_dir, cluster.address)
    try:
        _wait(
            "a finished trial beside a checkpointed one",
            lambda: is_finished(short, 200) and _checkpointed(long) and not is_finished(long, 500),
            proc,
        )
        proc.kill()
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    # The killed driver's trials end with it (Ray kills a dead driver's actors).
    pid = _trainer_pid(long)
    deadline = time.monotonic() + 60
    while _alive(pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _alive(pid), "the killed driver's peg train still runs"
    before = check_run_dir(long)
    assert not is_finished(long, 500)
    rerun = subprocess.run(
        [*PEG, "sweep", str(spec), "--dir", str(sweep_dir), "--address", cluster.address],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    assert "2 trials: 1 finished, 1 skipped" in rerun.stdout
    rows = {r["name"]: r for r in json.loads((sweep_dir / "sweep.json").read_text())["trials"]}
    assert rows["steps=200-seed=0"]["status"] == "skipped"
    assert len(rows["steps=200-seed=0"]["attempts"]) == 1
    assert rows["steps=500-seed=0"]["status"] == "finished"
    assert len(rows["steps=500-seed=0"]["attempts"]) == 2
    check_finished_run(short, 200)
    check_finished_run(long, 500)
    assert not lost_data(before, long) and before["episodes"]


def test_a_trial_waits_for_its_run_directory_lock_then_gives_up(tmp_path):
    """A trainer still ending (a killed driver's, or a dead node's on NFS until its lease ends)
    holds the run directory's lock: the trial's start waits for it, at most its timeout (then
    `peg train` fails naming the holder)."""
    from peg.sweep import _wait_for_lock

    def hold(seconds: float) -> subprocess.Popen:
        code = (
            "import sys, time\nfrom peg.run.rundir import RunLock\nlock = RunLock(sys.argv[1])\n"
            "print('locked', flush=True)\ntime.sleep(float(sys.argv[2]))"
        )
        holder = subprocess.Popen(
            [sys.executable, "-c", code, str(tmp_path), str(seconds)],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert holder.stdout.readline().strip() == "locked"
        return holder

    holder = hold(2)
    start = time.monotonic()
    _wait_for_lock(tmp_path, timeout=60)
    assert 1 < time.monotonic() - start < 30  # until the holder ended
    holder.wait(timeout=10)
    holder = hold(60)
    try:
        start = time.monotonic()
        _wait_for_lock(tmp_path, timeout=1)
        assert holder.poll() is None and 1 <= time.monotonic() - start < 10
    finally:
        holder.kill()
        holder.wait()
