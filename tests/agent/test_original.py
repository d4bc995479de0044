"""Conventions of the original (PEG_FACTS section 9): the ensemble's input, the precision of the
intrinsic reward and of the heads under bf16 autocast, and the weight decay of every optimiser."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from peg.agent import Agent, obs_spec
from peg.behavior.actor_critic import frozen
from peg.behavior.explorer import Disagreement
from peg.config import BehaviorConfig
from peg.models.nets import EnsembleMLP
from peg.optim import adam, load_optimizer_state, optimizer_step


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


def test_the_imagined_reward_is_the_disagreement_at_the_state_reached(agent):
    """rewards[t] of transition t -> t+1: the heads at (feat[t+1], action[t]), action[t] the
    action that led into t+1 (the original's reward of step t+1)."""
    torch.manual_seed(0)
    start = agent.wm.rssm.initial(6, agent.device)
    start.stoch.normal_()
    with torch.no_grad():
        states, actions, _ = agent.explorer.ac.imagine(agent.wm.rssm, start, None, 4)
        rewards = agent.explorer.reward(states, actions)
        want = agent.explorer.disagreement.reward(states.feat()[1:], actions)
    assert rewards.shape == (4, 6)
    torch.testing.assert_close(rewards, want)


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
