"""`peg sweep`: the trials of a sweep file on Ray Tune, each an ordinary, resumable run directory.

Every trial is `peg train` in a subprocess (the one training loop, in its own main thread so its
signal handling and checkpoints work as in a plain run), writing ``SWEEP_DIR/trials/NAME/``.
Rerunning a sweep skips the trials that reached their steps and resumes the others. A trial that
fails is recorded with its error; the others go on.

Sweep directory::

    sweep.yaml      the sweep file as last run
    sweep.json      every trial: its swept fields, seed, status, error, final success, attempts
    trials/NAME/    the run directories (config.yaml, metrics.jsonl, tensorboard/, ...)
    logs/NAME.log   each trial's `peg train` output
    logs/NAME.attempts.jsonl  every start of the trial: the node id, host and time
    ray/            Ray Tune's own experiment state
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from peg.errors import ConfigError, MissingExtraError, PegError, RunDirError, WriteError
from peg.run.logger import read_metrics
from peg.run.rundir import LOCK_NAME, RunLock, check_writable, write_text_atomic
from peg.sweep_spec import SweepSpec, Trial

STATE_FILE = "sweep.json"
TRIALS_DIR = "trials"
LOGS_DIR = "logs"
MAX_RETRIES = 3
"""How often Ray Tune restarts a trial whose worker or node died (a killed or preempted
machine); each restart resumes the run directory from its last checkpoint. A trial whose
`peg train` fails by itself (an exit code) is not retried: it would fail the same way."""
LOCK_WAIT_S = 120
"""How long a trial waits for its run directory's lock before starting `peg train`: a killed
driver's trainer may still be checkpointing, and on NFS a dead node's lock lasts until the
server's lease ends (NFSv4: 90 s by default)."""
PROBE_TIMEOUT_S = 120
"""How long the start-up check waits for every node of a cluster to answer."""


def final_eval(logdir: Path) -> dict[str, Any] | None:
    """The last evaluation of a run directory (`step`, `success_mean`), or None before the first.
    Reads metrics.jsonl only, so it works on live runs."""
    events = [e for e in read_metrics(Path(logdir) / "metrics.jsonl") if "eval/success_mean" in e]
    if not events:
        return None
    last = events[-1]
    return {"step": int(last["step"]), "success_mean": float(last["eval/success_mean"])}


def is_finished(logdir: Path, steps: int) -> bool:
    """Whether a run was evaluated at (or after) its last env step and checkpointed there. A
    trainer killed between its final evaluation and its final checkpoint is not finished:
    rerunning resumes it from its newest checkpoint."""
    last = final_eval(logdir)
    if last is None or last["step"] < steps:
        return False
    from peg.run.checkpoint import checkpoint_env_steps  # torch: only once a run has ended

    saved = checkpoint_env_steps(logdir)
    return saved is not None and saved >= last["step"]


# ----------------------------------------------------------------------------- the trial
def _die_with_parent() -> None:
    """In the child: get SIGTERM when the Ray worker thread that started us dies, so a
    stopped sweep checkpoints its trials (peg train stops cleanly on SIGTERM)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _error_line(log: Path) -> str:
    """The `peg: error: ...` line of a trial's log, else its last non-empty line."""
    try:
        lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "no log"
    for line in reversed(lines):
        if line.startswith("peg: error:"):
            return line.removeprefix("peg: error:").strip()
    return lines[-1] if lines else "no output"


class TrialError(RuntimeError):
    """A trial's `peg train` was killed by a signal (Ray Tune retries the trial)."""


def _wait_for_lock(logdir: Path, timeout: float) -> None:
    """Return once no other `peg train` holds the run directory, or after `timeout` seconds
    (then `peg train` itself fails naming the holder)."""
    if not (logdir / LOCK_NAME).exists():
        return
    deadline = time.monotonic() + timeout
    while True:
        try:
            RunLock(logdir).release()
            return
        except RunDirError:
            if time.monotonic() > deadline:
                return
            time.sleep(1)


def _record_attempt(path: Path) -> None:
    """Append this start of a trial (the node it runs on) to its attempts file."""
    import ray

    entry = {
        "node_id": ray.get_runtime_context().get_node_id(),
        "hostname": socket.gethostname(),
        "started": round(time.time(), 3),
    }
    with open(path, "a") as out:
        out.write(json.dumps(entry) + "\n")


def read_attempts(path: Path) -> list[dict[str, Any]]:
    """The attempts a trial's attempts file records, oldest first (a cut last line skipped)."""
    try:
        lines = Path(path).read_text().splitlines()
    except OSError:
        return []
    attempts = []
    for line in lines:
        with contextlib.suppress(ValueError):
            attempts.append(json.loads(line))
    return attempts


def run_trial(config: dict[str, Any]) -> dict[str, Any]:
    """Ray Tune trainable: run one trial's `peg train` to completion (resuming its run dir).
    A `peg train` that fails is returned as `trial_error`; one killed by a signal raises, so
    that Tune retries the trial."""
    trial = config["trial"]
    logdir, log = Path(trial["logdir"]), Path(trial["log"])
    log.parent.mkdir(parents=True, exist_ok=True)
    _record_attempt(Path(trial["attempts"]))
    _wait_for_lock(logdir, LOCK_WAIT_S)
    threads = max(1, int(trial["cpus"]))
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "PYTHONWARNINGS": "ignore"}
    cmd = [sys.executable, "-m", "peg.cli", "train", *trial["args"]]
    with open(log, "a") as out:
        out.write(f"$ peg train {' '.join(trial['args'])}\n")
        out.flush()
        # Its own session: Ray's kill of the worker's process group does not reach it; it
        # gets SIGTERM (checkpoint, exit) from _die_with_parent instead.
        rc = subprocess.run(
            cmd,
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
            preexec_fn=_die_with_parent,
            start_new_session=True,
        ).returncode
    if rc < 0:
        raise TrialError(f"peg train was killed by signal {-rc}: {_error_line(log)}")
    if rc != 0:
        return {"trial_error": f"peg train exited with code {rc}: {_error_line(log)}"}
    last = final_eval(logdir)
    if last is None or last["step"] < trial["steps"]:
        reached = 0 if last is None else last["step"]
        return {
            "trial_error": f"stopped at {reached} of {trial['steps']} env steps; rerun the "
            "sweep to resume"
        }
    return {"success_mean": last["success_mean"], "env_steps": last["step"]}


# ----------------------------------------------------------------------------- the sweep
def _error_message(error: BaseException) -> str:
    """The trial's own error line out of Ray's wrapped exception."""
    cause = getattr(error, "cause", None) or error
    text = str(cause).strip().splitlines()
    return text[-1] if text else type(cause).__name__


def _write_json(path: Path, data: Any) -> None:
    write_text_atomic(
        path,
        json.dumps(data, indent=1) + "\n",
        "the trials' run directories and the previous sweep.json are intact; free space and "
        "rerun the sweep",
    )


def _row(spec: SweepSpec, trial: Trial) -> dict[str, Any]:
    """A trial's entry in sweep.json before it runs; its config is checked here."""
    from peg.cli import parse_train_config

    logdir = spec.dir / TRIALS_DIR / trial.name
    row: dict[str, Any] = {
        "name": trial.name,
        "logdir": str(Path(TRIALS_DIR) / trial.name),
        "cell": trial.cell,
        "seed": trial.seed,
        "command": "peg train " + " ".join(trial.train_args(logdir)),
        "status": "pending",
        "error": None,
    }
    try:
        row["steps"] = parse_train_config(trial.train_args(logdir)).steps
    except PegError as e:
        row.update(status="failed", error=f"invalid config: {e}")
    return row


def _check_reachable(address: str) -> None:
    """Fail fast on a HOST:PORT nobody listens on (Ray itself retries for minutes)."""
    import socket

    if address == "auto" or "://" in address:
        return
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"--address must be HOST:PORT, ray://HOST:PORT or auto, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=10).close()
    except OSError as e:
        raise PegError(f"cannot reach a Ray cluster at {address} ({e.strerror or e})") from e


def _ray_trial_name(trial: Any) -> str:
    return trial.config["trial"]["name"]


def _probe(path: str) -> dict[str, Any]:
    """On a node: whether the driver's probe file is there, and the node's host name."""
    return {"sees": Path(path).is_file(), "hostname": socket.gethostname()}


def _check_nodes(ray: Any, root: Path, resources: dict[str, float]) -> None:
    """Refuse a cluster where a node that could run a trial does not see the sweep directory
    at the same path, or cannot import peg. Nodes that join later are not checked."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    nodes = [
        n
        for n in ray.nodes()
        if n["Alive"]
        and n["Resources"].get("CPU", 0) >= resources["cpu"]
        and n["Resources"].get("GPU", 0) >= resources["gpu"]
    ]
    probe = root / f".probe-{socket.gethostname()}-{os.getpid()}"
    try:
        probe.write_text("peg sweep: checking that every node sees this directory\n")
    except OSError as e:
        raise WriteError(f"could not write {probe} ({e.strerror or e})") from e
    task = ray.remote(num_cpus=0)(_probe)
    deadline = time.monotonic() + PROBE_TIMEOUT_S
    try:
        refs = [
            task.options(
                scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)
            ).remote(str(probe))
            for n in nodes
        ]
        for node, ref in zip(nodes, refs, strict=True):
            where = f"node {node['NodeManagerAddress']} ({node['NodeID'][:12]})"
            try:
                answer = ray.get(ref, timeout=max(1.0, deadline - time.monotonic()))
            except ray.exceptions.GetTimeoutError as e:
                raise PegError(f"{where} did not answer in {PROBE_TIMEOUT_S} s") from e
            except ray.exceptions.RayError as e:
                raise PegError(
                    f"{where} cannot run peg ({_error_message(e)}); install peg on every node"
                ) from e
            if not answer["sees"]:
                raise PegError(
                    f"the sweep directory {root} is not on {where}, host {answer['hostname']}: "
                    "put it on storage every node mounts at the same path (NFS or similar)"
                )
    finally:
        probe.unlink(missing_ok=True)


def _ray_results(
    spec: SweepSpec, rows: list[dict[str, Any]], address: str | None, num_cpus: int | None
) -> dict[str, dict[str, Any]]:
    """Run the given trials on Ray Tune; {name: {"result": ...} or {"error": ...}}."""
    # Ray's own TensorBoard and CSV loggers would write a second copy of the metrics into ray/
    # (and double the runs TensorBoard shows); the run directories hold them. Only its small
    # result.json per trial is kept.
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")
    # A stopped trial's worker is killed; Ray would SIGKILL its `peg train` with it. Left alone,
    # peg train gets SIGTERM (_die_with_parent), checkpoints and exits (a local Ray only; on a
    # cluster a killed trial resumes from its last periodic checkpoint).
    os.environ.setdefault("RAY_kill_child_processes_on_worker_exit", "false")
    try:
        import ray
        from ray import tune
        from ray.tune.logger import JsonLoggerCallback
    except ImportError as e:
        raise MissingExtraError(
            "peg sweep needs Ray Tune (extra 'sweep'): pip install -e '.[sweep]'"
        ) from e
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            kwargs["address"] = address
        else:
            # "local": a new Ray of our own, not a cluster ray_current_cluster or RAY_ADDRESS
            # names (ray.init's default would join one, and then refuse num_cpus).
            kwargs["address"] = "local"
            kwargs["num_cpus"] = num_cpus or os.cpu_count() or 1
        try:
            ray.init(**kwargs)
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise PegError(f"cannot start or reach Ray at {address or 'local'} ({e})") from e
    root = spec.dir.resolve()
    trials = [
        {
            "name": row["name"],
            "args": row["args"],
            "logdir": str(root / row["logdir"]),
            "log": str(root / LOGS_DIR / f"{row['name']}.log"),
            "attempts": str(_attempts_file(root, row["name"])),
            "steps": row["steps"],
            "cpus": spec.resources["cpu"],
        }
        for row in rows
    ]
    resources = {"cpu": spec.resources["cpu"], "gpu": spec.resources["gpu"]}
    out: dict[str, dict[str, Any]] = {}
    try:
        if address:
            _check_nodes(ray, root, resources)
        tuner = tune.Tuner(
            tune.with_resources(run_trial, resources),
            param_space={"trial": tune.grid_search(trials)},
            tune_config=tune.TuneConfig(
                trial_name_creator=_ray_trial_name, trial_dirname_creator=_ray_trial_name
            ),
            run_config=tune.RunConfig(
                name="tune",
                storage_path=str(root / "ray"),
                verbose=0,
                callbacks=[JsonLoggerCallback()],
                failure_config=tune.FailureConfig(max_failures=MAX_RETRIES, fail_fast=False),
            ),
        )
        for result in tuner.fit():
            name = result.config["trial"]["name"]
            if result.error is not None:
                out[name] = {"error": _error_message(result.error)}
            elif (result.metrics or {}).get("trial_error"):
                out[name] = {"error": result.metrics["trial_error"]}
            else:
                out[name] = {"result": result.metrics}
    finally:
        if started:
            ray.shutdown()
    return out


def _attempts_file(root: Path, name: str) -> Path:
    return root / LOGS_DIR / f"{name}.attempts.jsonl"


def run_sweep(
    spec: SweepSpec,
    address: str | None = None,
    num_cpus: int | None = None,
) -> list[dict[str, Any]]:
    """Run every trial of `spec` that has not finished; returns the rows of sweep.json."""
    if num_cpus is not None and num_cpus <= 0:
        raise ConfigError(f"--num-cpus must be a positive integer, got {num_cpus}")
    if address:
        _check_reachable(address)
    trials = spec.trials()
    rows = [_row(spec, t) for t in trials]
    for trial, row in zip(trials, rows, strict=True):
        row["args"] = trial.train_args(spec.dir.resolve() / row["logdir"])
    check_writable(spec.dir, "sweep directory")
    try:
        spec.dir.mkdir(parents=True, exist_ok=True)
        if spec.path.resolve() != (spec.dir / "sweep.yaml").resolve():
            shutil.copyfile(spec.path, spec.dir / "sweep.yaml")
    except OSError as e:
        raise WriteError(f"could not write {spec.dir / 'sweep.yaml'} ({e.strerror or e})") from e
    todo = []
    for row in rows:
        if row["status"] == "failed":
            continue
        if is_finished(spec.dir / row["logdir"], row["steps"]):
            row["status"] = "skipped"
        else:
            todo.append(row)
    state = spec.dir / STATE_FILE
    # Trials of earlier sweep files run into this directory stay listed (their runs are there).
    names = {row["name"] for row in rows}
    earlier = [row for row in read_sweep(spec.dir) or [] if row.get("name") not in names]
    _write_json(state, {"spec": str(spec.path), "trials": _public(rows) + earlier})
    if todo:
        results = _ray_results(spec, todo, address, num_cpus)
        for row in todo:
            got = results.get(row["name"], {})
            if "error" in got:
                row.update(status="failed", error=got["error"])
            elif is_finished(spec.dir / row["logdir"], row["steps"]):
                row["status"] = "finished"
            else:  # the sweep was stopped (Ctrl-C) while the trial ran or waited
                last = final_eval(spec.dir / row["logdir"])
                reached = 0 if last is None else last["step"]
                row.update(
                    status="stopped",
                    error=f"last evaluated at {reached} of {row['steps']} env steps; rerun the "
                    "sweep to resume",
                )
    for row in rows:
        last = final_eval(spec.dir / row["logdir"])
        row["success_mean"] = None if last is None else last["success_mean"]
        row["env_steps"] = None if last is None else last["step"]
        # Every start of the trial (several: retried after a lost node, or resumed by reruns).
        row["attempts"] = read_attempts(_attempts_file(spec.dir, row["name"]))
        where = row["attempts"][-1] if row["attempts"] else {}
        row["node_id"], row["hostname"] = where.get("node_id"), where.get("hostname")
    _write_json(state, {"spec": str(spec.path), "trials": _public(rows) + earlier})
    return _public(rows)


def _public(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in row.items() if k != "args"} for row in rows]


def read_sweep(sweep_dir: Path) -> list[dict[str, Any]] | None:
    """The trials of a sweep directory's sweep.json, or None if it is not a sweep directory."""
    path = Path(sweep_dir) / STATE_FILE
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())["trials"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def summary(rows: list[dict[str, Any]]) -> str:
    """A few lines: counts per status, then every failure with its error."""
    counts: dict[str, int] = {}
    for row in rows:
        counts[row["status"]] = counts.get(row["status"], 0) + 1
    lines = [
        f"{len(rows)} trials: " + ", ".join(f"{n} {status}" for status, n in sorted(counts.items()))
    ]
    ranked = sorted(
        (r for r in rows if r.get("success_mean") is not None),
        key=lambda r: -r["success_mean"],
    )
    for row in ranked[:5]:
        value = row["success_mean"]
        shown = "nan" if isinstance(value, float) and math.isnan(value) else f"{value:.3f}"
        lines.append(f"  {shown}  {row['name']} ({row['env_steps']} env steps)")
    for row in rows:
        if row["status"] in ("failed", "stopped"):
            lines.append(f"{row['status'].upper()} {row['name']}: {row['error']}")
    return "\n".join(lines)
