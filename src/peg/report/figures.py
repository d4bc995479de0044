"""Qualitative figures of a run: open-loop world-model prediction (paper Figures 5 and 11), final
states of the deterministic achiever (Figures 6 and 10), an evaluation episode as a GIF, and replay
memory per step.

Each figure has a data function (from an agent, an env or episodes) and a drawing function (one
PNG or GIF each), so a report can redraw from saved data. `make_figures` does everything for a run
directory, writing only ``<logdir>/figures/``. State environments get the same figures drawn with
the environment's `GoalEnv.render_state` (goals, final states, GIF frames); their open-loop
figure is the x-y path on the env's `GoalEnv.position_map` where it has one (Point Maze), else
every state dimension over time.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import matplotlib
import numpy as np
import torch

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from peg.agent import Agent
from peg.envs.base import STATE_IMAGE_SIZE, GoalEnv
from peg.replay import Replay
from peg.run.driver import rollout
from peg.run.evaluate import ACHIEVER_ONLY, goal_episodes

_EPISODE_FILE = re.compile(r"^ep-(\d+)-(\d+)\.npz$")
PANEL_INCHES = 1.1
"""Side of one image panel in the image-grid figures."""
TITLE_INCHES = 0.35
"""Height of the header above an image grid."""
DIM_COLUMNS = 6
"""Panels per row of the state-dimension open-loop figure."""
DIM_PANEL_INCHES = (1.8, 1.2)
"""Width and height of one panel of the state-dimension open-loop figure."""


# ------------------------------------------------------------------------------------ helpers
def _image_env(env: GoalEnv) -> bool:
    return env.obs_key == "image"


def goal_image(env: GoalEnv, goal: np.ndarray) -> np.ndarray:
    """What a goal looks like: the env's goal observation, or for state envs the goal state
    rendered (`GoalEnv.render_state`)."""
    return env.goal_observation(goal) if _image_env(env) else env.render_state(goal)


def frame_image(env: GoalEnv, episode: dict[str, np.ndarray], t: int) -> np.ndarray:
    """Row `t` of an episode as an image: the observation, or for state envs the state rendered
    with the goal marker."""
    if _image_env(env):
        return episode[env.obs_key][t]
    return env.render_state(episode["state"][t], episode["goal"], STATE_IMAGE_SIZE)


def _upscale(image: np.ndarray, size: int) -> np.ndarray:
    """Nearest-neighbour upscaling of an HxWx3 image to at least `size` pixels (integer factor)."""
    factor = max(1, size // image.shape[0])
    return np.repeat(np.repeat(image, factor, 0), factor, 1)


def _grid_figure(rows: int, cols: int, title: str):
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(cols * PANEL_INCHES, rows * PANEL_INCHES + TITLE_INCHES),
        squeeze=False,
        gridspec_kw={"wspace": 0.04, "hspace": 0.04},
    )
    top = 1 - TITLE_INCHES / (rows * PANEL_INCHES + TITLE_INCHES)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=top)
    fig.suptitle(title, fontsize=8, y=1 - 0.15 * (1 - top))
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    return fig, axes


def _save(fig, out: Path, dpi: int = 100) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def episode_files(replay_dir: Path) -> list[tuple[int, Path]]:
    """(index, path) of every episode file of a replay directory, in index order."""
    replay_dir = Path(replay_dir)
    if not replay_dir.is_dir():
        return []
    found = [(_EPISODE_FILE.match(p.name), p) for p in replay_dir.iterdir()]
    return sorted((int(m[1]), p) for m, p in found if m)


def episode_length(path: Path) -> int:
    """The env steps of an episode file, from its name (ep-INDEX-LENGTH.npz)."""
    return int(_EPISODE_FILE.match(Path(path).name)[2])


def read_episode_file(path: Path) -> dict[str, np.ndarray] | None:
    """One episode file's arrays, None if it cannot be read (half-written, damaged)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except Exception:
        return None


def iter_episodes(replay_dir: Path) -> Iterator[dict[str, np.ndarray]]:
    """Every readable episode file of a replay directory, oldest first, read one at a time
    without touching the directory."""
    for _, path in episode_files(replay_dir):
        if (ep := read_episode_file(path)) is not None:
            yield ep


def labelled_episodes(
    runs: Sequence[str], random_env: str, random_steps: int = 0, **env_kwargs: Any
) -> list[tuple[str, Iterator[dict[str, np.ndarray]]]]:
    """(label, episodes oldest first) for each ``LABEL=RUN_DIR`` (read from its replay
    directory) and, when `random_steps` > 0, ``"random actions"``: that many steps of uniformly
    random actions in `random_env` (made with `env_kwargs`) from reset (the baseline of the
    replay benchmarks)."""
    sources = []
    for item in runs:
        label, run = item.split("=", 1)
        sources.append((label, iter_episodes(Path(run) / "replay")))
    if random_steps:
        from peg.bench import random_replay

        sources.append(
            ("random actions", random_replay(random_env, random_steps, **env_kwargs).episodes())
        )
    return sources


def save_figure_and_rows(
    fig: Any, out: Path, rows: list[dict[str, Any]], json_path: Path | None, dpi: int = 110
) -> Path:
    """Save a benchmark's figure as `out` and, when `json_path` is given, its result rows there
    as a JSON list."""
    saved = _save(fig, out, dpi)
    if json_path:
        Path(json_path).write_text(json.dumps(rows, indent=1) + "\n")
    return saved


def episodes_sample(
    episodes: Iterable[dict[str, np.ndarray]],
    capacity: int,
    seed: int,
    batch: int = 16,
    length: int = 50,
) -> dict[str, np.ndarray]:
    """A (batch, length) replay sample drawn with `seed` from `episodes`, held in memory."""
    replay = Replay(capacity)
    for episode in episodes:
        replay.add(episode)
    return replay.sample(batch, length, rng=np.random.default_rng(seed))


def replay_sample(
    replay_dir: Path, capacity: int, seed: int, batch: int = 16, length: int = 50
) -> dict[str, np.ndarray]:
    """`episodes_sample` of every readable episode of a replay directory (only read)."""
    return episodes_sample(iter_episodes(replay_dir), capacity, seed, batch, length)


def read_episodes(replay_dir: Path, last: int = 1) -> list[dict[str, np.ndarray]]:
    """The newest `last` readable episode files of a replay directory, oldest first, read without
    touching the directory (no clean-up of temp files, no renaming of damaged ones)."""
    episodes = []
    for _, path in reversed(episode_files(replay_dir)):
        ep = read_episode_file(path)
        if ep is not None:
            episodes.append(ep)
        if len(episodes) == last:
            break
    return episodes[::-1]


def read_episode(replay_dir: Path, which: int = -1) -> dict[str, np.ndarray] | None:
    """One episode file: `which` >= 0 is its file index, -k the k-th newest; None if missing."""
    if which < 0:
        eps = read_episodes(replay_dir, last=-which)
        return eps[0] if len(eps) == -which else None
    for index, path in episode_files(replay_dir):
        if index == which:
            return read_episode_file(path)
    return None


# --------------------------------------------------------------------- open-loop prediction
@torch.no_grad()
def open_loop(agent: Agent, episode: dict[str, np.ndarray], key: str, context: int) -> np.ndarray:
    """The world model's prediction of every row of an episode: the posterior (reconstruction) for
    the first `context` rows, then the prior imagined open loop with the episode's actions (mean
    of each prior, no sampling). Returns observations like ``episode[key]`` (uint8 for images)."""
    wm = agent.wm
    rows = len(episode[key])
    context = int(np.clip(context, 1, rows))
    obs = agent.to_tensor(episode[key][None, :context])
    action = agent.to_tensor(np.asarray(episode["action"], np.float32)[None])
    is_first = torch.zeros(1, context, dtype=torch.bool, device=agent.device)
    is_first[:, 0] = True
    with agent.autocast():
        embed = wm.encode(obs)
        post, _ = wm.rssm.observe(
            embed, action[:, :context], is_first, wm.rssm.initial(1, agent.device)
        )
        feats = [post.feat()[0]]
        state = post.map(lambda x: x[:, -1])
        for t in range(context, rows):
            state = wm.rssm.img_step(state, action[:, t], sample=False)
            feats.append(state.feat())
        pred = wm.predict_obs(torch.cat(feats, 0))
    return pred.cpu().numpy()


def plot_open_loop_images(
    truth: np.ndarray, pred: np.ndarray, context: int, out: Path, columns: int = 10
) -> Path:
    """Three rows (truth, prediction, absolute error) of `columns` frames spread over the episode;
    frames before `context` are reconstructions, the rest open-loop predictions."""
    rows = len(truth)
    ts = np.unique(np.linspace(0, rows - 1, min(columns, rows)).round().astype(int))
    fig, axes = _grid_figure(3, len(ts), f"open-loop prediction: {context} frames observed")
    error = np.abs(truth.astype(np.int16) - pred.astype(np.int16)).astype(np.uint8)
    for c, t in enumerate(ts):
        for r, images in enumerate((truth, pred, error)):
            axes[r, c].imshow(images[t], interpolation="nearest")
        label = f"t={t}" + (" obs" if t < context else "")
        axes[0, c].text(1, 1, label, fontsize=6, va="top", color="white", backgroundcolor="black")
    for r, name in enumerate(("truth", "model", "|error|")):
        axes[r, 0].text(1, 62, name, fontsize=6, color="white", backgroundcolor="black")
    return _save(fig, out)


def plot_open_loop_path(
    background: np.ndarray,
    extent: Sequence[float],
    truth: np.ndarray,
    pred: np.ndarray,
    context: int,
    out: Path,
) -> Path:
    """True and predicted x-y paths of an episode on the maze (state envs)."""
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.imshow(background, extent=tuple(extent), interpolation="nearest")
    ax.plot(truth[:, 0], truth[:, 1], "-o", ms=2.5, color="tab:blue", label="true")
    ax.plot(pred[:, 0], pred[:, 1], "-o", ms=2.5, color="tab:orange", label="model")
    c = min(context, len(truth)) - 1
    ax.plot(*truth[c, :2], "k*", ms=10, label=f"last observed (t={c})")
    ax.set_title(f"open-loop prediction: {context} steps observed", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return _save(fig, out)


def dims_figure_size(dims: int, columns: int = DIM_COLUMNS) -> tuple[float, float]:
    """(width, height) in inches of the state-dimension open-loop figure of `dims` dimensions."""
    cols = min(columns, dims)
    rows = math.ceil(dims / cols)
    return cols * DIM_PANEL_INCHES[0], rows * DIM_PANEL_INCHES[1] + TITLE_INCHES + 0.25


def plot_open_loop_dims(
    truth: np.ndarray,
    pred: np.ndarray,
    context: int,
    out: Path,
    columns: int = DIM_COLUMNS,
) -> Path:
    """True and predicted value of every state dimension over the episode, one small panel per
    dimension; the shaded rows before `context` are observed (reconstructions), the rest are
    open-loop predictions (state envs without a position map)."""
    truth, pred = np.asarray(truth, np.float64), np.asarray(pred, np.float64)
    if truth.ndim != 2 or pred.shape != truth.shape:
        raise ValueError(
            f"truth and pred must be (T, D) of one shape, got {truth.shape}, {pred.shape}"
        )
    rows_t, dims = truth.shape
    cols = min(columns, dims)
    rows = math.ceil(dims / cols)
    fig, axes = plt.subplots(rows, cols, figsize=dims_figure_size(dims, columns), squeeze=False)
    c = min(context, rows_t)
    t = np.arange(rows_t)
    for d, ax in enumerate(axes.flat):
        if d >= dims:
            ax.axis("off")
            continue
        ax.axvspan(-0.5, c - 0.5, color="0.9", lw=0)
        ax.plot(t, truth[:, d], color="tab:blue", lw=1.0, label="true")
        ax.plot(t, pred[:, d], color="tab:orange", lw=1.0, label="model")
        ax.set_title(f"state[{d}]", fontsize=7, pad=2)
        ax.tick_params(labelsize=5, length=2, pad=1)
    axes.flat[0].legend(fontsize=5, loc="best")
    height = fig.get_figheight()
    fig.suptitle(
        f"open-loop prediction: {c} steps observed (shaded), then imagined",
        fontsize=8,
        y=1 - 0.1 / height,
        va="top",
    )
    fig.tight_layout(pad=0.3, h_pad=0.4, w_pad=0.3, rect=(0, 0, 1, 1 - TITLE_INCHES / height))
    return _save(fig, out)


def open_loop_figure(
    agent: Agent, env: GoalEnv, episode: dict[str, np.ndarray], out: Path, context: int = 5
) -> Path:
    """Open-loop prediction of one replay episode: images (image envs), the x-y path on the
    env's position map, or every state dimension over time."""
    pred = open_loop(agent, episode, env.obs_key, context)
    if _image_env(env):
        return plot_open_loop_images(episode[env.obs_key], pred, context, out)
    position_map = env.position_map(STATE_IMAGE_SIZE)
    if position_map is None:
        return plot_open_loop_dims(episode["state"], pred, context, out)
    background, extent = position_map
    return plot_open_loop_path(background, extent, episode["state"], pred, context, out)


# ----------------------------------------------------------------------------- final states
def plot_final_states(
    goal_images: Sequence[np.ndarray],
    final_images: Sequence[np.ndarray],
    success: Sequence[bool],
    out: Path,
) -> Path:
    """Top row the goals, bottom row the last frame the achiever reached for each."""
    n = len(goal_images)
    fig, axes = _grid_figure(2, n, "final states of the deterministic achiever")
    for i in range(n):
        axes[0, i].imshow(goal_images[i], interpolation="nearest")
        axes[1, i].imshow(final_images[i], interpolation="nearest")
        axes[0, i].set_title(f"goal {i}", fontsize=6, pad=1)
        for side in axes[1, i].spines.values():
            side.set_edgecolor("tab:green" if success[i] else "tab:red")
            side.set_linewidth(2)
    return _save(fig, out)


def goal_strip_figure(env: GoalEnv, out: Path, columns: int = 8) -> Path:
    """The environment's evaluation goals as images, in order (`columns` per row)."""
    goals = env.eval_goals()
    rows = -(-len(goals) // columns)
    fig, axes = _grid_figure(rows, columns, f"{len(goals)} evaluation goals")
    for i, ax in enumerate(axes.flat):
        if i < len(goals):
            ax.imshow(goal_image(env, goals[i]), interpolation="nearest")
            # The label sits inside the panel: between rows there is no room for a title.
            ax.text(
                0.03,
                0.97,
                str(i),
                transform=ax.transAxes,
                va="top",
                fontsize=7,
                color="white",
                bbox={"facecolor": "black", "alpha": 0.6, "pad": 1},
            )
        else:
            ax.set_axis_off()
    return _save(fig, out)


def final_states_figure(
    env: GoalEnv, goals: np.ndarray, episodes: Sequence[dict[str, np.ndarray]], out: Path
) -> Path:
    """The final-states figure of one achiever episode per goal (rows of `goals`)."""
    goal_images = [goal_image(env, g) for g in goals]
    final = [frame_image(env, ep, len(ep["action"]) - 1) for ep in episodes]
    return plot_final_states(
        goal_images, final, [bool(ep["success"].any()) for ep in episodes], out
    )


# ---------------------------------------------------------------------------------------- GIF
def episode_gif(
    env: GoalEnv, episode: dict[str, np.ndarray], out: Path, size: int = 256, fps: int = 10
) -> Path:
    """An episode as a GIF: each frame with the goal image beside it (white gap between)."""
    goal = _upscale(goal_image(env, episode["goal"]), size)
    frames = []
    for t in range(len(episode["action"])):
        frame = _upscale(frame_image(env, episode, t), size)
        gap = np.full((frame.shape[0], max(4, size // 32), 3), 255, np.uint8)
        frames.append(np.concatenate([frame, gap, goal], 1))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(out, np.stack(frames), extension=".gif", duration=1000 // fps, loop=0)
    return out


# ------------------------------------------------------------------------------------- memory
def replay_bytes_per_step(env: GoalEnv, goal_image: str | None = None, seed: int = 0) -> float:
    """`Replay.bytes_per_step()` of a random-action episode as the driver records it (the count
    is of array bytes, so one episode gives the value of any number of full-length ones).

    `goal_image`: None stores only the goal-space vector (per episode); "episode" adds the goal
    image once per episode (key ``goal_image``); "step" stores it with every step."""
    rng = np.random.default_rng(seed)
    goals = env.eval_goals()
    (ep,) = rollout(
        [env],
        None,
        [ACHIEVER_ONLY],
        lambda _i, _lat, _state: goals[rng.integers(len(goals))],
        seeds=[seed],
        rng=rng,
    )
    image = env.goal_observation(ep["goal"])
    if goal_image == "episode":
        ep["goal_image"] = image
    elif goal_image == "step":
        ep["step_goal_image"] = np.broadcast_to(image, (len(ep["action"]), *image.shape))
    elif goal_image is not None:
        raise ValueError(f"goal_image must be None, 'episode' or 'step', got {goal_image!r}")
    replay = Replay(10**9)
    replay.add(ep)
    return replay.bytes_per_step()


def plot_memory(values: dict[str, float], out: Path) -> Path:
    """Replay bytes per step of each variant, as horizontal bars (log scale)."""
    fig, ax = plt.subplots(figsize=(7, 0.5 * len(values) + 1.2))
    names = list(values)
    bars = ax.barh(names, [values[n] for n in names], color="tab:blue")
    ax.set_xscale("log")
    ax.invert_yaxis()
    for bar, name in zip(bars, names, strict=True):
        ax.text(
            bar.get_width(),
            bar.get_y() + bar.get_height() / 2,
            f" {values[name]:,.0f} B",
            va="center",
            fontsize=8,
        )
    ax.set_xlabel("replay bytes per env step")
    ax.set_xlim(right=max(values.values()) * 8)
    ax.set_title("replay memory per step (goal image per step vs once per episode)", fontsize=9)
    fig.tight_layout()
    return _save(fig, out)


def memory_values(run_replay: Path | None = None) -> dict[str, float]:
    """Bytes per step: state and pixel Point Maze (pixel with the goal image per episode and per
    step), plus the newest episode files of a run's replay directory when given."""
    from peg.envs.registry import make_env

    state, pixel = make_env("pointmaze"), make_env("pointmaze-pixel")
    values = {
        "state (x, y)": replay_bytes_per_step(state),
        "pixel, goal vector per episode": replay_bytes_per_step(pixel),
        "pixel, goal image per episode": replay_bytes_per_step(pixel, goal_image="episode"),
        "pixel, goal image per step": replay_bytes_per_step(pixel, goal_image="step"),
    }
    if run_replay is not None:
        eps = read_episodes(run_replay, last=10)
        steps = sum(len(ep["action"]) - 1 for ep in eps)
        if steps:
            values["this run's replay"] = sum(a.nbytes for ep in eps for a in ep.values()) / steps
    return values


# --------------------------------------------------------------------------------------- run
def make_figures(
    logdir: Path, context: int = 5, goal: int = 0, seed: int = 0, episode: int = -1
) -> dict[str, Any]:
    """Every figure of a run directory's latest checkpoint, into ``<logdir>/figures/``.

    `episode`: the replay episode of the open-loop figure (a file index, or -k: the k-th
    newest). `goal`: the evaluation goal of the GIF. Nothing else in the directory is
    written."""
    from peg.errors import RunDirError
    from peg.run.env_config import make_run_env
    from peg.run.evaluate import load_run

    logdir = Path(logdir)
    cfg, agent, state = load_run(logdir)
    torch.manual_seed(seed)
    out = logdir / "figures"
    env = make_run_env(cfg)
    goals = env.eval_goals()
    if not 0 <= goal < len(goals):
        raise RunDirError(f"goal must be in 0..{len(goals) - 1}, got {goal}")
    written: dict[str, Any] = {"env_steps": int(state["counters"]["env_steps"])}
    replay_dir = logdir / "replay"
    ep = read_episode(replay_dir, episode)
    if ep is None:
        raise RunDirError(f"{str(replay_dir)!r} has no readable episode {episode}")
    written["open_loop"] = str(open_loop_figure(agent, env, ep, out / "open_loop.png", context))
    envs = [env] + [make_run_env(cfg) for _ in range(len(goals) - 1)]
    episodes = goal_episodes(envs, agent, goals, np.random.default_rng(seed))
    written["final_states"] = str(
        final_states_figure(env, goals, episodes, out / "final_states.png")
    )
    written["success"] = [bool(ep["success"].any()) for ep in episodes]
    written["gif"] = str(episode_gif(env, episodes[goal], out / f"eval_goal_{goal}.gif"))
    written["memory"] = str(plot_memory(memory_values(replay_dir), out / "memory.png"))
    return written
