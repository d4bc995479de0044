"""The original's reward/value alignment (DreamerV2's actor-critic, as PEG's achiever and
explorer use it): each imagined state's own reward, targets of states 0..H-1, the critic on
states 0..H-1, the actor on the targets of states 1..H-1 with the entropies of states 0..H-2."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from peg.behavior.actor_critic import ActorCritic, frozen
from peg.config import BehaviorConfig
from peg.goals.fitness import peg_fitness
from peg.models.rssm import RSSM, State

GAMMA, LAM, ETA = 0.9, 0.5, 0.1
# A rollout of H = 3 steps: states 0..3. The slow critic's value of state t is its stoch, the
# reward of state t its deter (the reward of state 3 must never be read).
VALUES = [5.0, 1.0, 2.0, 3.0]
REWARDS = [10.0, 20.0, 30.0, 40.0]
ENTROPY = [0.5, 0.7, 0.9]  # the actor's entropy at states 0..2
# The targets by hand: R_t = r_t + g * ((1 - lam) * v_{t+1} + lam * R_{t+1}), R_3 = v_3.
R2 = 30.0 + 0.9 * 3.0  # 32.7
R1 = 20.0 + 0.9 * (0.5 * 2.0 + 0.5 * R2)  # 35.615
R0 = 10.0 + 0.9 * (0.5 * 1.0 + 0.5 * R1)  # 26.47675


def _value_net() -> nn.Linear:
    """A critic whose value of a (stoch, deter) feature is its stoch."""
    net = nn.Linear(2, 1)
    with torch.no_grad():
        net.weight.copy_(torch.tensor([[1.0, 0.0]]))
        net.bias.zero_()
    return net


def _hand_made():
    cfg = BehaviorConfig(units=4, layers=1, discount=GAMMA, lam=LAM, actor_entropy=ETA)
    ac = ActorCritic(feat_size=2, cond_size=0, action_dim=1, cfg=cfg)
    ac.critic, ac.slow_critic = _value_net(), _value_net().requires_grad_(False)
    stoch = torch.tensor(VALUES).view(4, 1, 1).requires_grad_()
    deter = torch.tensor(REWARDS).view(4, 1, 1).requires_grad_()
    entropy = torch.tensor(ENTROPY).view(3, 1).requires_grad_()
    states = State(stoch, deter)
    imagined = ac.actor_objective(states, entropy, lambda: deter[:-1, :, 0], None)
    return ac, imagined, stoch, deter, entropy


def test_targets_critic_and_actor_terms_on_a_hand_computed_rollout():
    ac, imagined, stoch, deter, entropy = _hand_made()
    torch.testing.assert_close(imagined.returns[:, 0], torch.tensor([R0, R1, R2]))
    torch.testing.assert_close(imagined.weights[:, 0], torch.tensor([1.0, GAMMA, GAMMA**2]))
    # Actor: the targets of states 1..2 with the entropies of states 0..1, weighted by the
    # discount of reaching states 0..1.
    want = -((R1 + ETA * 0.5) + GAMMA * (R2 + ETA * 0.7)) / 2
    torch.testing.assert_close(imagined.actor_loss, torch.tensor(want))
    imagined.actor_loss.backward(retain_graph=True)
    # d loss / d r_t: r_0 is R_0's only (not the actor's); r_3 is never read.
    torch.testing.assert_close(
        deter.grad.flatten(), torch.tensor([0.0, -0.5, -(GAMMA * LAM + GAMMA) / 2, 0.0])
    )
    # d loss / d v_t: v_0 and v_1 are not read (R_0 is not the actor's), v_3 bootstraps.
    dv2 = -GAMMA * (1 - LAM) / 2
    dv3 = -(GAMMA * LAM * GAMMA + GAMMA * GAMMA) / 2
    torch.testing.assert_close(stoch.grad.flatten(), torch.tensor([0.0, 0.0, dv2, dv3]))
    # The entropy of state 2 (whose action only the value of state 3 sees) is not rewarded.
    torch.testing.assert_close(
        entropy.grad.flatten(), torch.tensor([-ETA / 2, -GAMMA * ETA / 2, 0])
    )
    # Critic: v(s_t) of states 0..2 (values 5, 1, 2) toward R_0..R_2, weighted by 1, g, g^2.
    metrics = ac.update(imagined, None)
    critic = 0.5 * ((5 - R0) ** 2 + GAMMA * (1 - R1) ** 2 + GAMMA**2 * (2 - R2) ** 2) / 3
    torch.testing.assert_close(metrics["critic_loss"], torch.tensor(critic))
    torch.testing.assert_close(metrics["reward"], torch.tensor(20.0))  # states 0..2


def _rollout(agent, behaviour: str, horizon: int = 4):
    torch.manual_seed(0)
    start = agent.wm.rssm.initial(6, agent.device)
    start.stoch.normal_()
    goal = torch.randn(6, agent.wm.embed_dim) if behaviour == "achiever" else None
    ac = getattr(agent, behaviour).ac
    with torch.no_grad():
        states, actions, _ = ac.imagine(agent.wm.rssm, start, goal, horizon)
    return states, actions, goal


def test_the_achievers_reward_is_each_states_own(agent):
    """rewards[t] = -D(embed_head(feat[t]), goal) for states 0..H-1 (the original's
    `_gc_reward` on every state of the sequence, its last one bootstrapped over)."""
    states, _, goal = _rollout(agent, "achiever")
    feat = states.feat()
    with torch.no_grad():
        rewards = agent.achiever.reward(agent.wm, feat, goal)
        want = [-agent.achiever.distance(agent.wm.embed_head(feat[t]), goal) for t in range(4)]
    torch.testing.assert_close(rewards, torch.stack(want))


def test_the_explorers_reward_is_each_states_own_with_the_action_that_led_there(agent):
    """rewards[t] = the disagreement at (feat[t], the action into t), a zero action into the
    start (the original's `_intr_reward` on `seq`, whose action[0] is zeros)."""
    states, actions, _ = _rollout(agent, "explorer")
    feat = states.feat()
    into = [torch.zeros_like(actions[0])] + [actions[t - 1] for t in range(1, 4)]
    with torch.no_grad():
        rewards = agent.explorer.reward(states, actions)
        want = [agent.explorer.disagreement.reward(feat[t], into[t]) for t in range(4)]
    assert rewards.shape == (4, 6)
    torch.testing.assert_close(rewards, torch.stack(want))


@pytest.mark.parametrize("behaviour", ["achiever", "explorer"])
def test_the_actor_gradient_reaches_every_action_through_the_dynamics(
    agent, batch, behaviour, monkeypatch
):
    """Every imagined action gets a gradient through the dynamics; the last one, a_{H-1}, only
    through the value of the state it leads to, s_H (no reward of s_H is read)."""
    actions: list[torch.Tensor] = []
    img_step = RSSM.img_step

    def recording(self, prev, action, sample=True):
        action.retain_grad()
        actions.append(action)
        return img_step(self, prev, action, sample)

    _, post, _ = agent.wm.loss(batch)
    start = post.detach().map(lambda x: x.reshape(-1, x.shape[-1]))
    goal = agent.encode_goal(batch["obs"].flatten(0, 1))
    owner = getattr(agent, behaviour)
    frozen_parts = (agent.wm, owner.distance if behaviour == "achiever" else owner.disagreement)
    out = owner.ac.slow_critic[-1]
    for values in ("learned", "zero"):
        if values == "zero":
            with torch.no_grad():
                out.weight.zero_()
                out.bias.zero_()
        actions.clear()
        monkeypatch.setattr(RSSM, "img_step", recording)
        with frozen(*frozen_parts):
            args = (agent.wm, start, goal) if behaviour == "achiever" else (agent.wm, start)
            imagined = owner.objective(*args)
        monkeypatch.undo()
        imagined.actor_loss.backward()
        assert len(actions) == agent.cfg.behavior.horizon
        norms = [float(a.grad.abs().sum()) for a in actions]
        assert all(n > 0 for n in norms[:-1]), norms
        if values == "learned":
            assert norms[-1] > 0
        else:
            assert norms[-1] == 0.0
        assert owner.ac.actor[0].weight.grad.abs().sum() > 0
        owner.ac.actor.zero_grad()


def test_peg_fitness_sums_the_explorers_returns_of_states_0_to_h_minus_1(agent, monkeypatch):
    """The original's `planner_intr_reward` summed over time: R_0 + ... + R_{H-1}, each state's
    own reward, bootstrapped with the slow critic's value of the last state."""
    explorer = agent.explorer
    start = agent.wm.rssm.initial(1, agent.device)
    start.stoch.normal_()
    goals = torch.randn(5, agent.wm.embed_dim)
    # The real fitness: its rewards are the disagreements at (feat[t], the action into t).
    torch.manual_seed(1)
    fitness = peg_fitness(agent, start, goals, horizon=3)
    torch.manual_seed(1)
    with torch.no_grad():
        states, actions = agent.wm.rssm.imagine(
            start.map(lambda x: x.expand(5, -1)),
            lambda feat: agent.achiever.ac.act(feat, goals, sample=True),
            3,
        )
        feat = states.feat()
        into = [torch.zeros_like(actions[0]), actions[0], actions[1]]
        r = [explorer.disagreement.reward(feat[t], into[t]) for t in range(3)]
        v = explorer.ac.value(feat, None, slow=True)
        g, lam = agent.cfg.behavior.discount, agent.cfg.behavior.lam
        r2 = r[2] + g * v[3]
        r1 = r[1] + g * ((1 - lam) * v[2] + lam * r2)
        r0 = r[0] + g * ((1 - lam) * v[1] + lam * r1)
    torch.testing.assert_close(fitness, r0 + r1 + r2)

    # Known rewards and values: the hand-computed targets above.
    seen = {}

    def reward(states, actions):
        seen["states"], seen["actions"] = states.stoch.shape[0], actions.shape[0]
        return torch.tensor(REWARDS[:3]).view(3, 1).expand(3, 5)

    monkeypatch.setattr(explorer, "reward", reward)
    monkeypatch.setattr(
        explorer.ac, "value", lambda feat, cond, slow: torch.tensor(VALUES).view(4, 1).expand(4, 5)
    )
    monkeypatch.setattr(explorer.ac.cfg, "discount", GAMMA)
    monkeypatch.setattr(explorer.ac.cfg, "lam", LAM)
    fitness = peg_fitness(agent, start, goals, horizon=3)
    assert seen == {"states": 4, "actions": 3}
    torch.testing.assert_close(fitness, torch.full((5,), R0 + R1 + R2))
    last = peg_fitness(agent, start, goals, horizon=3, last_returns=2)
    torch.testing.assert_close(last, torch.full((5,), R1 + R2))
