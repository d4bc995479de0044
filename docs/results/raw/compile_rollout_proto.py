"""What-if (since adopted as `--compile`, see docs/results/speed.md): torch.compile of the
explorer's whole imagined rollout, its reward and its actor loss as one graph, against eager;
forward + backward, `cpu` preset, 400 starts.

    OMP_NUM_THREADS=1 .venv/bin/python docs/results/raw/compile_rollout_proto.py [ROUNDS]
    CPP_WRAPPER=1 ...   (inductor's cpp_wrapper: the graph's launcher in C++ instead of Python)

Prints the first call's CPU seconds (compilation) and the median process CPU seconds of
interleaved eager / compiled rounds.
"""

import os
import statistics
import sys
import time

import torch

from peg.agent import Agent, obs_spec
from peg.behavior.actor_critic import frozen, lambda_returns
from peg.bench import synthetic_batch
from peg.cli import parse_train_config
from peg.device import pick_device, resolve_precision
from peg.envs.registry import make_env
from peg.models.rssm import State

if os.environ.get("CPP_WRAPPER"):
    import torch._inductor.config as inductor_config

    inductor_config.cpp_wrapper = True

cfg = parse_train_config(["--preset", "cpu"])
device = pick_device(cfg.device)
precision = resolve_precision(cfg.precision, device)
torch.manual_seed(0)
agent = Agent(obs_spec(make_env(cfg.env)), cfg, device, precision)
batch = synthetic_batch(cfg, make_env(cfg.env), device)
with agent.autocast():
    _, post, _ = agent.wm.loss(batch)
start = post.detach().map(lambda x: x.reshape(-1, x.shape[-1])[: cfg.behavior.imagine_starts])
explorer, rssm = agent.explorer, agent.wm.rssm


def actor_loss(stoch: torch.Tensor, deter: torch.Tensor) -> torch.Tensor:
    states, actions, entropy = explorer.ac.imagine(
        rssm, State(stoch, deter, start.mean, start.std), None, cfg.behavior.horizon
    )
    rewards = explorer.reward(states, actions)
    values = explorer.ac.value(states.feat(), None, slow=True)
    returns = lambda_returns(rewards, values, explorer.ac.cfg.discount, explorer.ac.cfg.lam)
    return -(returns + explorer.ac.cfg.actor_entropy * entropy).mean()


compiled = torch.compile(actor_loss, dynamic=False)


def forward_backward(fn) -> None:
    with frozen(rssm, explorer.disagreement), agent.autocast():
        loss = fn(start.stoch, start.deter)
    loss.backward()
    for p in explorer.ac.actor.parameters():
        p.grad = None


t = time.process_time()
forward_backward(compiled)
print(f"first compiled call (compilation) {time.process_time() - t:.1f} CPU s", flush=True)
for _ in range(2):
    forward_backward(compiled)
    forward_backward(actor_loss)
rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 8
seconds: dict[str, list[float]] = {"eager": [], "compiled": []}
for _ in range(rounds):
    for name, fn in (("eager", actor_loss), ("compiled", compiled)):
        t = time.process_time()
        forward_backward(fn)
        seconds[name].append(time.process_time() - t)
for name, values in seconds.items():
    print(name, f"{statistics.median(values):.4f}", [round(v, 3) for v in values])
