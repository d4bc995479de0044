"""What-if measurement (not the shipped code path): the achiever's and the explorer's
imagination as one RSSM rollout over 2 x 400 rows, against the two separate rollouts that
`Agent.train_step` does, alternating in one process, CPU seconds per behaviour step.

The merged variant here is written out for the measurement only (its loss weights and clipping
are simplified); the project did not adopt it because it was not faster.
Run: OMP_NUM_THREADS=1 .venv/bin/python docs/results/raw/merged_rollout_proto.py
It ran on commit 881cb63 (speed.md) and reads that code's internals (the metrics' `_embed`,
since removed): to rerun it, use a worktree of 881cb63 (`git worktree add W 881cb63`, then
`PYTHONPATH=W/src`).
"""
import time, statistics, torch
from peg.agent import Agent, obs_spec
from peg.bench import synthetic_batch
from peg.config import base_config
from peg.envs.registry import make_env
from peg.behavior.actor_critic import frozen

cfg = base_config("pointmaze", ("cpu",))
env = make_env(cfg.env)
torch.manual_seed(0)
agent = Agent(obs_spec(env), cfg, torch.device("cpu"), "bf16")
batch = synthetic_batch(cfg, env, torch.device("cpu"))
for _ in range(2):
    agent.train_step(batch)
with agent.autocast():
    _, post, m = agent.wm.loss(batch)
post = post.detach()
start = post.map(lambda x: x.reshape(-1, x.shape[-1])).map(lambda x: x[:400])
goals = m["_embed"].detach().reshape(-1, m["_embed"].shape[-1])[:400]
ach, exp = agent.achiever, agent.explorer
H = cfg.behavior.horizon

def separate():
    with agent.autocast():
        ach.train_step(agent.wm, start, goals)
        exp.train_step(agent.wm, start)

def merged():
    n = 400
    with agent.autocast():
        both = start.map(lambda x: torch.cat([x, x], 0))
        ea, ee = [], []
        def policy(feat):
            da = ach.ac.dist(feat[:n], goals); de = exp.ac.dist(feat[n:])
            ea.append(da.entropy().sum(-1)); ee.append(de.entropy().sum(-1))
            return torch.cat([da.rsample(), de.rsample()], 0)
        with frozen(agent.wm.rssm):
            states, actions = agent.wm.rssm.imagine(both, policy, H)
        sa = states.map(lambda x: x[:, :n]); se = states.map(lambda x: x[:, n:])
        with frozen(agent.wm, ach.distance):
            ra = ach.reward(agent.wm, sa, goals)
        with frozen(exp.disagreement):
            re = exp.reward(se, actions[:, n:])
        # actor losses, one backward
        losses = []
        for ac, st, ent, r, c in ((ach.ac, sa, torch.stack(ea), ra, goals), (exp.ac, se, torch.stack(ee), re, None)):
            feats = st.feat()
            cs = None if c is None else c.unsqueeze(0).expand(feats.shape[0], -1, -1)
            v = ac.value(feats, cs, slow=True)
            from peg.behavior.actor_critic import lambda_returns
            ret = lambda_returns(r, v, 0.99, 0.95)
            losses.append((ac, feats, cs, ret, -(ret + 1e-4 * ent).mean()))
        for ac, *_ in losses:
            ac.actor_opt.zero_grad(set_to_none=True)
        sum(l[-1] for l in losses).backward()
        for ac, feats, cs, ret, _ in losses:
            torch.nn.utils.clip_grad_norm_(ac.actor.parameters(), 100)
            ac.actor_opt.step()
            ci = ac._inp(feats[:-1].detach(), None if cs is None else cs[:-1])
            pred = ac.critic(ci).float().squeeze(-1)
            cl = 0.5 * (pred - ret.detach()).pow(2).mean()
            ac.critic_opt.zero_grad(set_to_none=True); cl.backward()
            torch.nn.utils.clip_grad_norm_(ac.critic.parameters(), 100); ac.critic_opt.step()
        with torch.no_grad():
            emb = agent.wm.embed_head(sa.feat().detach())
        ach.distance.update(emb)

res = {"separate": [], "merged": []}
for r in range(12):
    for name, fn in (("separate", separate), ("merged", merged)):
        t = time.process_time(); fn(); res[name].append(time.process_time() - t)
for k, v in res.items():
    print(k, "median CPU s", round(statistics.median(v), 3), [round(x, 3) for x in v])
