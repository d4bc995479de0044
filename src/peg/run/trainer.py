"""The one training loop every method shares: methods differ only by goal picker and schedule."""

from __future__ import annotations

import random
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from peg import config as config_lib
from peg.agent import Agent, obs_spec
from peg.config import Config
from peg.device import pick_device, resolve_precision
from peg.envs.registry import make_env
from peg.errors import NumericalFaultError
from peg.goals.base import GoalPicker, PickContext
from peg.goals.registry import make_picker
from peg.replay import Replay
from peg.run.checkpoint import Checkpointer
from peg.run.driver import HandOver, rollout
from peg.run.evaluate import evaluate
from peg.run.logger import Logger
from peg.run.progress import Progress
from peg.run.rundir import prepare_run_dir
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


class Trainer:
    """Wires env, replay, agent, picker, schedule, logger and checkpoints for one run directory."""

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.logdir = Path(cfg.logdir)
        # Everything that can reject the config by name comes before the run directory is touched.
        self.device = pick_device(cfg.device)
        self.precision = resolve_precision(cfg.precision, self.device)
        self.envs = [make_env(cfg.env) for _ in range(cfg.envs)]
        probe = self.envs[0]
        picker_name, schedule_name = config_lib.picker_and_schedule(cfg)
        self.picker: GoalPicker = make_picker(picker_name, cfg, probe)
        self.schedule = make_schedule(schedule_name)
        prepare_run_dir(self.logdir, cfg)
        seed_everything(cfg.seed)
        self.eval_envs = [make_env(cfg.env) for _ in range(len(probe.eval_goals()))]
        self.key = probe.obs_key
        self.agent = Agent(obs_spec(probe), cfg, self.device, self.precision)
        self.replay = Replay(cfg.replay_capacity, self.logdir / "replay", seed=cfg.seed)
        self.replay.load()
        self.checkpointer = Checkpointer(self.logdir / "checkpoints")
        self.rng = np.random.default_rng(cfg.seed)
        self.updates = 0
        self.consecutive_faults = 0
        self.last_eval_episode = 0
        self.last_log_episode = 0
        self.last_ckpt_episode = 0
        self.elapsed = 0.0
        self.last_eval: dict[str, Any] | None = None
        self.resumed = self._restore()
        self.logger = Logger(self.logdir)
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
            },
            "last_eval": self.last_eval,
        }

    def _restore(self) -> bool:
        self._start = time.time()
        state = self.checkpointer.load_latest(map_location=self.device)
        if state is None:
            return False
        self.agent.load_full_state(state["agent"])
        self.picker.load_state_dict(state["picker"])
        self.replay.load_state_dict(state["replay"])
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        c = state["counters"]
        self.updates = c["updates"]
        self.last_eval_episode = c["last_eval_episode"]
        self.last_log_episode = c["last_log_episode"]
        self.last_ckpt_episode = c["last_ckpt_episode"]
        self.elapsed = c["elapsed"]
        self.last_eval = state["last_eval"]
        return True

    def save(self) -> Path:
        self.last_ckpt_episode = self.episodes
        return self.checkpointer.save(self.state(), self.updates)

    # ------------------------------------------------------------------------- pieces
    def updates_due(self) -> int:
        """Pretraining updates after prefill, then one update every `train_every` env steps."""
        cfg = self.cfg
        if self.env_steps < cfg.prefill:
            return 0
        return cfg.pretrain + (self.env_steps - cfg.prefill) // cfg.train_every

    def train_batch(self, recent: bool) -> dict[str, float]:
        cfg = self.cfg
        window = cfg.recent_window if recent and cfg.recent_window > 0 else None
        sample = self.replay.sample(cfg.batch, cfg.seq_len, rng=self.rng, recent=window)
        return self.agent.train_step(to_batch(sample, self.key, self.device))

    def update(self) -> dict[str, float]:
        metrics = self.train_batch(recent=False)
        if self.cfg.recent_batch:
            recent = self.train_batch(recent=True)
            metrics = {k: (v + recent[k]) / 2 for k, v in metrics.items()}
        self.updates += 1
        faulty = any(v > 0 for k, v in metrics.items() if k.endswith("skipped"))
        self.consecutive_faults = self.consecutive_faults + 1 if faulty else 0
        if self.consecutive_faults >= self.cfg.max_faults:
            raise NumericalFaultError(
                f"{self.consecutive_faults} consecutive updates had non-finite losses or "
                f"gradients (update {self.updates}); stopped without saving, the last good "
                f"checkpoint is in {self.logdir / 'checkpoints'}"
            )
        return metrics

    def collect(self, random_actions: bool) -> list[dict[str, np.ndarray]]:
        n = len(self.envs)
        first = self.episodes
        plans = [self.schedule.plan(first + i) for i in range(n)]
        goals = self.envs[0].eval_goals()

        def choose(i: int, latent, state: np.ndarray) -> np.ndarray:
            if random_actions:
                return goals[self.rng.integers(len(goals))]
            ctx = PickContext(self.agent, self.envs[i], self.replay, latent, state, self.rng)
            return self.picker.pick(ctx)

        ge = self.cfg.go_explore
        episodes = rollout(
            self.envs,
            None if random_actions else self.agent,
            plans,
            choose,
            seeds=self.rng.integers(2**31, size=n),
            hand_over=HandOver(ge.goal_steps, ge.subgoal_threshold),
            rng=self.rng,
        )
        for ep in episodes:
            self.replay.add(ep)
            self.picker.observe(ep)
        return episodes

    def run_eval(self) -> dict[str, Any]:
        result = evaluate(self.eval_envs, self.agent, self.cfg.eval_episodes, self.rng)
        self.last_eval_episode = self.episodes
        self.last_eval = {**result, "env_steps": self.env_steps}
        metrics: dict[str, Any] = {"eval/success_mean": result["success_mean"]}
        for g, s in enumerate(result["success_per_goal"]):
            metrics[f"eval/success/goal_{g}"] = s
        metrics["time/elapsed"] = self.wall_time()
        self.logger.log(self.env_steps, metrics)
        return result

    def wall_time(self) -> float:
        return self.elapsed + (time.time() - self._start)

    # ------------------------------------------------------------------------- loop
    def _on_signal(self, signum: int, _frame: Any) -> None:
        self._stop_signal = signum

    def train(self) -> dict[str, Any]:
        """Train until `cfg.steps` env steps; returns the final evaluation."""
        cfg = self.cfg
        old_handlers = {
            s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)
        }
        progress = Progress(cfg.steps, enabled=cfg.progress)
        progress.update(self.env_steps, self.last_eval)
        window: dict[str, list[float]] = {}
        fps_t, fps_steps, fps_updates = time.time(), self.env_steps, self.updates
        try:
            while self.env_steps < cfg.steps and self._stop_signal is None:
                self.collect(random_actions=self.env_steps < cfg.prefill)
                while self.updates < self.updates_due() and self._stop_signal is None:
                    for k, v in self.update().items():
                        window.setdefault(k, []).append(v)
                if self.updates == 0:
                    progress.update(self.env_steps, self.last_eval)
                    continue
                if self.episodes - self.last_log_episode >= cfg.log_every:
                    now = time.time()
                    metrics: dict[str, Any] = {
                        f"train/{k}": float(np.mean(v)) for k, v in window.items()
                    }
                    metrics["fps/env"] = (self.env_steps - fps_steps) / max(now - fps_t, 1e-9)
                    metrics["fps/update"] = (self.updates - fps_updates) / max(now - fps_t, 1e-9)
                    metrics["replay/episodes"] = self.episodes
                    metrics["replay/bytes_per_step"] = self.replay.bytes_per_step()
                    metrics["train/updates"] = self.updates
                    metrics["time/elapsed"] = self.wall_time()
                    self.logger.log(self.env_steps, metrics)
                    window.clear()
                    fps_t, fps_steps, fps_updates = now, self.env_steps, self.updates
                    self.last_log_episode = self.episodes
                if self.episodes - self.last_eval_episode >= cfg.eval_every:
                    self.run_eval()
                if self.episodes - self.last_ckpt_episode >= cfg.checkpoint_every:
                    self.save()
                progress.update(self.env_steps, self.last_eval)
            if self._stop_signal is None and (
                self.last_eval is None or self.last_eval["env_steps"] != self.env_steps
            ):
                self.run_eval()
            self.save()
        finally:
            progress.close()
            self.logger.close()
            for s, h in old_handlers.items():
                signal.signal(s, h)
        if self._stop_signal is not None:
            name = signal.Signals(self._stop_signal).name
            print(
                f"stopped by {name} at {self.env_steps} env steps; checkpoint saved. "
                f"Resume with the same command (logdir {self.logdir})."
            )
        return self.last_eval or {}
