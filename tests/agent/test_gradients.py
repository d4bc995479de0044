"""Gradients flow where the algorithm says and nowhere else."""

from __future__ import annotations

import pytest
import torch

from peg.agent import Agent, obs_spec
from peg.behavior.actor_critic import frozen


def _grads(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.grad for p in module.parameters() if p.grad is not None and p.grad.abs().sum() > 0]


def test_world_model_loss_does_not_reach_policies(agent, batch):
    loss, _, _ = agent.wm.loss(batch)
    loss.backward()
    assert _grads(agent.wm.rssm) and _grads(agent.wm.encoder) and _grads(agent.wm.decoder)
    for module in (agent.achiever, agent.explorer):
        assert not _grads(module)


def test_embed_head_loss_does_not_shape_rssm_or_encoder(agent, batch):
    _, _, metrics = agent.wm.loss(batch)
    agent.wm.zero_grad()
    metrics["wm/embed_head"].requires_grad_(False)  # the detached metric cannot carry gradient
    embed = agent.wm.encode(batch["obs"])
    start = agent.wm.rssm.initial(batch["obs"].shape[0], torch.device("cpu"))
    post, _ = agent.wm.rssm.observe(embed, batch["action"], batch["is_first"], start)
    pred = agent.wm.embed_head(post.feat().detach())
    (pred - embed.detach()).pow(2).sum().backward()
    assert _grads(agent.wm.embed_head)
    assert not _grads(agent.wm.rssm) and not _grads(agent.wm.encoder)


def test_achiever_actor_loss_reaches_actor_through_dynamics(agent, batch):
    _, post, _ = agent.wm.loss(batch)
    start = post.detach().map(lambda x: x.reshape(-1, x.shape[-1]))
    goal = agent.encode_goal(batch["obs"].flatten(0, 1))
    ac = agent.achiever.ac
    with frozen(agent.wm, agent.achiever.distance):
        imagined = agent.achiever.objective(agent.wm, start, goal)
    imagined.rewards.sum().backward()
    # The reward depends on the actor only through the imagined states: the gradient must reach
    # the actor's first layer, while the frozen world model and D receive none.
    assert ac.actor[0].weight.grad is not None and ac.actor[0].weight.grad.abs().sum() > 0
    assert not _grads(agent.wm) and not _grads(agent.achiever.distance)
    assert not _grads(ac.critic)


def test_full_update_changes_every_part(agent, batch):
    before = {n: p.detach().clone() for n, p in agent.named_parameters()}
    metrics = agent.train_step(batch)
    assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values())
    changed = {n for n, p in agent.named_parameters() if not torch.equal(before[n], p)}
    for prefix in (
        "wm.encoder",
        "wm.rssm",
        "wm.decoder",
        "wm.embed_head",
        "achiever.ac.actor",
        "achiever.ac.critic",
        "achiever.distance",
        "explorer.ac.actor",
        "explorer.ac.critic",
        "explorer.disagreement",
    ):
        assert any(n.startswith(prefix) for n in changed), prefix
    # The first update ends by copying each critic into its slow target (the original's schedule).
    for ac in (agent.achiever.ac, agent.explorer.ac):
        for slow, critic in zip(ac.slow_critic.parameters(), ac.critic.parameters(), strict=True):
            assert torch.equal(slow, critic)


def test_actor_sees_imagined_states_through_a_stop_gradient(agent, batch):
    _, post, _ = agent.wm.loss(batch)
    start = post.detach().map(lambda x: x.reshape(-1, x.shape[-1]).requires_grad_(True))
    goal = agent.encode_goal(batch["obs"].flatten(0, 1))
    states, _, entropy = agent.achiever.ac.imagine(agent.wm.rssm, start, goal, 3)
    # The entropy depends on the states only through the actor's inputs: no gradient reaches
    # the start state (Dreamer's stop-gradient), while the states themselves stay differentiable.
    entropy.sum().backward(retain_graph=True)
    assert start.deter.grad is None and start.stoch.grad is None
    states.deter[-1].sum().backward()
    assert start.deter.grad is not None and start.deter.grad.abs().sum() > 0


def _objective_and_grads(agent, batch, behaviour: str, recompute: bool):
    """One behaviour's actor loss, its actor gradients and the bytes its graph saved."""
    torch.manual_seed(3)
    _, post, _ = agent.wm.loss(batch)
    start = post.detach().map(lambda x: x.reshape(-1, x.shape[-1]))
    goal = agent.encode_goal(batch["obs"].flatten(0, 1))
    owner = getattr(agent, behaviour)
    owner.ac.cfg.recompute_rollouts = recompute
    saved: list[int] = []

    def pack(t: torch.Tensor) -> torch.Tensor:
        saved.append(t.untyped_storage().nbytes())
        return t

    others = agent.achiever.distance if behaviour == "achiever" else agent.explorer.disagreement
    with frozen(agent.wm, others), torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        if behaviour == "achiever":
            imagined = owner.objective(agent.wm, start, goal)
        else:
            imagined = owner.objective(agent.wm, start)
    actor = owner.ac.actor
    grads = torch.autograd.grad(imagined.actor_loss, list(actor.parameters()))
    return imagined.actor_loss.detach(), grads, sum(saved)


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
@pytest.mark.parametrize("behaviour", ["achiever", "explorer"])
def test_recomputed_rollouts_give_the_same_gradients_from_less_saved(
    debug_cfg, maze, batch, behaviour, precision
):
    # The recomputation repeats the forward pass's autocast state and random draws.
    agent = Agent(obs_spec(maze), debug_cfg, torch.device("cpu"), precision)
    with agent.autocast():
        loss, grads, saved = _objective_and_grads(agent, batch, behaviour, recompute=False)
        loss_r, grads_r, saved_r = _objective_and_grads(agent, batch, behaviour, recompute=True)
    torch.testing.assert_close(loss_r, loss)
    for g_r, g in zip(grads_r, grads, strict=True):
        torch.testing.assert_close(g_r, g)
    assert saved_r < 0.6 * saved
