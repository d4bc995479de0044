"""The conv encoder and decoder, the image world model and the pixel presets."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from peg.agent import Agent, obs_spec
from peg.config import CNN_FIELDS, base_config, validate
from peg.envs.registry import make_env
from peg.errors import ConfigError
from peg.models.nets import ConvDecoder, ConvEncoder
from peg.models.world_model import ImageCodec, ObsSpec, WorldModel
from peg.replay import Replay
from peg.run.driver import rollout
from peg.run.schedules import EpisodePlan
from peg.run.trainer import to_batch

SHAPE = (64, 64, 3)


@pytest.fixture(scope="module")
def pixel_env():
    return make_env("pointmaze-pixel")


@pytest.fixture(scope="module")
def pixel_cfg():
    cfg = base_config("pointmaze-pixel", ("debug",))
    cfg.progress = False
    return cfg


@pytest.fixture
def pixel_agent(pixel_cfg, pixel_env):
    torch.manual_seed(0)
    return Agent(obs_spec(pixel_env), pixel_cfg, torch.device("cpu"), "fp32")


@pytest.fixture(scope="module")
def pixel_replay(pixel_env):
    """Two random-action pixel episodes as the driver records them."""
    replay = Replay(10**6)
    for ep in rollout(
        [pixel_env, make_env("pointmaze-pixel")],
        None,
        [EpisodePlan(achiever_first=True, hand_over=True)] * 2,
        lambda i, lat, s: np.zeros(2, np.float32),
        seeds=[0, 1],
        rng=np.random.default_rng(0),
    ):
        replay.add(ep)
    return replay


@pytest.fixture
def pixel_batch(pixel_cfg, pixel_replay):
    sample = pixel_replay.sample(pixel_cfg.batch, pixel_cfg.seq_len, rng=np.random.default_rng(0))
    return to_batch(sample, "image", torch.device("cpu"))


@pytest.mark.parametrize("depth", [4, 8])
def test_encoder_maps_64x64_to_2x2x8d(depth):
    enc = ConvEncoder(SHAPE, depth)
    x = torch.rand(2, 3, *SHAPE)
    assert enc.net(x.reshape(-1, *SHAPE).permute(0, 3, 1, 2)).shape == (6, 8 * depth, 2, 2)
    assert enc.out_dim == 32 * depth
    assert enc(x).shape == (2, 3, 32 * depth)
    convs = [m for m in enc.net if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [depth, 2 * depth, 4 * depth, 8 * depth]
    assert all(c.kernel_size == (4, 4) and c.stride == (2, 2) for c in convs)


@pytest.mark.parametrize("depth", [4, 8])
def test_decoder_maps_features_to_64x64x3(depth):
    dec = ConvDecoder(20, SHAPE, depth)
    assert dec(torch.randn(2, 3, 20)).shape == (2, 3, *SHAPE)
    assert dec.linear.out_features == 32 * depth
    deconvs = [m for m in dec.net if isinstance(m, torch.nn.ConvTranspose2d)]
    assert [c.kernel_size[0] for c in deconvs] == [5, 5, 6, 6]
    assert [c.out_channels for c in deconvs] == [4 * depth, 2 * depth, depth, 3]


def test_shapes_the_networks_cannot_produce_are_refused():
    with pytest.raises(ValueError, match="not"):
        ConvDecoder(20, (32, 32, 3), 4)
    with pytest.raises(ValueError, match="too small"):
        ConvEncoder((16, 16, 3), 4)


def test_image_spec_has_no_bounds_and_state_spec_needs_them(pixel_env):
    spec = obs_spec(pixel_env)
    assert (spec.kind, spec.shape, spec.low, spec.high) == ("image", SHAPE, None, None)
    with pytest.raises(ValueError, match="low and high"):
        ObsSpec("state", (2,), None, None, 2)
    with pytest.raises(ValueError, match="kind"):
        ObsSpec("depth", (2,), None, None, 2)


def test_uint8_round_trip_and_normalisation():
    values = torch.arange(256, dtype=torch.uint8)
    norm = ImageCodec()(values)
    assert norm.dtype == torch.float32
    assert norm[0] == -0.5 and norm[-1] == 0.5
    assert torch.equal(ImageCodec.to_uint8(norm), values)


def test_images_stay_uint8_in_replay_and_batch(pixel_replay, pixel_batch, pixel_agent):
    ep = next(pixel_replay.episodes())
    assert ep["image"].dtype == np.uint8 and ep["image"].shape == (51, *SHAPE)
    assert pixel_batch["obs"].dtype == torch.uint8
    before = pixel_batch["obs"].clone()
    loss, _, _ = pixel_agent.wm.loss(pixel_batch)
    assert torch.equal(pixel_batch["obs"], before)  # normalised inside the model only
    assert torch.isfinite(loss) and loss.dtype == torch.float32
    # The reconstruction term is the unit-variance Normal over normalised images.
    wm = pixel_agent.wm
    assert wm.target(pixel_batch["obs"]).abs().max() <= 0.5
    pred = wm.predict_obs(torch.zeros(1, wm.feat_size))
    assert pred.dtype == torch.uint8 and pred.shape == (1, *SHAPE)


def test_world_model_chooses_conv_networks_by_kind(pixel_cfg, pixel_env, maze):
    wm = WorldModel(obs_spec(pixel_env), pixel_cfg.model)
    assert isinstance(wm.encoder, ConvEncoder) and isinstance(wm.decoder, ConvDecoder)
    assert wm.embed_dim == 32 * pixel_cfg.model.cnn_depth == 128
    state = WorldModel(obs_spec(maze), pixel_cfg.model)
    assert isinstance(state.encoder, torch.nn.Sequential)
    assert isinstance(state.encoder[0], torch.nn.Linear)


def test_bf16_autocast_conv_update_keeps_losses_float32(pixel_cfg, pixel_env, pixel_batch):
    torch.manual_seed(0)
    agent = Agent(obs_spec(pixel_env), pixel_cfg, torch.device("cpu"), "bf16")
    with agent.autocast():
        loss, _, _ = agent.wm.loss(pixel_batch)
        assert agent.wm.encode(pixel_batch["obs"]).dtype == torch.bfloat16
    assert loss.dtype == torch.float32 and torch.isfinite(loss)
    out = agent.train_step(pixel_batch)
    assert all(np.isfinite(v) for v in out.values())
    assert out["wm/skipped"] == 0.0


def _grads(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.grad for p in module.parameters() if p.grad is not None and p.grad.abs().sum() > 0]


def test_conv_world_model_loss_does_not_reach_policies(pixel_agent, pixel_batch):
    loss, _, _ = pixel_agent.wm.loss(pixel_batch)
    loss.backward()
    wm = pixel_agent.wm
    assert _grads(wm.encoder) and _grads(wm.decoder) and _grads(wm.rssm)
    for module in (pixel_agent.achiever, pixel_agent.explorer):
        assert not _grads(module)


def test_goal_embedding_comes_from_the_encoder(pixel_agent, pixel_env):
    goals = pixel_env.eval_goals()[:3]
    images = np.stack([pixel_env.goal_observation(g) for g in goals])
    embed = pixel_agent.encode_goal(images)
    assert embed.shape == (3, pixel_agent.wm.embed_dim)
    torch.testing.assert_close(embed, pixel_agent.wm.encode(torch.as_tensor(images)).detach())


def test_pixel_presets_and_state_runs_untouched():
    for preset, depth in (("debug", 4), ("cpu", 16), ("paper", 32)):
        assert base_config("pointmaze-pixel", (preset,)).model.cnn_depth == depth
        state = base_config("pointmaze", (preset,))
        assert state.model.cnn_depth == 32  # cnn fields of budget presets skip state envs
        # Apart from conv sizes and the pixel env's own preset, pixel and state configs agree.
        pixel = base_config("pointmaze-pixel", (preset,))
        pixel.env, pixel.logdir, pixel.model.cnn_depth = state.env, state.logdir, 32
        for name in ("replay_search", "replay_capacity"):
            setattr(pixel, name, getattr(state, name))
        assert dataclasses.asdict(pixel) == dataclasses.asdict(state)
    assert CNN_FIELDS == ("model.cnn_depth",)
    pixel = base_config("pointmaze-pixel", ())
    assert (pixel.replay_search.candidates, pixel.replay_search.top_k) == (10_000, 100)
    pixel.model.cnn_depth = 0
    with pytest.raises(ConfigError, match=r"model\.cnn_depth must be a positive integer"):
        validate(pixel)
