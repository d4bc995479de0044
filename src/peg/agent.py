"""The PEG agent: world model, achiever and explorer, their updates and their policies."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from peg.behavior.achiever import Achiever
from peg.behavior.explorer import Explorer
from peg.config import Config
from peg.device import autocast, compile_objectives
from peg.envs.base import GoalEnv
from peg.models.rssm import State
from peg.models.world_model import ObsSpec, WorldModel
from peg.optim import adam, load_optimizer_state, optimizer_step


def obs_spec(env: GoalEnv) -> ObsSpec:
    """What the world model sees of an environment's observations and actions."""
    space = env.observation_space[env.obs_key]
    image = env.obs_key == "image"  # pixel bounds are always 0..255: none are passed on
    return ObsSpec(
        kind=env.obs_key,
        shape=tuple(space.shape),
        low=None if image else np.asarray(space.low, np.float32),
        high=None if image else np.asarray(space.high, np.float32),
        action_dim=int(env.action_space.shape[0]),
    )


@dataclass
class PolicyState:
    """What a policy carries between environment steps: the latent and the last action."""

    latent: State
    action: torch.Tensor


class Agent(nn.Module):
    """Everything that learns. `train(batch)` is one update; `observe` and `act` drive envs."""

    def __init__(self, spec: ObsSpec, cfg: Config, device: torch.device, precision: str):
        super().__init__()
        self.spec, self.cfg, self.device, self.precision = spec, cfg, device, precision
        self.wm = WorldModel(spec, cfg.model)
        self.achiever = Achiever(self.wm, spec.action_dim, cfg.behavior)
        self.explorer = Explorer(self.wm, spec.action_dim, cfg.behavior)
        self.to(device)
        if cfg.compile:
            compile_objectives(self.achiever, self.explorer)
        m = cfg.model
        self.wm_opt = adam(self.wm.parameters(), m.lr, eps=m.eps, weight_decay=m.weight_decay)

    def autocast(self):
        return autocast(self.device, self.precision)

    # ----------------------------------------------------------------------------- training
    def train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One update: world model, achiever + temporal distance, ensemble, explorer."""
        post, metrics = self.world_model_step(batch)
        start, goals, sequence = self.achiever_inputs(
            post, batch["obs"], self.cfg.behavior.imagine_starts
        )
        with self.autocast():
            metrics.update(self.achiever.train_step(self.wm, start, goals, sequence))
            metrics.update(self.explorer.disagreement.update(post, batch["action"]))
            metrics.update(self.explorer.train_step(self.wm, start))
        return _as_floats(metrics)

    def world_model_step(
        self, batch: dict[str, torch.Tensor]
    ) -> tuple[State, dict[str, torch.Tensor]]:
        """One world-model update on `batch`: the batch's posterior (detached) and the losses."""
        with self.autocast():
            wm_loss, post, wm_metrics = self.wm.loss(batch)
        wm_ok = optimizer_step(wm_loss, self.wm_opt, self.wm.parameters(), self.cfg.model.grad_clip)
        metrics = {**wm_metrics, "wm/loss": wm_loss.detach(), "wm/skipped": (~wm_ok).float()}
        return post.detach(), metrics

    def achiever_inputs(
        self, post: State, obs: torch.Tensor, starts: int
    ) -> tuple[State, torch.Tensor, torch.Tensor]:
        """The achiever's update inputs from a batch's posterior `post` and observations `obs`
        (B, T, ...): imagination starts (N,), their training goals' embeddings (N, E) and the
        replay sequence of each start (N,), with N = `starts` random states (0: every state)."""
        start = post.map(lambda x: x.reshape(-1, x.shape[-1]))
        b, t = obs.shape[:2]
        count = b * t
        # Which replay sequence each start comes from (D's negatives pair different ones). It is
        # made on the host, where D draws its pairs, so that nothing here waits on the device.
        sequence = torch.arange(b).repeat_interleave(t)
        # Training goals: other states of the same batch, shuffled, embedded by the encoder as
        # the world-model step left it (the original encodes them inside the achiever's update).
        goal_obs = obs.flatten(0, 1)[torch.randperm(count, device=self.device)]
        if 0 < starts < count:
            keep = torch.randperm(count)[:starts]
            sequence = sequence[keep]
            keep = keep.to(self.device)
            start, goal_obs = start.map(lambda x: x[keep]), goal_obs[keep]
        return start, self.encode_goal(goal_obs), sequence

    # ----------------------------------------------------------------------------- acting
    def initial(self, batch: int) -> PolicyState:
        return PolicyState(
            self.wm.rssm.initial(batch, self.device),
            torch.zeros(batch, self.spec.action_dim, device=self.device),
        )

    def to_tensor(self, obs) -> torch.Tensor:
        return torch.as_tensor(obs, device=self.device)

    @torch.no_grad()
    def encode_goal(self, goal_obs) -> torch.Tensor:
        """Encoder embedding (float32) of observations (N, ...): goals (in training too), or
        the observation just reached for `goal_distance` and `observe`."""
        with self.autocast():
            return self.wm.encode(self.to_tensor(goal_obs)).float()

    @torch.no_grad()
    def observe(
        self, state: PolicyState, obs, is_first, embed: torch.Tensor | None = None
    ) -> State:
        """Posterior latent after seeing `obs` (N, ...); `is_first` (N,) resets the latent.
        `embed`: `encode_goal(obs)` where the caller has it already (the same values)."""
        keep = (~self.to_tensor(is_first).bool()).float().unsqueeze(-1)
        prev = state.latent.map(lambda x: x * keep)
        with self.autocast():
            if embed is None:
                embed = self.wm.encode(self.to_tensor(obs))
            post, _ = self.wm.rssm.obs_step(prev, state.action * keep, embed)
        return post

    @torch.no_grad()
    def act(
        self,
        latent: State,
        goal_embed: torch.Tensor | None,
        achiever: torch.Tensor | np.ndarray,
        sample: bool,
    ) -> torch.Tensor:
        """Actions (N, A): the achiever's where the host mask `achiever` (N,) is true, else the
        explorer's. The rows are split on the host: a device mask would make the device wait."""
        feat = latent.feat()
        achiever = torch.as_tensor(achiever, dtype=torch.bool)
        with self.autocast():
            out = torch.empty(feat.shape[0], self.spec.action_dim, device=self.device)
            for rows, ac, cond in (
                (achiever, self.achiever.ac, goal_embed),
                (~achiever, self.explorer.ac, None),
            ):
                if rows.any():
                    idx = rows.nonzero().squeeze(1).to(self.device)
                    out[idx] = ac.act(feat[idx], None if cond is None else cond[idx], sample)
        return out

    @torch.no_grad()
    def goal_distance(self, embed: torch.Tensor, goal_embed: torch.Tensor) -> torch.Tensor:
        """D's estimate, in environment steps, from observations to their goals, both given as
        encoder embeddings (`encode_goal`): the original's hand-over test."""
        with self.autocast():
            return self.achiever.distance.steps(embed, goal_embed)

    # ----------------------------------------------------------------------------- state
    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {
            "wm": self.wm_opt,
            "achiever_actor": self.achiever.ac.actor_opt,
            "achiever_critic": self.achiever.ac.critic_opt,
            "distance": self.achiever.distance.opt,
            "explorer_actor": self.explorer.ac.actor_opt,
            "explorer_critic": self.explorer.ac.critic_opt,
            "ensemble": self.explorer.disagreement.opt,
        }

    def full_state(self) -> dict:
        return {
            "modules": self.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in self.optimizers().items()},
        }

    def load_full_state(self, state: dict) -> None:
        self.load_state_dict(state["modules"])
        for k, opt in self.optimizers().items():
            load_optimizer_state(opt, state["optimizers"][k])


def _as_floats(metrics: dict[str, torch.Tensor | float]) -> dict[str, float]:
    """Scalar metrics as Python floats, in order; the tensors reach the host in one copy (one
    wait on the device instead of one per metric)."""
    tensors = {k: v for k, v in metrics.items() if isinstance(v, torch.Tensor)}
    # float64 holds every float dtype exactly: the same values as float(v) one by one.
    host = torch.stack([v.double() for v in tensors.values()]).tolist() if tensors else []
    values = dict(zip(tensors, host, strict=True))
    return {k: values[k] if k in values else float(v) for k, v in metrics.items()}
