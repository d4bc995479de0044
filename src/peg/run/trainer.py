"""The one training loop every method shares: methods differ only by goal picker and schedule."""

from __future__ import annotations

import copy
import random
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from peg import config as config_lib
from peg import faults
from peg.agent import Agent, obs_spec
from peg.config import Config
from peg.device import pick_device, resolve_precision
from peg.errors import ConfigError, NumericalFaultError, WriteError
from peg.goals.base import Goal, GoalPicker, PickContext
from peg.goals.registry import make_picker
from peg.replay import Replay
from peg.run.checkpoint import Checkpointer
from peg.run.driver import HandOver, rollout
from peg.run.env_config import make_run_env, resolve_env
from peg.run.evaluate import evaluate
from peg.run.logger import Logger
from peg.run.progress import Progress
from peg.run.rundir import RunLock, check_run_dir, checkpoint_config, settle_config
from peg.run.schedules import make_schedule


def to_batch(sample: dict[str, np.ndarray], key: str, device: torch.device) -> dict:
    return {
        "obs": torch.as_tensor(sample[key], device=device),
        "action": torch.as_tensor(sample["action"], device=device),
        "is_first": torch.as_tensor(sample["is_first"], device=device),
    }


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def check_against_env(cfg: Config, env) -> None:
    """Config values that only the environment can reject (before the run dir is touched)."""
    dim = int(np.prod(np.shape(env.goal_low)))
    for name in ("init_mean", "search_low", "search_high"):
        values = getattr(cfg.planner, name)
        if values is not None and len(values) != dim:
            raise ConfigError(
                f"planner.{name} has {len(values)} values, the goal space of {cfg.env!r} has {dim}"
            )


class _Stopped(Exception):
    """A stop signal arrived inside a batch of episodes: the batch is abandoned."""


class Trainer:
    """Wires env, replay, agent, picker, schedule, logger and checkpoints for one run directory."""

    def __init__(self, cfg: Config) -> None:
        faults.point("start")
        self.cfg = cfg
        self.logdir = Path(cfg.logdir)
        # Everything that can reject the config by name comes before the run directory is touched.
        self.device = pick_device(cfg.device)
        self.precision = resolve_precision(cfg.precision, self.device)
        resolve_env(cfg, self.logdir)
        self.envs = [make_run_env(cfg) for _ in range(cfg.envs)]
        probe = self.envs[0]
        picker_name, schedule_name = config_lib.picker_and_schedule(cfg)
        self.picker: GoalPicker = make_picker(picker_name, cfg, probe)
        self.schedule = make_schedule(schedule_name)
        check_against_env(cfg, probe)
        # Checks only; the run directory is first written once its checkpoint is restored, so a
        # resume that fails (e.g. --force-config with other model sizes) leaves it as it was.
        check_run_dir(self.logdir, cfg)
        # One trainer per run directory: a second one would log every event twice and overwrite
        # the first one's episodes. Every write below happens under this lock.
        self._lock = RunLock(self.logdir)
        try:
            self._setup(cfg, probe)
        except BaseException:
            self._lock.release()
            raise

    def _setup(self, cfg: Config, probe) -> None:
        """Agent, replay, checkpoint and logger, under the run directory's lock."""
        seed_everything(cfg.seed)
        self.eval_envs = [make_run_env(cfg) for _ in range(len(probe.eval_goals()))]
        self.key = probe.obs_key
        self.agent = Agent(obs_spec(probe), cfg, self.device, self.precision)
        self.replay = Replay(cfg.replay_capacity, self.logdir / "replay", seed=cfg.seed)
        self.replay.load(set_aside_damaged=True)
        self.checkpointer = Checkpointer(self.logdir / "checkpoints")
        self.rng = np.random.default_rng(cfg.seed)
        self.updates = 0
        self.consecutive_faults = 0
        self.last_eval_episode = 0
        self.last_log_episode = 0
        self.last_ckpt_episode = 0
        self.elapsed = 0.0
        self.last_eval: dict[str, Any] | None = None
        self.window: dict[str, list[float]] = {}  # update metrics since the last log event
        self.batch_start: dict[str, Any] | None = None  # state before the batch in flight
        self.resumed = self._restore()
        settle_config(self.logdir, cfg, self._ckpt_config)
        resuming = self.resumed or self.episodes > 0
        self.logger = Logger(self.logdir, keep_until=self.ckpt_env_steps if resuming else None)
        self._stop_signal: int | None = None

    # ------------------------------------------------------------------------- state
    @property
    def env_steps(self) -> int:
        return self.replay.total_steps

    @property
    def episodes(self) -> int:
        return self.replay.total_episodes

    def state(self) -> dict[str, Any]:
        return {
            "agent": self.agent.full_state(),
            "picker": self.picker.state_dict(),
            "replay": self.replay.state_dict(),
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "counters": {
                "updates": self.updates,
                "last_eval_episode": self.last_eval_episode,
                "last_log_episode": self.last_log_episode,
                "last_ckpt_episode": self.last_ckpt_episode,
                "elapsed": self.elapsed + (time.time() - self._start),
                "env_steps": self.env_steps,
                "episodes": self.episodes,
                "consecutive_faults": self.consecutive_faults,
            },
            "window": {k: list(v) for k, v in self.window.items()},
            "last_eval": self.last_eval,
            "config": config_lib.to_dict(self.cfg),
        }

    def _restore(self) -> bool:
        """Load the newest good checkpoint. Episodes on disk that are newer than it are kept:
        the picker observes them again, and the RNGs are re-derived from the episode count so
        that the next episodes are new ones, not replays of those (see docs/reliability.md)."""
        self._start = time.time()
        self.checkpointer.remove_stale_temps()
        state = self.checkpointer.load_latest(map_location=self.device)
        self.ckpt_env_steps = -1
        self._ckpt_config = None
        ckpt_episodes = 0
        if state is not None:
            self._ckpt_config = checkpoint_config(state)
            try:
                self.agent.load_full_state(state["agent"])
                self.picker.load_state_dict(state["picker"])
            except (RuntimeError, KeyError, ValueError) as e:
                # torch lists the mismatches one per line below a header; name the first.
                lines = [ln.strip() for ln in str(e).strip().splitlines()] or [type(e).__name__]
                msg = lines[1] if len(lines) > 1 and lines[0].endswith(":") else lines[0]
                raise ConfigError(
                    f"the checkpoint in {self.logdir / 'checkpoints'} does not fit this config "
                    f"({msg[:200]}); a run with other model sizes needs a new logdir"
                ) from e
            self.replay.load_state_dict(state["replay"])
            self.rng.bit_generator.state = state["rng"]
            torch.set_rng_state(state["torch_rng"])
            c = state["counters"]
            self.updates = c["updates"]
            self.last_eval_episode = c["last_eval_episode"]
            self.last_log_episode = c["last_log_episode"]
            self.last_ckpt_episode = c["last_ckpt_episode"]
            self.elapsed = c["elapsed"]
            self.consecutive_faults = c.get("consecutive_faults", 0)
            self.window = {k: list(v) for k, v in state.get("window", {}).items()}
            self.last_eval = state["last_eval"]
            self.ckpt_env_steps = int(c["env_steps"])
            ckpt_episodes = int(c.get("episodes", state["replay"]["total_episodes"]))
        newer = self.episodes - ckpt_episodes
        if newer > 0:
            # Episodes completed after the checkpoint: the picker has not seen them (the replay
            # holds the newest episodes, so these are in memory unless they exceed its capacity).
            for ep in self.replay.episodes(last=newer):
                self.picker.observe(ep)
            seq = np.random.SeedSequence([self.cfg.seed, self.episodes])
            self.rng = np.random.default_rng(seq)
            torch.manual_seed(int(seq.generate_state(1, np.uint64)[0] >> np.uint64(1)))
        return state is not None

    def save(self, scheduled: bool = True) -> Path:
        """Checkpoint now. `scheduled=False` (a stop by signal) keeps the checkpoint schedule,
        so a stopped and resumed run checkpoints at the same episodes as an uninterrupted one."""
        if scheduled:
            self.last_ckpt_episode = self.episodes
        return self.checkpointer.save(self.state(), self.updates)

    # ------------------------------------------------------------------------- pieces
    def updates_due(self, in_flight: int = 0) -> int:
        """Pretraining updates after prefill, then one update every `train_every` env steps;
        `in_flight` env steps of the episodes being collected count with those on disk."""
        cfg = self.cfg
        steps = self.env_steps + in_flight
        if steps < cfg.prefill or self.replay.num_episodes == 0:
            return 0
        return cfg.pretrain + (steps - cfg.prefill) // cfg.train_every

    def train_owed(self, in_flight: int = 0) -> bool:
        """Run the updates `updates_due(in_flight)` asks for, their metrics into the window; a
        stop signal ends them between two updates (the rest stay owed: `updates_due` derives
        them from the env steps, so a resumed run does them as if never stopped). Returns
        whether any ran."""
        before = self.updates
        while self.updates < self.updates_due(in_flight) and self._stop_signal is None:
            for k, v in self.update().items():
                self.window.setdefault(k, []).append(v)
        return self.updates > before

    def train_batch(self, recent: bool) -> dict[str, float]:
        cfg = self.cfg
        window = cfg.recent_window if recent and cfg.recent_window > 0 else None
        sample = self.replay.sample(cfg.batch, cfg.seq_len, rng=self.rng, recent=window)
        return self.agent.train_step(to_batch(sample, self.key, self.device))

    def update(self) -> dict[str, float]:
        """One update: a uniform batch, plus a recent one with `recent_batch` after the
        pretraining updates (the original pretrains on uniform batches only)."""
        faults.point("update")
        metrics = self.train_batch(recent=False)
        if self.cfg.recent_batch and self.updates >= self.cfg.pretrain:
            recent = self.train_batch(recent=True)
            metrics = {k: (v + recent[k]) / 2 for k, v in metrics.items()}
        self.updates += 1
        faulty = any(v > 0 for k, v in metrics.items() if k.endswith("skipped"))
        self.consecutive_faults = self.consecutive_faults + 1 if faulty else 0
        if self.consecutive_faults >= self.cfg.max_faults:
            good = self.checkpointer.paths()
            kept = (
                f"the last good checkpoint is {good[-1]}"
                if good
                else "no checkpoint had been written yet"
            )
            raise NumericalFaultError(
                f"{self.consecutive_faults} consecutive updates had non-finite losses or "
                f"gradients (update {self.updates}); stopped without saving, {kept}"
            )
        return metrics

    def collect(self, random_actions: bool) -> list[dict[str, np.ndarray]]:
        """One batch of episodes, one per env, written to the replay (after a SIGKILL between
        the writes of a batch, only the episodes that batch still lacks, so the batches stay
        aligned and the run ends at the steps of an uninterrupted one). With the policies acting,
        the updates their steps are owed run after each lockstep step, so no policy acts on
        weights more than one lockstep step behind.

        A stop signal abandons the batch at the next lockstep step or between two updates
        (raising `_Stopped`): its episodes are not written, and `self.batch_start` holds the
        state the batch started from, which the stop checkpoint saves, so the resumed run
        collects the same batch again, as if never stopped."""
        faults.point("collect")
        self.batch_start = copy.deepcopy(self.state())  # (cheap next to a batch's updates)
        n = len(self.envs) - self.episodes % len(self.envs)
        first = self.episodes
        plans = [self.schedule.plan(first + i) for i in range(n)]
        goals = self.envs[0].eval_goals()

        def choose(i: int, latent, state: np.ndarray) -> np.ndarray | Goal:
            if random_actions:
                return goals[self.rng.integers(len(goals))]
            ctx = PickContext(self.agent, self.envs[i], self.replay, latent, state, self.rng)
            return self.picker.pick(ctx)

        def on_step(taken: int) -> bool:
            changed = not random_actions and self.train_owed(taken)
            if self._stop_signal is not None:
                raise _Stopped
            return changed

        ge = self.cfg.go_explore
        episodes = rollout(
            self.envs[:n],
            None if random_actions else self.agent,
            plans,
            choose,
            seeds=self.rng.integers(2**31, size=n),
            hand_over=HandOver(ge.goal_steps, ge.subgoal_threshold),
            rng=self.rng,
            on_step=on_step,
        )
        self.batch_start = None
        for ep in episodes:
            try:
                self.replay.add(ep)
            except OSError as e:
                raise WriteError(
                    f"could not write episode {self.replay.next_index} to "
                    f"{self.logdir / 'replay'} ({e.strerror or e}); the episodes already there "
                    "are intact; free space and rerun the same command to resume"
                ) from e
            self.picker.observe(ep)
        return episodes

    def run_eval(self) -> dict[str, Any]:
        result = evaluate(self.eval_envs, self.agent, self.cfg.eval_episodes, self.rng)
        self.last_eval_episode = self.episodes
        self.last_eval = {**result, "env_steps": self.env_steps}
        metrics: dict[str, Any] = {"eval/success_mean": result["success_mean"]}
        for g, s in enumerate(result["success_per_goal"]):
            metrics[f"eval/success/goal_{g}"] = s
        for name, s in result["success_groups"].items():
            metrics[f"eval/success_{name}"] = s
        metrics["time/elapsed"] = self.wall_time()
        self.logger.log(self.env_steps, metrics)
        return result

    def log_train(self, seconds: float, fps_steps: int, fps_updates: int) -> None:
        metrics: dict[str, Any] = {f"train/{k}": float(np.mean(v)) for k, v in self.window.items()}
        metrics["fps/env"] = (self.env_steps - fps_steps) / max(seconds, 1e-9)
        metrics["fps/update"] = (self.updates - fps_updates) / max(seconds, 1e-9)
        metrics["replay/episodes"] = self.episodes
        metrics["replay/bytes_per_step"] = self.replay.bytes_per_step()
        metrics["train/updates"] = self.updates
        metrics["time/elapsed"] = self.wall_time()
        self.logger.log(self.env_steps, metrics)
        self.window.clear()
        self.last_log_episode = self.episodes

    def wall_time(self) -> float:
        return self.elapsed + (time.time() - self._start)

    # ------------------------------------------------------------------------- loop
    def _on_signal(self, signum: int, _frame: Any) -> None:
        self._stop_signal = signum

    def _finish(self, progress: Progress, handlers: dict, quiet: bool) -> None:
        """Close the progress bar and the logger (`quiet`: its errors give way to the one
        being raised), release the run directory, restore the signal handlers."""
        progress.close()
        try:
            self.logger.close(quiet=quiet)
        finally:
            self._lock.release()
            for s, h in handlers.items():
                signal.signal(s, h)

    def train(self) -> dict[str, Any]:
        """Train until `cfg.steps` env steps; returns the final evaluation.

        Each round: the updates the episodes on disk are owed (pretraining, or on resume), then
        logging, evaluation and checkpoint when due, then one batch of episodes with the
        updates owed during it. A SIGINT or SIGTERM stops between two updates (or two lockstep
        steps; a batch of episodes is then abandoned and redone on resume) or at the end of an
        evaluation, then the run checkpoints and returns {}; rerunning continues exactly where
        it stopped.
        """
        cfg = self.cfg
        old_handlers = {
            s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)
        }
        progress = Progress(cfg.steps, cfg.prefill, enabled=cfg.progress)
        progress.update(self.env_steps, self.last_eval)
        fps_t, fps_steps, fps_updates = time.time(), self.env_steps, self.updates
        try:
            while True:
                self.train_owed()
                if self._stop_signal is not None:
                    break
                if self.updates > 0:
                    if self.episodes - self.last_log_episode >= cfg.log_every:
                        now = time.time()
                        self.log_train(now - fps_t, fps_steps, fps_updates)
                        fps_t, fps_steps, fps_updates = now, self.env_steps, self.updates
                    if self.episodes - self.last_eval_episode >= cfg.eval_every:
                        self.run_eval()
                    if self.episodes - self.last_ckpt_episode >= cfg.checkpoint_every:
                        self.save()
                progress.update(self.env_steps, self.last_eval)
                if self.env_steps >= cfg.steps or self._stop_signal is not None:
                    break
                try:
                    self.collect(random_actions=self.env_steps < cfg.prefill)
                except _Stopped:
                    break
            if self._stop_signal is None and (
                self.last_eval is None or self.last_eval["env_steps"] != self.env_steps
            ):
                self.run_eval()
            if self.batch_start is not None:  # the stop abandoned a batch: save its start
                self.batch_start["counters"]["elapsed"] = self.wall_time()
                self.checkpointer.save(self.batch_start, self.batch_start["counters"]["updates"])
            else:
                self.save(scheduled=self._stop_signal is None)
        except BaseException:
            self._finish(progress, old_handlers, quiet=True)
            raise
        self._finish(progress, old_handlers, quiet=False)
        if self._stop_signal is not None:
            name = signal.Signals(self._stop_signal).name
            print(
                f"stopped by {name} at {self.env_steps} env steps; checkpoint saved. "
                f"Resume with the same command (logdir {self.logdir})."
            )
            return {}
        return self.last_eval or {}
