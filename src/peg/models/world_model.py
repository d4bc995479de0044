"""The world model: encoder, RSSM, decoder and the embed head used to compare states with goals."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from peg.config import ModelConfig
from peg.models.nets import mlp
from peg.models.rssm import RSSM, State, kl_normal


@dataclass(frozen=True)
class ObsSpec:
    """What the world model sees: a state vector with bounds (images come with the pixel issue)."""

    kind: str  # "state"
    shape: tuple[int, ...]
    low: np.ndarray
    high: np.ndarray
    action_dim: int


class StateCodec(nn.Module):
    """Normalises state vectors to [-1, 1] using the observation bounds (encoder input)."""

    def __init__(self, spec: ObsSpec) -> None:
        super().__init__()
        low = torch.as_tensor(spec.low, dtype=torch.float32)
        high = torch.as_tensor(spec.high, dtype=torch.float32)
        self.register_buffer("center", (high + low) / 2)
        self.register_buffer("half_range", ((high - low) / 2).clamp_min(1e-6))

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return (x.float() - self.center) / self.half_range


class WorldModel(nn.Module):
    """RSSM world model without reward or discount heads (the task is reward-free)."""

    def __init__(self, spec: ObsSpec, cfg: ModelConfig) -> None:
        super().__init__()
        if spec.kind != "state":
            raise NotImplementedError(f"observation kind {spec.kind!r} has no encoder yet")
        self.spec, self.cfg = spec, cfg
        obs_dim = int(np.prod(spec.shape))
        self.normalise = StateCodec(spec)
        self.encoder = mlp(obs_dim, cfg.units, cfg.units, cfg.layers - 1, out_act=True)
        self.embed_dim = cfg.units
        self.rssm = RSSM(spec.action_dim, self.embed_dim, cfg.deter, cfg.stoch, cfg.hidden)
        feat = self.rssm.feat_size
        self.decoder = mlp(feat, obs_dim, cfg.units, cfg.layers)
        self.embed_head = mlp(feat, self.embed_dim, cfg.units, cfg.layers)

    @property
    def feat_size(self) -> int:
        return self.rssm.feat_size

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        """Embedding of raw observations (any leading shape)."""
        return self.encoder(self.normalise(obs))

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, State, dict]:
        """World-model loss on a (B, T) batch; returns (loss, posterior states, metrics)."""
        obs = batch["obs"]
        embed = self.encode(obs)
        start = self.rssm.initial(obs.shape[0], obs.device)
        post, prior = self.rssm.observe(embed, batch["action"], batch["is_first"], start)
        # The decoder reconstructs raw observations, as the original: normalising the target
        # would shrink the reconstruction loss next to the KL and blur positions.
        target = obs.float()
        recon = self.decoder(post.feat())
        recon_loss = 0.5 * (recon.float() - target).pow(2).sum(-1).mean()
        kl_post = kl_normal(post.mean, post.std, prior.mean.detach(), prior.std.detach()).mean()
        kl_prior = kl_normal(post.mean.detach(), post.std.detach(), prior.mean, prior.std).mean()
        free = self.cfg.free_nats
        b = self.cfg.kl_balance
        kl_loss = b * kl_prior.clamp_min(free) + (1 - b) * kl_post.clamp_min(free)
        # The embed head learns to map (stop-gradient) features to (stop-gradient) embeddings.
        embed_pred = self.embed_head(post.feat().detach())
        embed_loss = (embed_pred.float() - embed.detach().float()).pow(2).sum(-1).mean()
        loss = recon_loss + kl_loss + embed_loss
        metrics = {
            "wm/recon": recon_loss.detach(),
            "wm/kl": kl_prior.detach(),
            "wm/embed_head": embed_loss.detach(),
        }
        return loss, post, {**metrics, "_embed": embed}
