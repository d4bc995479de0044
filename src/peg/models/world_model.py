"""The world model: encoder, RSSM, decoder and the embed head used to compare states with goals."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from peg.config import ModelConfig
from peg.models.nets import ConvDecoder, ConvEncoder, mlp
from peg.models.rssm import RSSM, State, kl_normal

OBS_KINDS = ("state", "image")


@dataclass(frozen=True)
class ObsSpec:
    """What the world model sees.

    ``kind="state"``: a float state vector of ``shape`` with bounds ``low``/``high`` (used to
    normalise the encoder input where ``ModelConfig.normalise_state``). ``kind="image"``: uint8
    images ``(H, W, C)``; bounds mean nothing for images (pixels are always 0..255) and are
    None.
    """

    kind: str  # "state" or "image"
    shape: tuple[int, ...]
    low: np.ndarray | None
    high: np.ndarray | None
    action_dim: int

    def __post_init__(self) -> None:
        if self.kind not in OBS_KINDS:
            raise ValueError(f"observation kind must be one of {OBS_KINDS}, got {self.kind!r}")
        if self.kind == "state" and (self.low is None or self.high is None):
            raise ValueError("a state ObsSpec needs low and high bounds")
        if self.kind == "image" and len(self.shape) != 3:
            raise ValueError(f"an image ObsSpec needs shape (H, W, C), got {self.shape}")


class StateCodec(nn.Module):
    """State vectors as the encoder's float input: raw, or with `scale` normalised to [-1, 1]
    using the observation bounds (`ModelConfig.normalise_state`)."""

    def __init__(self, spec: ObsSpec, scale: bool) -> None:
        super().__init__()
        self.scale = scale
        if scale:
            low = torch.as_tensor(spec.low, dtype=torch.float32)
            high = torch.as_tensor(spec.high, dtype=torch.float32)
            self.register_buffer("center", (high + low) / 2)
            self.register_buffer("half_range", ((high - low) / 2).clamp_min(1e-6))

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        x = x.float()
        return (x - self.center) / self.half_range if self.scale else x


class ImageCodec(nn.Module):
    """uint8 images to floats in [-0.5, 0.5] (x / 255 - 0.5), and back."""

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return x.float() / 255.0 - 0.5

    @staticmethod
    def to_uint8(x: torch.Tensor) -> torch.Tensor:
        return ((x.float() + 0.5) * 255.0).round().clamp(0, 255).to(torch.uint8)


class WorldModel(nn.Module):
    """RSSM world model without reward or discount heads (the task is reward-free).

    ``spec.kind`` picks the encoder and decoder: MLPs for state vectors, the LEXA conv encoder
    and transposed-conv decoder for images (``cfg.cnn_depth``). Everything after the encoder
    (RSSM, embed head, and the achiever, D and explorer built on them) is the same for both.
    Images arrive as uint8 and are normalised here, on the fly.
    """

    def __init__(self, spec: ObsSpec, cfg: ModelConfig) -> None:
        super().__init__()
        self.spec, self.cfg = spec, cfg
        if spec.kind == "image":
            self._build_image(spec, cfg)
            return
        obs_dim = int(np.prod(spec.shape))
        self.normalise = StateCodec(spec, cfg.normalise_state)
        self.encoder = mlp(obs_dim, cfg.units, cfg.units, cfg.layers - 1, out_act=True)
        self.embed_dim = cfg.units
        self.rssm = RSSM(spec.action_dim, self.embed_dim, cfg.deter, cfg.stoch, cfg.hidden)
        feat = self.rssm.feat_size
        self.decoder = mlp(feat, obs_dim, cfg.units, cfg.layers)
        self.embed_head = mlp(feat, self.embed_dim, cfg.units, cfg.layers)

    def _build_image(self, spec: ObsSpec, cfg: ModelConfig) -> None:
        self.normalise = ImageCodec()
        self.encoder = ConvEncoder(spec.shape, cfg.cnn_depth)
        self.embed_dim = self.encoder.out_dim
        self.rssm = RSSM(spec.action_dim, self.embed_dim, cfg.deter, cfg.stoch, cfg.hidden)
        feat = self.rssm.feat_size
        self.decoder = ConvDecoder(feat, spec.shape, cfg.cnn_depth)
        self.embed_head = mlp(feat, self.embed_dim, cfg.units, cfg.layers)

    @property
    def feat_size(self) -> int:
        return self.rssm.feat_size

    @property
    def obs_dims(self) -> int:
        """Trailing dimensions of one observation (1 for vectors, 3 for HxWxC images)."""
        return len(self.spec.shape)

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        """Embedding of raw observations (any leading shape; images as uint8)."""
        return self.encoder(self.normalise(obs))

    def target(self, obs: torch.Tensor) -> torch.Tensor:
        """What the decoder reconstructs: raw state vectors, or images in [-0.5, 0.5]."""
        # Raw states, as the original: normalising the target would shrink the reconstruction
        # loss next to the KL and blur positions.
        return self.normalise(obs) if self.spec.kind == "image" else obs.float()

    @torch.no_grad()
    def predict_obs(self, feat: torch.Tensor) -> torch.Tensor:
        """The decoder's mean as an observation: float state vectors, or uint8 images."""
        mean = self.decoder(feat).float()
        return ImageCodec.to_uint8(mean) if self.spec.kind == "image" else mean

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, State, dict]:
        """World-model loss on a (B, T) batch; returns (loss, posterior states, metrics)."""
        obs = batch["obs"]
        embed = self.encode(obs)
        start = self.rssm.initial(obs.shape[0], obs.device)
        post, prior = self.rssm.observe(embed, batch["action"], batch["is_first"], start)
        # Normal(mean, 1): minus the log-likelihood summed over the observation's dimensions.
        target = self.target(obs)
        recon = self.decoder(post.feat())
        dims = tuple(range(-self.obs_dims, 0))
        recon_loss = 0.5 * (recon.float() - target).pow(2).sum(dims).mean()
        kl_post = kl_normal(post.mean, post.std, prior.mean.detach(), prior.std.detach()).mean()
        kl_prior = kl_normal(post.mean.detach(), post.std.detach(), prior.mean, prior.std).mean()
        free = self.cfg.free_nats
        b = self.cfg.kl_balance
        kl_loss = b * kl_prior.clamp_min(free) + (1 - b) * kl_post.clamp_min(free)
        # The embed head learns to map (stop-gradient) features to (stop-gradient) embeddings,
        # with the same Normal(mean, 1) likelihood as the decoder (the original's `mse` head).
        embed_pred = self.embed_head(post.feat().detach())
        embed_loss = 0.5 * (embed_pred.float() - embed.detach().float()).pow(2).sum(-1).mean()
        loss = recon_loss + kl_loss + embed_loss
        metrics = {
            "wm/recon": recon_loss.detach(),
            "wm/kl": kl_prior.detach(),
            "wm/embed_head": embed_loss.detach(),
        }
        return loss, post, metrics
