"""Where PEG's goal fitness peaks on the Point Maze, against where the run has been.

    python benchmarks/fitness_map.py CKPT_DIR --out OUT.png [--replay RUN_DIR] [--samples 16]
        [--searches 8] [--seed 0] [--search-start X Y STD]

CKPT_DIR is a run directory, or a kept milestone (config.yaml and checkpoints, as the
reproduction watcher keeps in runs/repro-milestones/RUN-M, with `--replay` the run itself); its
latest checkpoint is probed. Every cell centre of the maze is scored with the PEG fitness the
picker maximises (`goals.fitness.peg_fitness`: the explorer's lambda-returns along the
achiever's imagined rollout, from the posterior of the episode's first observation), averaged
over `--samples` rollouts per goal (the achiever samples its actions). Beside it, how often the
training episodes of RUN_DIR's replay (default CKPT_DIR; only those up to the checkpoint's env
steps) visited each cell, and the means of `--searches` fresh CEM searches of the run's own PEG
picker (`PEGPicker.search`, the search a training episode runs; `--search-start` starts them
from another Gaussian, a what-if). A picker that chases the frontier scores rarely visited
cells highest.

Whether the imagination respects the walls: the share of the achiever's imagined moves, decoded
to (x, y), that pass through a wall (both ends a quarter cell from it), against the same share
of the decoded posterior of real episodes (the decoder's own error; real moves never pass).
Moves of a cell or more along an axis are not checked for walls but counted apart as jumps, so
the share through a wall is a lower bound.

Whether the imagination gets there: the share of the rollouts to each goal whose last decoded
state lies in the goal's cell, and the share that ends in any never-visited cell, averaged over
the goals the run has visited and apart over those it never has. PEG can only score a
never-visited goal by its explorer value there when the achiever imagines reaching it. And
whether the explorer's intrinsic reward (the ensemble's disagreement) is higher there: its mean
over the imagined states whose decoded cell the run has visited, and over those it never has;
and on real states (64 sequences of the replay), its rank correlation with how often the run
visited their cell, and its mean in each quarter of those states by that count (a novelty
reward falls with visits). Whether the imagined states are new to the model at all: the mean
distance of their features (the ensemble's input but the action) to the nearest of those real
states', for imagined states in visited and in never-visited cells, and of the posterior
states of 16 other real sequences (the scale of a familiar state). What the achiever's reward
sees: the temporal distance D, in env steps, from the start state to each cell's goal (its
reward is minus D; a D that stops growing with the maze distance cannot lead it farther).

The printed JSON gives the rank correlation of fitness with visits over the reachable cells,
the mean percentile of the never-visited cells' fitness, the share of the fitness a smooth
quadratic in the goal's (x, y) explains (high: the fitness follows coordinates, not the maze),
the best cells with their visits and maze distance from the start, the visits and fitness
percentile of the cells the searches ended in, the wall and jump shares, the imagined ends,
the intrinsic rewards and feature distances, and every cell's values. Reads the directories only.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch
from scipy.stats import spearmanr

from peg.agent import Agent
from peg.behavior.explorer import Disagreement
from peg.config import Config
from peg.envs.pointmaze import (
    MazeLayout,
    PointMazeCore,
    PointMazeEnv,
    bfs_distances,
    load_layout,
)
from peg.goals.base import PickContext
from peg.goals.fitness import achiever_rollout, rollout_fitness
from peg.goals.registry import make_picker
from peg.models.rssm import State
from peg.report.figures import episodes_sample, read_episode_file
from peg.report.goal_map import episode_ends, run_map
from peg.report.reproduction import git_commit
from peg.run.env_config import make_run_env
from peg.run.evaluate import load_run
from peg.run.trainer import to_batch


def episodes_up_to(run: Path, up_to_steps: int) -> Iterator[dict[str, np.ndarray]]:
    """The readable training episodes of a run (prefill included) that end at or before
    `up_to_steps` env steps, oldest first."""
    for _, path, end in episode_ends(run):
        if end > up_to_steps:
            return
        if (ep := read_episode_file(path)) is not None:
            yield ep


def visits_per_cell(episodes: Iterable[dict[str, np.ndarray]], maze: MazeLayout) -> np.ndarray:
    """(width, height) count of the episodes' states in each cell."""
    counts = np.zeros((maze.width, maze.height), np.int64)
    for ep in episodes:
        cells = maze.cell_of(ep["state"][:, :2])
        np.add.at(counts, (cells[:, 0], cells[:, 1]), 1)
    return counts


def decoded_positions(agent: Agent, states: State) -> np.ndarray:
    """The (x, y) the decoder reads from latent states (T, N), float64 (T, N, 2)."""
    with torch.no_grad(), agent.autocast():
        return agent.wm.predict_obs(states.feat()).double().cpu().numpy()[..., :2]


CLEAR_OF_WALL = 0.25
"""A move passes through a wall only when both its ends lie this far (a quarter cell) from the
wall's line: the decoder's error on real paths, which slide along walls, is 0.1-0.2."""


def wall_crossings(
    core: PointMazeCore, maze: MazeLayout, pos: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Bool (T-1, N) each, of paths `pos` (T, N, 2) clipped to the maze: which moves pass through
    a wall, both ends `CLEAR_OF_WALL` from it (real moves never do; the env stops them), and which
    jump a cell or more along an axis (not checked for walls)."""
    pos = np.clip(pos, maze.low + 1e-6, maze.high - 1e-6)
    start, delta = pos[:-1].reshape(-1, 2), (pos[1:] - pos[:-1]).reshape(-1, 2)
    jump = (np.abs(delta) >= 1).any(1)
    begin, step = start[~jump], delta[~jump]
    moves = core.crossings(begin, step)
    clear = (np.abs(begin - moves.line) > CLEAR_OF_WALL) & (
        np.abs(begin + step - moves.line) > CLEAR_OF_WALL
    )
    through = np.zeros(len(delta), bool)
    through[~jump] = (moves.blocked & clear).any(1)
    return through.reshape(pos.shape[0] - 1, -1), jump.reshape(pos.shape[0] - 1, -1)


def real_sequences(
    episodes: Iterable[dict[str, np.ndarray]], cfg: Config, agent: Agent, seed: int, batch: int = 16
) -> tuple[State, dict[str, np.ndarray]]:
    """Posterior states (T, B) of a `batch` x 50 sample of `episodes`, time first, and the
    sample (B, T). The posterior is computed `POSTERIOR_CHUNK` sequences at a time; the states
    of a larger batch keep only `stoch` and `deter`."""
    sample = episodes_sample(episodes, cfg.replay_capacity, seed, batch)
    parts = []
    with torch.no_grad(), agent.autocast():
        for start in range(0, batch, POSTERIOR_CHUNK):
            rows = {k: v[start : start + POSTERIOR_CHUNK] for k, v in sample.items()}
            parts.append(agent.wm.loss(to_batch(rows, agent.wm.spec.kind, agent.device))[1])
    if len(parts) > 1:
        parts = [State(*(torch.cat([getattr(p, k) for p in parts]) for k in ("stoch", "deter")))]
    return parts[0].map(lambda x: x.transpose(0, 1)), sample


POSTERIOR_CHUNK = 512
"""Sequences per world-model pass in `real_sequences`."""


def nearest_distances(queries: torch.Tensor, reference: torch.Tensor) -> np.ndarray:
    """The Euclidean distance (Q,) from each of `queries` (Q, F) to its nearest row of
    `reference` (R, F)."""
    return (
        torch.cat([torch.cdist(part, reference).min(1).values for part in queries.split(4096)])
        .cpu()
        .numpy()
    )


REWARD_SEQUENCES = 64
"""Real 50-step sequences whose intrinsic reward is read against their cells' visits."""


def real_rewards(
    ensemble: Disagreement,
    post: State,
    sample: dict[str, np.ndarray],
    maze: MazeLayout,
    visits: np.ndarray,
) -> dict[str, object]:
    """An ensemble's intrinsic reward on real posterior states `post` (T, B) of `sample`, each
    state's own as in imagination (the disagreement at the state and the action that led into
    it, the replay's action there), against how often the run visited the state's cell: their
    rank correlation and the mean reward in each quarter of the states by that count."""
    into = torch.as_tensor(sample["action"], device=post.deter.device).transpose(0, 1)
    with torch.no_grad():
        reward = ensemble.reward(post.stoch, post.deter, into.to(post.deter.dtype))
    reward = reward.float().cpu().numpy().ravel()
    cells = maze.cell_of(sample["state"][..., :2].swapaxes(0, 1)).reshape(-1, 2)
    count = visits[cells[:, 0], cells[:, 1]]
    quarters = np.array_split(np.argsort(count, kind="stable"), 4)
    return {
        "states": int(reward.size),
        "spearman_with_cell_visits": round(float(spearmanr(reward, count).statistic), 3),
        "by_visits_quarter": [
            {
                "visits": [int(count[q].min()), int(count[q].max())],
                "reward": round(float(reward[q].mean()), 4),
            }
            for q in quarters
        ],
    }


def percentiles(values: np.ndarray, of: np.ndarray) -> np.ndarray:
    """The share of `values` below each of `of`: its percentile among them, in [0, 1)."""
    return (values[None, :] < np.asarray(of)[:, None]).mean(1)


def smooth_share(cells: np.ndarray, values: np.ndarray) -> float:
    """R^2 of a least-squares quadratic in the cells' (x, y): how much of `values` is a smooth
    function of the goal's coordinates, blind to the walls between cells."""
    x, y = cells[:, 0], cells[:, 1]
    basis = np.stack([np.ones_like(x), x, y, x * x, y * y, x * y], 1)
    coef, *_ = np.linalg.lstsq(basis, values, rcond=None)
    return float(1 - (values - basis @ coef).var() / values.var())


@dataclass
class Probe:
    """A checkpoint's agent at the start of a Point Maze episode, with the run's replay."""

    cfg: Config
    agent: Agent
    steps: int
    """The checkpoint's env steps."""
    episodes: list[dict[str, np.ndarray]]
    """The run's training episodes up to the checkpoint."""
    visits: np.ndarray
    """(width, height) states of those episodes in each cell."""
    maze: MazeLayout
    env: PointMazeEnv
    info: dict
    latent: State
    """The posterior of the episode's first observation, batch 1."""
    cells: np.ndarray
    """(N, 2) the reachable cells, float32: cell (i, j) is centred at (i, j)."""
    embed: torch.Tensor
    """(N, E) the goal embeddings of their centres."""


def load_probe(ckpt_dir: Path, replay: Path, seed: int) -> Probe:
    """The latest checkpoint of `ckpt_dir` and the episodes of run `replay` up to it, the env
    reset with `seed` (which also seeds torch). ValueError, naming the directory, when `replay`
    has no episodes up to the checkpoint."""
    cfg, agent, state = load_run(ckpt_dir)
    torch.manual_seed(seed)
    steps = int(state["counters"]["env_steps"])
    episodes = list(episodes_up_to(replay, steps))
    if not episodes:
        raise ValueError(
            f"{str(replay)!r} has no episode files up to the checkpoint's {steps} env steps; "
            "give the run itself with --replay RUN_DIR"
        )
    maze = load_layout(cfg.pointmaze.layout)
    env = make_run_env(cfg)
    obs, info = env.reset(seed=seed)
    latent = agent.observe(agent.initial(1), obs[env.obs_key][None], np.ones(1, bool))
    cells = np.argwhere(maze.reachable).astype(np.float32)
    embed = agent.encode_goal(np.stack([env.goal_observation(c) for c in cells]))
    visits = visits_per_cell(episodes, maze)
    return Probe(cfg, agent, steps, episodes, visits, maze, env, info, latent, cells, embed)


def imagine(probe: Probe, samples: int) -> list[tuple[State, torch.Tensor, np.ndarray]]:
    """`samples` achiever rollouts (`achiever_rollout`, the picker's horizon) to every cell of
    `probe`: states (H+1, N), actions (H, N, A) and the decoded positions (H+1, N, 2) each."""
    rollouts = []
    for _ in range(samples):
        states, actions = achiever_rollout(
            probe.agent, probe.latent, probe.embed, probe.cfg.planner.horizon
        )
        rollouts.append((states, actions, decoded_positions(probe.agent, states)))
    return rollouts


def start_distances(probe: Probe) -> np.ndarray:
    """The achiever's temporal distance D in env steps (`TemporalDistance.steps`) from the start
    state's embed-head output to each cell's goal embedding, (cells,)."""
    agent = probe.agent
    with torch.no_grad(), agent.autocast():
        start = agent.wm.embed_head(probe.latent.feat()).float()
        steps = agent.achiever.distance.steps(start.expand(len(probe.cells), -1), probe.embed)
    return steps.float().cpu().numpy()


def imagined_in_unvisited(
    probe: Probe, rollouts: list[tuple[State, torch.Tensor, np.ndarray]]
) -> np.ndarray:
    """Bool (samples, H, N): whether imagined state t (0..H-1, the ones with a reward) lies, as
    the decoder reads it, in a cell the run never visited."""
    places = probe.maze.cell_of(np.stack([positions[:-1] for _, _, positions in rollouts]))
    return probe.visits[places[..., 0], places[..., 1]] == 0


def imagined_rewards(
    ensemble: Disagreement, rollouts: list[tuple[State, torch.Tensor, np.ndarray]]
) -> np.ndarray:
    """An ensemble's rewards (samples, H, N) of the imagined states 0..H-1 of `rollouts`
    (`Disagreement.rollout_reward`), in the order of `imagined_in_unvisited`'s mask."""
    with torch.no_grad():
        return np.stack(
            [ensemble.rollout_reward(s, a).float().cpu().numpy() for s, a, _ in rollouts]
        )


def split_mean(
    values: np.ndarray,
    new: np.ndarray,
    digits: int,
    names: tuple[str, str] = ("visited_cells", "unvisited_cells"),
) -> dict[str, float | None]:
    """The mean of `values` where `new` is False and where it is True (None when nowhere),
    under `names`."""
    return {
        name: round(float(values[mask].mean()), digits) if mask.any() else None
        for name, mask in zip(names, (~new, new), strict=True)
    }


GOAL_GROUPS = ("visited_goals", "unvisited_goals")
"""`split_mean`'s names for per-goal values, by whether the run visited the goal's cell."""


def check_schedule(
    parser: argparse.ArgumentParser, ns: argparse.Namespace, rollouts: str | None = None
) -> None:
    """The what-ifs' one-line refusal of a bad `--updates` / `--report-every` and of fewer than
    one rollout in the option `rollouts` (e.g. '--samples'), where the what-if has one."""
    count = 1 if rollouts is None else getattr(ns, rollouts.removeprefix("--").replace("-", "_"))
    if ns.updates < 1 or not 1 <= ns.report_every <= ns.updates or count < 1:
        asked = "" if rollouts is None else f" {rollouts} {count}"
        need = "" if rollouts is None else f" and {rollouts.removeprefix('--')} >= 1"
        parser.error(
            f"--updates {ns.updates} --report-every {ns.report_every}{asked}: "
            f"need 1 <= report-every <= updates{need}"
        )


def whatif_parser(updates: int, report_every: int) -> argparse.ArgumentParser:
    """The what-ifs' common arguments: CKPT_DIR, --replay RUN_DIR, --updates, --report-every and
    --seed, with these defaults."""
    parser = argparse.ArgumentParser()
    parser.add_argument("ckpt_dir", type=Path)
    parser.add_argument("--replay", type=Path, required=True, help="the run whose replay to use")
    parser.add_argument("--updates", type=int, default=updates)
    parser.add_argument("--report-every", type=int, default=report_every)
    parser.add_argument("--seed", type=int, default=0)
    return parser


def parse_whatif(
    parser: argparse.ArgumentParser, rollouts: str | None = None
) -> tuple[argparse.Namespace, Probe]:
    """The what-if's arguments (`check_schedule`) and its probe of CKPT_DIR with the run's replay;
    the parser's one-line error otherwise."""
    ns = parser.parse_args()
    check_schedule(parser, ns, rollouts)
    try:
        return ns, load_probe(ns.ckpt_dir, ns.replay, ns.seed)
    except ValueError as e:
        parser.error(str(e))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("ckpt_dir", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--replay", type=Path, default=None, help="run whose replay to count")
    parser.add_argument("--samples", type=int, default=16, help="rollouts per cell")
    parser.add_argument("--searches", type=int, default=8, help="fresh CEM searches")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--search-start",
        type=float,
        nargs=3,
        metavar=("X", "Y", "STD"),
        default=None,
        help="start the searches from N((X, Y), STD^2) instead of the run's planner setting",
    )
    ns = parser.parse_args()
    if ns.samples < 2 or ns.searches < 1:
        parser.error(
            f"--samples {ns.samples} --searches {ns.searches}: need samples >= 2, searches >= 1"
        )
    try:
        probe = load_probe(ns.ckpt_dir, ns.replay or ns.ckpt_dir, ns.seed)
    except ValueError as e:
        parser.error(str(e))
    cfg, agent, steps, maze, env, cells = (
        probe.cfg,
        probe.agent,
        probe.steps,
        probe.maze,
        probe.env,
        probe.cells,
    )
    rollouts = imagine(probe, ns.samples)
    scores, crossed, jumps, ends = [], np.zeros(len(cells)), 0, []
    for states, actions, positions in rollouts:
        scores.append(rollout_fitness(agent, states, actions, cfg.planner.last_returns))
        through, jumped = wall_crossings(env.core, maze, positions)
        crossed, jumps = crossed + through.sum(0), jumps + int(jumped.sum())
        ends.append(maze.cell_of(positions[-1]))
    scores = torch.stack(scores)
    fitness, spread = scores.mean(0).cpu().numpy(), scores.std(0).cpu().numpy()
    imagined_moves = ns.samples * cfg.planner.horizon * len(cells)

    if ns.search_start is not None:  # a what-if: the fitness above is unchanged
        *mean, std = ns.search_start
        cfg.planner.init_mean, cfg.planner.init_std = tuple(mean), std
    picker = make_picker("peg", cfg, env)
    rng = np.random.default_rng(ns.seed)
    ctx = PickContext(agent, env, None, probe.latent, probe.info["state"], rng)  # type: ignore[arg-type]
    means = []
    for _ in range(ns.searches):
        picker.search(ctx)
        means.append(picker.mean.copy())
    means = np.asarray(means)

    visits = probe.visits
    real, _ = real_sequences(probe.episodes, cfg, agent, ns.seed)
    reward_post, reward_sample = real_sequences(
        probe.episodes, cfg, agent, ns.seed + 1, REWARD_SEQUENCES
    )
    real_reward = real_rewards(
        agent.explorer.disagreement, reward_post, reward_sample, maze, visits
    )
    reference = reward_post.feat().float().flatten(0, 1)
    feats = torch.stack([states.feat()[:-1].float() for states, _, _ in rollouts])
    imagined_near = nearest_distances(feats.flatten(0, 2), reference)
    real_near = nearest_distances(real.feat().float().flatten(0, 1), reference)
    real_through, real_jumped = wall_crossings(env.core, maze, decoded_positions(agent, real))
    env.close()
    ij = cells.astype(int)
    cell_visits = visits[ij[:, 0], ij[:, 1]]
    ends = np.stack(ends)  # (samples, cells, 2): the cell each imagined rollout ends in
    end_in_goal = (ends == ij[None]).all(-1).mean(0)
    end_unvisited = (visits[ends[..., 0], ends[..., 1]] == 0).mean(0)
    imagined_new = imagined_in_unvisited(probe, rollouts)
    with agent.autocast():
        rewards = imagined_rewards(agent.explorer.disagreement, rollouts)
    imagined_near = imagined_near.reshape(imagined_new.shape)
    dist = bfs_distances(maze, maze.start_cell)[ij[:, 0], ij[:, 1]]
    d_steps = start_distances(probe)
    best = np.argsort(fitness)[::-1][:5]
    searched = maze.cell_of(means)
    grid = np.full((maze.width, maze.height), np.nan)  # fitness by cell, for lookups and the map
    grid[ij[:, 0], ij[:, 1]] = fitness
    report = {
        "ckpt_dir": str(ns.ckpt_dir),
        "env_steps": steps,
        "samples_per_cell": ns.samples,
        "searches": ns.searches,
        "search_start": {"mean": cfg.planner.init_mean, "std": cfg.planner.init_std},
        "spearman_fitness_visits": round(float(spearmanr(fitness, cell_visits).statistic), 3),
        "spearman_fitness_distance": round(float(spearmanr(fitness, dist).statistic), 3),
        "fitness_r2_quadratic_xy": round(smooth_share(cells.astype(float), fitness), 3),
        "unvisited_cells": int((cell_visits == 0).sum()),
        "unvisited_fitness_percentile": (
            round(float(percentiles(fitness, fitness[cell_visits == 0]).mean()), 3)
            if (cell_visits == 0).any()
            else None
        ),
        "fitness_range": [round(float(fitness.min()), 3), round(float(fitness.max()), 3)],
        "rollout_std_mean": round(float(spread.mean()), 3),
        "best_cells": [
            {
                "cell": ij[i].tolist(),
                "fitness": round(float(fitness[i]), 4),
                "visits": int(cell_visits[i]),
                "cells_from_start": int(dist[i]),
            }
            for i in best
        ],
        "imagined_wall_crossings_per_move": round(float(crossed.sum()) / imagined_moves, 4),
        "imagined_jumps_per_move": round(jumps / imagined_moves, 4),
        "real_decoded_wall_crossings_per_move": round(float(real_through.mean()), 4),
        "real_decoded_jumps_per_move": round(float(real_jumped.mean()), 4),
        "imagined_end_in_goal_cell": split_mean(end_in_goal, cell_visits == 0, 3, GOAL_GROUPS),
        "imagined_end_in_unvisited_cell": split_mean(
            end_unvisited, cell_visits == 0, 3, GOAL_GROUPS
        ),
        "imagined_states_in_unvisited_cells": {
            "count": int(imagined_new.sum()),
            "of": int(imagined_new.size),
        },
        "intrinsic_reward_of_imagined_states": split_mean(rewards, imagined_new, 4),
        "intrinsic_reward_of_real_states": real_reward,
        "feature_distance_to_real_states": {
            **split_mean(
                imagined_near,
                imagined_new,
                3,
                ("imagined_in_visited_cells", "imagined_in_unvisited_cells"),
            ),
            "real_states": round(float(real_near.mean()), 3),
        },
        "search_means": np.round(means, 2).tolist(),
        "search_cells_visits": [int(visits[c[0], c[1]]) for c in searched],
        "search_cells_fitness_percentile": [
            round(float(v), 3) for v in percentiles(fitness, grid[searched[:, 0], searched[:, 1]])
        ],
        "median_visits": float(np.median(cell_visits)),
        "per_cell": {
            "columns": [
                "x",
                "y",
                "fitness",
                "rollout_std",
                "visits",
                "cells_from_start",
                "imagined_wall_crossings_per_rollout",
                "imagined_end_in_goal_cell",
                "temporal_distance_from_start",
            ],
            "rows": [
                [
                    int(x),
                    int(y),
                    round(float(f), 4),
                    round(float(s), 4),
                    int(v),
                    int(d),
                    round(c, 3),
                    round(float(e), 3),
                    round(float(t), 2),
                ]
                for (x, y), f, s, v, d, c, e, t in zip(
                    ij,
                    fitness,
                    spread,
                    cell_visits,
                    dist,
                    crossed / ns.samples,
                    end_in_goal,
                    d_steps,
                    strict=True,
                )
            ],
        },
        "commit": git_commit(Path(__file__).parent, ("src", "benchmarks")),
    }
    print(json.dumps(report))

    background, extent = run_map(ns.ckpt_dir)
    fig, axes = plt.subplots(1, 2, figsize=(8, 4))
    layers = (
        (grid, f"PEG fitness per cell ({ns.samples} rollouts)", "viridis"),
        (np.log10(1 + visits.astype(float)), "log10(1 + visits) up to the checkpoint", "magma"),
    )
    domain = (maze.low[0], maze.high[0], maze.low[1], maze.high[1])
    for ax, (values, title, cmap) in zip(axes, layers, strict=True):
        ax.imshow(background, extent=extent)
        image = ax.imshow(
            values.T, origin="lower", extent=domain, cmap=cmap, alpha=0.75, interpolation="none"
        )
        ax.set_xlim(extent[:2])
        ax.set_ylim(extent[2:])
        fig.colorbar(image, ax=ax, fraction=0.046, pad=0.02)
        ax.scatter(*means.T, c="white", edgecolors="black", marker="X", s=60, label="CEM means")
        ax.set_title(f"{title}\n{ns.ckpt_dir.name}, {steps:,} env steps", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0].legend(fontsize=6, loc="upper right", framealpha=0.6)
    fig.tight_layout()
    ns.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(ns.out, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
