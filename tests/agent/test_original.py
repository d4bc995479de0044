"""Conventions of the original (PEG_FACTS section 9): the ensemble's input, the precision of the
intrinsic reward and of the heads under bf16 autocast, the weight decay of every optimiser, the
GRU, the action sample's clip, the slow critic's schedule, the encoder's input, the training
goals' embeddings and the pretraining updates. (The reward/value alignment: test_alignment.py.)"""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from peg.agent import Agent, obs_spec
from peg.behavior.achiever import Achiever
from peg.behavior.actor_critic import frozen
from peg.behavior.explorer import Disagreement
from peg.config import BehaviorConfig, base_config
from peg.models.nets import EnsembleMLP, LayerNormGRUCell, TruncatedNormal
from peg.optim import adam, load_optimizer_state, optimizer_step
from peg.run.trainer import Trainer


def _record_inputs(monkeypatch) -> list[torch.Tensor]:
    """Every input the ensemble's forward pass receives, recorded."""
    seen: list[torch.Tensor] = []
    forward = EnsembleMLP.forward

    def spy(self, x):
        seen.append(x.detach().clone())
        return forward(self, x)

    monkeypatch.setattr(EnsembleMLP, "forward", spy)
    return seen


def test_the_ensemble_sees_the_action_that_led_into_each_step(agent, batch, monkeypatch):
    """In an update the heads see (feat[t], action[t]), the replay's action into step t."""
    seen = _record_inputs(monkeypatch)
    agent.train_step(batch)
    (x,) = seen
    b, t, a = batch["action"].shape
    assert x.shape == (b * (t - 1), agent.wm.feat_size + a)
    torch.testing.assert_close(x[:, -a:], batch["action"][:, :-1].flatten(0, 1))


@dataclasses.dataclass
class _State:
    """What `Disagreement.update` reads of a posterior: stoch and deter (B, T, ...)."""

    stoch: torch.Tensor
    deter: torch.Tensor

    def feat(self) -> torch.Tensor:
        return torch.cat([self.stoch, self.deter], -1)


def _fit(action: torch.Tensor, stoch: torch.Tensor) -> float:
    """The ensemble's loss after 300 steps on one batch, relative to its first."""
    torch.manual_seed(0)
    cfg = BehaviorConfig(ensemble=2, units=32, layers=1, ensemble_lr=1e-2, weight_decay=0.0)
    disagreement = Disagreement(feat_size=3, action_dim=2, stoch=2, cfg=cfg)
    post = _State(stoch, torch.zeros(*stoch.shape[:2], 1))
    losses = [float(disagreement.update(post, action)["ensemble/loss"]) for _ in range(300)]
    return losses[-1] / losses[0]


def test_the_ensemble_learns_the_next_step_from_the_action_into_this_one():
    """stoch[t+1] = action[t] (the replay's action into t) is learned; given in place of each
    step's action the one taken there (what the heads saw before), it carries nothing of it."""
    torch.manual_seed(0)
    action = torch.rand(64, 7, 2) * 2 - 1
    stoch = torch.cat([torch.zeros(64, 1, 2), action[:, :-2]], 1)  # stoch[t + 1] = action[t]
    assert _fit(action[:, :-1], stoch) < 0.02
    assert _fit(action[:, 1:], stoch) > 0.3


def test_bf16_autocast_keeps_the_disagreement_of_near_identical_heads():
    """Five heads that differ by 0.5 % of their weights: under bf16 autocast the reward is the
    float32 one (bf16 heads had inflated it by 10 %, per-state correlation 0.90)."""
    torch.manual_seed(0)
    cfg = BehaviorConfig(ensemble=5, units=200, layers=3)
    disagreement = Disagreement(feat_size=160, action_dim=2, stoch=32, cfg=cfg)
    with torch.no_grad():
        for w in disagreement.heads.weights:
            w.copy_(w[:1] * (1 + 5e-3 * torch.randn_like(w)))
    x = torch.randn(4096, 162)
    with torch.no_grad(), frozen(disagreement):
        fp32 = disagreement.reward(x)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            bf16 = disagreement.reward(x)
    assert 0.001 < float(fp32.mean()) < 0.02  # near-identical heads
    assert abs(float(bf16.mean() / fp32.mean()) - 1) < 0.01
    assert float(torch.corrcoef(torch.stack([bf16, fp32]))[0, 1]) > 0.99


def test_heads_output_float32_under_bf16_autocast(debug_cfg, maze):
    """The layers whose outputs a loss, a reward or a distribution reads run in float32."""
    agent = Agent(obs_spec(maze), debug_cfg, torch.device("cpu"), "bf16")
    wm, ac = agent.wm, agent.explorer.ac
    feat = torch.randn(3, wm.feat_size)
    with agent.autocast():
        assert wm.encode(torch.zeros(3, 2)).dtype == torch.bfloat16  # not a head: bf16
        outputs = {
            "decoder": wm.decoder(feat),
            "embed head": wm.embed_head(feat),
            "prior": wm.rssm.prior_net(feat[:, : wm.cfg.deter]),
            "actor": ac.actor(feat),
            "critic": ac.critic(feat),
            "D": agent.achiever.distance.net(torch.randn(3, 2 * wm.embed_dim)),
            "ensemble": agent.explorer.disagreement.heads(torch.randn(3, wm.feat_size + 2)),
        }
    assert {k: v.dtype for k, v in outputs.items()} == dict.fromkeys(outputs, torch.float32)


def _every_parameter(agent: Agent) -> dict[str, list[torch.nn.Parameter]]:
    return {
        name: [p for group in opt.param_groups for p in group["params"]]
        for name, opt in agent.optimizers().items()
    }


@pytest.mark.parametrize("weight_decay", [1e-6, 0.1])
def test_every_optimiser_decays_every_parameter_by_the_same_factor_at_any_lr(
    debug_cfg, maze, weight_decay
):
    """A step with zero gradient multiplies every parameter (weights, biases, norms) of every
    optimiser by exactly (1 - weight_decay), whatever its learning rate (the original's
    `var.assign((1 - wd) * var)` before the Adam step)."""
    results = []
    for lr in (3e-4, 1e-2):
        cfg = dataclasses.replace(
            debug_cfg,
            model=dataclasses.replace(debug_cfg.model, lr=lr, weight_decay=weight_decay),
            behavior=dataclasses.replace(
                debug_cfg.behavior,
                actor_lr=lr,
                critic_lr=lr,
                td_lr=lr,
                ensemble_lr=lr,
                weight_decay=weight_decay,
            ),
        )
        torch.manual_seed(0)
        agent = Agent(obs_spec(maze), cfg, torch.device("cpu"), "fp32")
        params = _every_parameter(agent)
        assert len(params) == 7
        before = {name: [p.detach().clone() for p in ps] for name, ps in params.items()}
        for name, opt in agent.optimizers().items():
            zero = sum((p * 0).sum() for p in params[name])
            assert optimizer_step(zero, opt, params[name], 100.0)
        factor = torch.tensor(1 - weight_decay)
        for name, ps in params.items():
            for p, p0 in zip(ps, before[name], strict=True):
                assert torch.equal(p.detach(), p0 * factor), name
        results.append([p.detach() for ps in params.values() for p in ps])
    assert all(torch.equal(a, b) for a, b in zip(*results, strict=True))


def test_a_state_saved_with_the_old_weight_decay_loads_with_the_configs():
    """An optimiser state written by plain Adam keeps its moments and step count but takes the
    config's settings: the decoupled weight decay (and the fused kernel)."""
    torch.manual_seed(0)
    net = torch.nn.Linear(4, 3)
    old = torch.optim.Adam(net.parameters(), 1e-2, eps=1e-5)
    net(torch.randn(5, 4)).pow(2).mean().backward()
    old.step()
    opt = adam(net.parameters(), 1e-2, 1e-5, weight_decay=0.1)
    settings = {k: v for k, v in opt.param_groups[0].items() if k != "params"}
    load_optimizer_state(opt, old.state_dict())
    assert {k: v for k, v in opt.param_groups[0].items() if k != "params"} == settings
    assert settings["weight_decay"] * settings["lr"] == pytest.approx(0.1)
    for p in net.parameters():
        assert torch.equal(opt.state[p]["exp_avg"], old.state[p]["exp_avg"])
        assert float(opt.state[p]["step"]) == 1.0


def test_the_gru_cell_is_dreamerv2s_keras_cell():
    """Dense with a bias, then a LayerNorm with Keras's epsilon 1e-3 (the gate pre-activations
    here have a variance near 1e-3, where the epsilon matters), update bias -1."""
    torch.manual_seed(0)
    cell = LayerNormGRUCell(3, 2)
    with torch.no_grad():
        cell.linear.weight.mul_(0.02)
        cell.linear.bias.copy_(0.02 * torch.randn(6))
    x, h = torch.randn(4, 3), torch.randn(4, 2)
    z = (torch.cat([x, h], -1) @ cell.linear.weight.T + cell.linear.bias).detach()
    mean, var = z.mean(-1, keepdim=True), z.var(-1, unbiased=False, keepdim=True)
    assert 1e-4 < float(var.mean()) < 1e-2
    reset, cand, update = ((z - mean) / torch.sqrt(var + 1e-3)).chunk(3, -1)
    cand = torch.tanh(torch.sigmoid(reset) * cand)
    update = torch.sigmoid(update - 1)
    torch.testing.assert_close(cell(x, h), update * cand + (1 - update) * h)


def test_the_action_sample_is_clipped_with_a_straight_through_gradient(monkeypatch):
    """A sample within 1e-6 of the bound takes the clipped value and keeps its own gradient,
    as DreamerV2's `TruncNormalDist.sample` (`x - stop_gradient(x) + stop_gradient(clipped)`)."""
    loc = torch.tensor([0.99], dtype=torch.float64, requires_grad=True)
    scale = torch.tensor([0.1], dtype=torch.float64, requires_grad=True)
    u = 1 - 3e-6
    monkeypatch.setattr(torch, "rand_like", lambda x: torch.full_like(x, u))
    x = TruncatedNormal(loc, scale).rsample()
    assert float(x.detach()) == 1 - 1e-6
    grads = torch.autograd.grad(x.sum(), [loc, scale])

    def ndtr(v):
        return 0.5 * (1 + torch.erf(v / math.sqrt(2)))

    a, b = (-1 - loc) / scale, (1 - loc) / scale
    raw = loc + scale * math.sqrt(2) * torch.erfinv(2 * (ndtr(a) + u * (ndtr(b) - ndtr(a))) - 1)
    assert 1 - 1e-6 < float(raw.detach()) < 1  # the unclipped sample, 4e-7 from the bound
    want = torch.autograd.grad(raw.sum(), [loc, scale])
    assert all(float(w.abs()) > 1e-6 for w in want)
    for got, w in zip(grads, want, strict=True):
        torch.testing.assert_close(got, w, rtol=1e-6, atol=0)


def test_the_slow_critic_is_a_copy_after_updates_1_then_every_n(agent, batch):
    """The original's target network: its own initialisation, then a copy of the critic after
    update 1, 1 + n, 1 + 2n, ... (`_updates % n == 0` before the count goes up)."""
    agent.cfg.behavior.slow_target_every = 3
    acs = (agent.achiever.ac, agent.explorer.ac)

    def is_copy(ac) -> bool:
        pairs = zip(ac.slow_critic.parameters(), ac.critic.parameters(), strict=True)
        return all(torch.equal(s, c) for s, c in pairs)

    assert not any(is_copy(ac) for ac in acs)
    copied = []
    for update in range(1, 6):
        agent.train_step(batch)
        states = {is_copy(ac) for ac in acs}
        assert len(states) == 1
        if states.pop():
            copied.append(update)
    assert copied == [1, 4]


def test_the_encoder_reads_the_raw_state(agent, maze, debug_cfg):
    """The original feeds Point Maze's (x, y) in [-0.5, 9.5] to its encoder as it is; the
    scaled input stays available (`model.normalise_state`)."""
    for preset in ((), ("paper",), ("cpu",)):
        assert base_config("pointmaze", preset).model.normalise_state is False
    obs = torch.tensor([[-0.5, 9.5], [3.0, 4.0]])
    torch.testing.assert_close(agent.wm.encode(obs), agent.wm.encoder(obs))
    debug_cfg.model.normalise_state = True
    scaled = Agent(obs_spec(maze), debug_cfg, torch.device("cpu"), "fp32")
    torch.testing.assert_close(scaled.wm.encode(obs), scaled.wm.encoder((obs - 4.5) / 5))
    # The decoder reconstructs the raw state either way.
    assert torch.equal(scaled.wm.target(obs), obs) and torch.equal(agent.wm.target(obs), obs)


def test_training_goals_are_embedded_by_the_encoder_after_its_step(agent, batch, monkeypatch):
    """The original encodes the training goals inside the achiever's update, after the world
    model's step: every goal is the new encoder's embedding of one state of the batch."""
    seen = {}
    train_step = Achiever.train_step

    def spy(self, wm, start, goal_embed, sequence):
        seen["goals"] = goal_embed.clone()
        return train_step(self, wm, start, goal_embed, sequence)

    monkeypatch.setattr(Achiever, "train_step", spy)
    obs = batch["obs"].flatten(0, 1)
    before = agent.encode_goal(obs)
    agent.train_step(batch)
    after = agent.encode_goal(obs)
    assert not torch.allclose(before, after)  # the step moved the encoder
    # Exactly the new embeddings, each state once (debug: every state is an imagination start).
    match = torch.cdist(seen["goals"], after).argmin(1)
    assert sorted(match.tolist()) == list(range(len(obs)))
    torch.testing.assert_close(seen["goals"], after[match], rtol=0, atol=1e-6)


def test_pretraining_trains_on_uniform_batches_only(debug_cfg, tmp_path):
    """The original's 1 + 100 pretraining updates each take one uniform batch; the recent
    batch joins the updates after them."""
    for preset in ((), ("paper",), ("cpu",)):
        assert base_config("pointmaze", preset).pretrain == 101
    cfg = debug_cfg
    cfg.logdir, cfg.steps, cfg.recent_batch = str(tmp_path / "run"), 300, True
    trainer = Trainer(cfg)
    calls = []
    train_batch = trainer.train_batch

    def spy(recent: bool) -> dict[str, float]:
        calls.append((trainer.updates, recent))
        return train_batch(recent)

    trainer.train_batch = spy
    trainer.train()
    assert trainer.updates == cfg.pretrain + (cfg.steps - cfg.prefill) // cfg.train_every
    pretraining = [(u, False) for u in range(cfg.pretrain)]
    later = [(u, r) for u in range(cfg.pretrain, trainer.updates) for r in (False, True)]
    assert calls == pretraining + later
