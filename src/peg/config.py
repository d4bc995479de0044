"""Typed configuration and named presets.

A run's config is built in order: dataclass defaults, then the environment preset (the paper's
values for that environment), then the budget presets named by ``--preset`` (``debug``, ``cpu``,
``paper``), then the command-line overrides. Every field is a command-line flag.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Literal

from peg.errors import ConfigError, UnknownNameError


@dataclass
class ModelConfig:
    """World model (RSSM with MLP or, for images, conv encoder and decoder)."""

    deter: int = 200
    """Size of the deterministic GRU state."""
    stoch: int = 50
    """Size of the continuous stochastic state."""
    hidden: int = 200
    """Hidden size of the RSSM's input and posterior/prior layers."""
    units: int = 400
    """Units of the encoder, decoder and embed-head MLPs."""
    layers: int = 3
    """Layers of the encoder, decoder and embed-head MLPs."""
    kl_balance: float = 0.8
    """Weight of the prior side of the balanced KL."""
    free_nats: float = 1.0
    """KL below this many nats is not penalised."""
    lr: float = 3e-4
    """World-model Adam learning rate."""
    eps: float = 1e-5
    """World-model Adam epsilon."""
    grad_clip: float = 100.0
    """World-model gradient-norm clip."""
    weight_decay: float = 1e-6
    """World-model weight decay, decoupled and independent of the learning rate: each step
    multiplies every parameter by (1 - weight_decay), as the original (1e-6)."""
    cnn_depth: int = 32
    """Image envs: channels d of the conv encoder (d, 2d, 4d, 8d) and decoder; embedding 32d."""
    normalise_state: bool = False
    """State envs: scale the encoder's input to [-1, 1] by the observation bounds. Off: the raw
    state, as the original (no normalising wrapper for Point Maze, whose (x, y) in [-0.5, 9.5]
    enters its encoder as it is). The decoder reconstructs the raw state either way."""


@dataclass
class BehaviorConfig:
    """Achiever, explorer, temporal distance and the disagreement ensemble."""

    units: int = 400
    """Units of actor, critic, temporal-distance and ensemble MLPs."""
    layers: int = 4
    """Layers of actor, critic, temporal-distance and ensemble MLPs."""
    horizon: int = 15
    """Imagination horizon for policy training."""
    imagine_starts: int = 0
    """Imagination starts per update, a random subset of the batch's posterior states
    (0 = every posterior state, as the original)."""
    discount: float = 0.99
    """Discount of the imagined returns."""
    lam: float = 0.95
    """Lambda of the lambda-returns."""
    actor_lr: float = 8e-5
    """Learning rate of both actors."""
    critic_lr: float = 8e-5
    """Learning rate of both critics."""
    actor_entropy: float = 1e-4
    """Entropy bonus of both actors."""
    slow_target_every: int = 100
    """Updates between copies of the critic into its slow target."""
    grad_clip: float = 100.0
    """Gradient-norm clip of the behaviour networks."""
    td_lr: float = 8e-5
    """Learning rate of the temporal-distance network D."""
    td_positives: int = 256
    """Positive pairs (i <= j within one imagined rollout) per D update."""
    td_negative_factor: float = 0.0
    """Negative pairs (different rollouts) per D update, as a fraction of the positives."""
    ensemble: int = 10
    """Heads of the Plan2Explore disagreement ensemble."""
    ensemble_lr: float = 3e-4
    """Learning rate of the disagreement ensemble."""
    weight_decay: float = 1e-6
    """Weight decay of both actors and critics, D and the ensemble, decoupled and independent
    of the learning rate: each step multiplies every parameter by (1 - weight_decay), as the
    original (1e-6)."""
    recompute_rollouts: bool = False
    """Keep only each imagined step's state for the backward pass and run the step again there
    (activation checkpointing): the same gradients with less memory, for one more rollout
    forward pass per update (docs/results/speed.md has the measured cost)."""


@dataclass
class GoExploreConfig:
    """When the achiever hands over to the explorer inside a Go-Explore episode."""

    goal_steps: int = 25
    """T_G: the explorer takes over once the achiever has acted more than T_G steps (T_G + 1
    steps at most, as the original's driver tests `goal_time > T_G` after each step)."""
    subgoal_threshold: float = 5.0
    """Hand over early once D says the goal is within this many steps."""


@dataclass
class PlannerConfig:
    """PEG goal search (CEM or MPPI over the goal space)."""

    kind: Literal["cem", "mppi"] = "cem"
    """Gaussian refit rule: CEM (elites) or MPPI (softmax weights)."""
    samples: int = 500
    """Candidate goals per iteration."""
    iterations: int = 5
    """Refits of the Gaussian per search."""
    horizon: int = 25
    """Steps of the imagined achiever rollout toward each candidate goal."""
    elite_fraction: float = 0.2
    """CEM: fraction of candidates refitted to."""
    mppi_gamma: float = 2.0
    """MPPI: softmax temperature on the fitness."""
    init_mean: tuple[float, ...] | None = (0.0, 0.0)
    """Initial Gaussian mean; None = the current observation."""
    init_std: float = 4.0
    """Initial Gaussian standard deviation (every goal dimension)."""
    search_low: tuple[float, ...] | None = None
    """Lower corner of the box candidates are clipped to; None = the env's goal bounds. The
    original's own box per env (configs.yaml `planner.goal_min`; Point Maze (0, 0))."""
    search_high: tuple[float, ...] | None = None
    """Upper corner of the candidate box; None = the env's goal bounds (the original's Point Maze:
    (10, 10), half a cell beyond the maze's 9.5 on the high side)."""
    research_every: int = 50
    """Episodes between goal searches; goals in between are samples of the stored Gaussian."""
    last_returns: int = 0
    """Fitness uses only the last N lambda-returns of the rollout (0 = all)."""


@dataclass
class NoveltyConfig:
    """Novelty-Search goal picker (paper section 4.2, Algorithm 1)."""

    buffer_size: int = 10_000
    full_policy: Literal["fifo", "reset"] = "fifo"
    candidates: int = 10
    """|X|: points drawn per generation."""
    neighbors: int = 5
    """k of the k-nearest-neighbour novelty score."""
    generations: int = 2
    scope_shrink: float = 0.5
    """Each generation's scope is this fraction of the previous one, centred on the best point."""
    add_reached: bool = False
    """Also add the state each training episode ended in (the state the agent actually reached) to
    the buffer."""
    descriptor: Literal["goal", "embedding"] = "goal"
    """Behaviour descriptor: the goal-space vector, or the encoder embedding of the goal
    observation (for pixel envs); the buffer stores descriptors."""


@dataclass
class DensityConfig:
    """MEGA and Skew-Fit: a Gaussian KDE over z-scored achieved goals from replay."""

    bandwidth: float = 0.1
    """Kernel bandwidth in z-scored units."""
    fit_states: int = 10_000
    """Replay states the KDE is fitted on."""
    candidates: int = 10_000
    """Replay states scored per pick (MEGA takes the least dense, Skew-Fit samples)."""
    refit_every: int = 50
    """Picks between refits of the KDE."""
    rtol: float = 0.0
    """Relative tolerance of the KDE evaluation (0 = exact, as the original; 1e-4 is about
    5x faster)."""


@dataclass
class ReplaySearchConfig:
    """Pixel PEG's goal search: replay states scored by the PEG fitness (paper section 4.1.1)."""

    candidates: int = 1_000
    """Replay states scored per pick."""
    top_k: int = 0
    """0: take the best; k > 0: sample among the k best in proportion to fitness (shifted to be
    positive)."""


@dataclass
class PointMazeConfig:
    """Point Maze (``pointmaze``, ``pointmaze-pixel``)."""

    layout: str | None = None
    """Maze layout file in the ASCII format of the shipped one (peg/data/pointmaze_layout.txt),
    any rectangular size: ``S`` the start cell, ``G`` the evaluation goal cells (without any, the
    cells farthest from the start). None: the shipped 10x10 maze."""


@dataclass
class GymConfig:
    """A gymnasium goal env (``--env gym:ID``), adapted by peg.envs.gym_adapter."""

    kwargs: tuple[str, ...] = ()
    """Extra ``gymnasium.make`` arguments as key=value (values read as YAML: 1, 0.5, true, a)."""
    eval_goals: int = 10
    """Evaluation goals: this many draws of the env's own goal distribution, fixed by the seed
    and written into the run's config.yaml (eval_goal_values)."""
    eval_goal_values: tuple[float, ...] | None = None
    """The evaluation goals, flattened (set when the run starts; None: draw them)."""
    goal_low: tuple[float, ...] | None = None
    """Goal-space bounds: the achieved_goal space's where finite, else measured by a
    random-action probe when the run starts (None: find them)."""
    goal_high: tuple[float, ...] | None = None
    """Upper goal-space bounds (as goal_low)."""
    state_low: tuple[float, ...] | None = None
    """Bounds of the agent's state vector (achieved_goal, then observation): the spaces' where
    finite, else measured (None: find them)."""
    state_high: tuple[float, ...] | None = None
    """Upper state bounds (as state_low)."""


@dataclass
class Config:
    """Everything a run needs. Every field is settable from the command line."""

    env: str = "pointmaze"
    """Environment name (see `peg envs`)."""
    preset: tuple[str, ...] = ("cpu",)
    """Budget presets applied in order after the environment preset: debug, cpu, paper."""
    logdir: str = "runs/pointmaze-peg"
    """Run directory; rerunning with the same logdir resumes."""
    method: str = "peg"
    """peg, novelty, mega, skewfit, lexa or p2e: sets picker and schedule together."""
    picker: str | None = None
    """Override the method's goal picker."""
    schedule: str | None = None
    """Override the method's episode schedule."""
    steps: int = 400_000
    """Environment steps to train for."""
    seed: int = 0
    """Seed of every random generator (torch, NumPy, environments, replay sampling)."""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """auto = CUDA when available, else CPU; cuda without a GPU is an error."""
    precision: Literal["auto", "fp32", "bf16"] = "auto"
    """auto = bf16 autocast where the hardware supports it, float32 otherwise."""
    compile: bool = False
    """torch.compile each behaviour's imagined rollout, rewards and actor loss as one graph; a
    graph that fails to compile runs eagerly. Off by default: compiling takes minutes at start-up
    and on resume (docs/results/speed.md has the measured gain)."""
    envs: int = 1
    """Environments collected in parallel (batched policy inference)."""
    prefill: int = 5_000
    """Random-action environment steps before training."""
    pretrain: int = 101
    """Updates right after prefill, each on one uniform batch (no recent batch): the original's
    first update (the one that builds its variables) and its 100 pretraining updates."""
    train_every: int = 5
    """Environment steps per update (an update = one uniform batch and one recent batch)."""
    batch: int = 45
    """Sequences per batch."""
    seq_len: int = 50
    """Steps per sequence."""
    recent_window: int = 0
    """Episodes the recent batch samples from (0 = all, i.e. a second uniform batch)."""
    recent_batch: bool = True
    """Train on an extra batch from the recent episodes each update."""
    replay_capacity: int = 2_000_000
    """Replay capacity in steps."""
    eval_every: int = 200
    """Training episodes between evaluations."""
    eval_episodes: int = 1
    """Episodes per evaluation goal."""
    checkpoint_every: int = 50
    """Training episodes between checkpoints."""
    log_every: int = 10
    """Training episodes between metric log events."""
    progress: bool = True
    """Show a progress bar."""
    max_faults: int = 10
    """Consecutive updates with a non-finite loss or gradient (skipped) before the run stops."""
    force_config: bool = False
    """Allow resuming a run directory whose saved config differs from this one."""
    model: ModelConfig = field(default_factory=ModelConfig)
    behavior: BehaviorConfig = field(default_factory=BehaviorConfig)
    go_explore: GoExploreConfig = field(default_factory=GoExploreConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    novelty: NoveltyConfig = field(default_factory=NoveltyConfig)
    density: DensityConfig = field(default_factory=DensityConfig)
    replay_search: ReplaySearchConfig = field(default_factory=ReplaySearchConfig)
    pointmaze: PointMazeConfig = field(default_factory=PointMazeConfig)
    gym: GymConfig = field(default_factory=GymConfig)


# Fields that may differ between the saved config and a resumed run without --force-config.
# `logdir`: a run directory that was moved or copied is still the same run.
RESUMABLE_CHANGES = frozenset(
    {
        "steps",
        "force_config",
        "progress",
        "device",
        "max_faults",
        "logdir",
        "compile",
        "behavior.recompute_rollouts",
    }
)

METHODS: dict[str, tuple[str, str]] = {
    "peg": ("peg", "go-explore"),
    "novelty": ("novelty", "go-explore"),
    "mega": ("mega", "go-explore"),
    "skewfit": ("skewfit", "go-explore"),
    "lexa": ("replay", "lexa"),
    "p2e": ("replay", "p2e"),
}

ENV_PRESETS: dict[str, dict[str, Any]] = {
    "pointmaze": {
        "behavior.actor_entropy": 1e-4,
        "behavior.td_negative_factor": 0.0,
        "go_explore.goal_steps": 25,
        "go_explore.subgoal_threshold": 5.0,
        "planner.kind": "cem",
        "planner.samples": 500,
        "planner.horizon": 25,
        "planner.init_mean": (0.0, 0.0),
        "planner.init_std": 4.0,
        "planner.search_low": (0.0, 0.0),
        "planner.search_high": (10.0, 10.0),
        "prefill": 2_500,  # the original's 50 random episodes (configs.yaml peg_point_maze)
        "recent_window": 0,
        "replay_capacity": 2_000_000,
        "eval_every": 200,
        "eval_episodes": 1,
    },
}
# Pixel Point Maze: the Point Maze values, the LEXA conv depth and the pixel-PEG fork's replay
# search (about 10,000 replay frames scored, goal sampled among the best 100 in proportion to
# fitness; used with --picker replay-search). Replay capacity 1e6 steps: the paper's whole pixel
# budget without eviction, 12.3 GB of 64x64x3 uint8 frames (2e6 would need 25 GB).
ENV_PRESETS["pointmaze-pixel"] = {
    **ENV_PRESETS["pointmaze"],
    "model.cnn_depth": 32,
    "replay_search.candidates": 10_000,
    "replay_search.top_k": 100,
    "replay_capacity": 1_000_000,
}

# Walker (PEG_FACTS sections 2, 3, 6): MPPI from a Gaussian at the current observation, the
# fitness on the last 10 lambda-returns, negatives for D, evaluation every 66 episodes with 10
# episodes per goal.
ENV_PRESETS["walker"] = {
    "behavior.actor_entropy": 1e-5,
    "behavior.td_negative_factor": 0.1,
    "behavior.discount": 0.99,
    "go_explore.goal_steps": 75,
    "go_explore.subgoal_threshold": 2.0,
    "planner.kind": "mppi",
    "planner.mppi_gamma": 2.0,
    "planner.samples": 500,
    "planner.iterations": 5,
    "planner.horizon": 75,
    "planner.init_mean": None,
    "planner.init_std": 5.0,
    "planner.last_returns": 10,
    "recent_window": 666,
    "replay_capacity": 2_000_000,
    "eval_every": 66,
    "eval_episodes": 10,
}

# Mario (PEG_FACTS sections 5, 8): the original's LEXA conv depth 16, 3 ensemble heads, replay
# capacity 1e5 steps, batches of 16 x 50. The pixel-PEG fork's goal picker is replay search: pass
# --picker replay-search (the method stays peg).
ENV_PRESETS["mario"] = {
    "model.cnn_depth": 16,
    "behavior.ensemble": 3,
    "replay_capacity": 100_000,
    "batch": 16,
    "seq_len": 50,
    # The goal space is (x, y, world, stage); the PEG planner (unused with replay search) starts
    # at the current observation.
    "planner.init_mean": None,
}

# Ant Maze (PEG_FACTS sections 1-3, 6): MPPI from a Gaussian at the standing pose at the start
# (0, 0), heading 0, zero velocity (peg.envs.antmaze.standing_pose(0, 0, 0)), std 10; discount
# 0.996; evaluation every 40 episodes with 10 episodes per goal.
ENV_PRESETS["antmaze"] = {
    "behavior.actor_entropy": 1e-5,
    "behavior.td_negative_factor": 0.1,
    "behavior.discount": 0.996,
    "go_explore.goal_steps": 150,
    "go_explore.subgoal_threshold": 2.0,
    "planner.kind": "mppi",
    "planner.mppi_gamma": 2.0,
    "planner.samples": 500,
    "planner.iterations": 5,
    "planner.horizon": 150,
    # xyz and orientation quaternion, the 8 joints, 14 zero velocities.
    "planner.init_mean": (0.0, 0.0, 0.55, 1.0, 0.0, 0.0, 0.0)
    + (0.0, 1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 1.0)
    + (0.0,) * 14,
    "planner.init_std": 10.0,
    "planner.last_returns": 10,
    "recent_window": 200,
    "replay_capacity": 2_000_000,
    "eval_every": 40,
    "eval_episodes": 10,
}

# 3-Block Stack (PEG_FACTS sections 1-3, 6): MPPI gamma 10 with 2000 samples x 5 iterations and
# horizon 50 from a Gaussian at the current observation with std 0.5 (normalised units), the
# fitness on the last 10 lambda-returns, a recent window of 2000 episodes, replay 1e7 steps,
# evaluation every 133 episodes with 10 episodes per goal.
ENV_PRESETS["stack3"] = {
    "behavior.actor_entropy": 1e-5,
    "behavior.td_negative_factor": 0.1,
    "behavior.discount": 0.99,
    "go_explore.goal_steps": 75,
    "go_explore.subgoal_threshold": 1.0,
    "planner.kind": "mppi",
    "planner.mppi_gamma": 10.0,
    "planner.samples": 2000,
    "planner.iterations": 5,
    "planner.horizon": 50,
    "planner.init_mean": None,
    "planner.init_std": 0.5,
    "planner.last_returns": 10,
    "recent_window": 2000,
    "replay_capacity": 10_000_000,
    "eval_every": 133,
    "eval_episodes": 10,
}
# Pixel 3-Block Stack: the same values, the LEXA conv depth and the pixel-PEG fork's replay search
# (as pointmaze-pixel; used with --picker replay-search). Replay capacity 1e6 steps (12.3 GB of
# 64x64x3 frames; 1e7 would need 123 GB).
ENV_PRESETS["stack3-pixel"] = {
    **ENV_PRESETS["stack3"],
    "model.cnn_depth": 32,
    "replay_search.candidates": 10_000,
    "replay_search.top_k": 100,
    "replay_capacity": 1_000_000,
}

POINTMAZE_ENVS = ("pointmaze", "pointmaze-pixel")

# Budget-preset fields that size the conv networks. They apply to image environments only: a
# state environment keeps their defaults, so pixel sizes in a preset never change a state run's
# config (nor its resume check).
CNN_FIELDS = ("model.cnn_depth",)

BUDGET_PRESETS: dict[str, dict[str, Any]] = {
    # The original's sizes and schedule (PEG_FACTS sections 1-3).
    "paper": {},
    # Chosen by measurement on a 2-core CPU (docs/results/pointmaze.md, "Preset study"): real PEG,
    # smaller nets and batches, the same algorithm. MLPs of 128 units and 200 imagination starts
    # (issue 24) cost 0.105 CPU s per env step against 0.346 at 200 units and 400 starts, and
    # explored and reached more at 25,000 env steps than the other cut tried (1 seed each).
    "cpu": {
        "model.deter": 128,
        "model.stoch": 32,
        "model.hidden": 128,
        "model.units": 128,
        "behavior.units": 128,
        "behavior.layers": 3,
        "behavior.ensemble": 5,
        "behavior.imagine_starts": 200,
        # At these sizes bf16 autocast is slower than fp32 on a CPU with AMX (0.42 vs 0.36 s per
        # update, Sapphire Rapids); fp32-only CPUs run fp32 anyway.
        "precision": "fp32",
        # Without negatives D collapsed toward 0 on real sequences in a cpu run (D x 15 = 0.5
        # steps at a 15-step gap after 6k env steps) and the achiever chased its negative
        # outputs; the original's value for the other environments fixes that.
        "behavior.td_negative_factor": 0.1,
        "batch": 16,
        "seq_len": 50,
        # The paper's update frequency (without its second, recent batch). One update per 10
        # env steps learned far less per wall-clock hour in a seed-0 comparison (pointmaze.md).
        "train_every": 5,
        "recent_batch": False,
        "envs": 4,
        "prefill": 2_500,
        "planner.samples": 300,
        "eval_every": 100,
        # Image environments only (CNN_FIELDS).
        "model.cnn_depth": 16,
    },
    # Tiny sizes for tests: seconds, not minutes. Still the whole algorithm.
    "debug": {
        "model.deter": 16,
        "model.stoch": 8,
        "model.hidden": 16,
        "model.units": 32,
        "model.layers": 2,
        "behavior.units": 32,
        "behavior.layers": 2,
        "behavior.horizon": 5,
        "behavior.ensemble": 3,
        "behavior.td_positives": 32,
        "batch": 4,
        "seq_len": 10,
        "train_every": 25,
        "envs": 2,
        "prefill": 200,
        "pretrain": 3,
        "steps": 600,
        "planner.samples": 20,
        "planner.iterations": 2,
        "planner.horizon": 5,
        "planner.research_every": 3,
        "novelty.buffer_size": 50,
        "density.fit_states": 200,
        "density.candidates": 200,
        "density.refit_every": 3,
        "replay_search.candidates": 20,
        "eval_every": 6,
        # One episode per goal even where the environment preset asks for more (walker: 10).
        "eval_episodes": 1,
        "checkpoint_every": 2,
        "log_every": 2,
        # Image environments only (CNN_FIELDS).
        "model.cnn_depth": 4,
    },
}


def _set_field(cfg: Any, dotted: str, value: Any) -> None:
    *parents, name = dotted.split(".")
    target = cfg
    for part in parents:
        target = getattr(target, part)
    if name not in {f.name for f in dataclasses.fields(target)}:
        raise ConfigError(f"unknown config field {dotted!r}")
    setattr(target, name, value)


def pointmaze_layout_preset(layout: str | None) -> dict[str, Any]:
    """The Point Maze preset's planner values for a layout file: the initial Gaussian at the
    start cell with std 0.4 per cell of the larger side, the search box from (0, 0) to (width,
    height). For the shipped layout these are the preset's own values (the original's)."""
    from peg.envs.pointmaze import load_layout

    maze = load_layout(layout)
    return {
        "planner.init_mean": tuple(float(c) for c in maze.start_cell),
        "planner.init_std": 0.4 * max(maze.width, maze.height),
        "planner.search_low": (0.0, 0.0),
        "planner.search_high": (float(maze.width), float(maze.height)),
    }


def base_config(env: str, presets: tuple[str, ...], layout: str | None = None) -> Config:
    """Defaults, then the environment preset (for Point Maze with a `layout` file, its planner
    values follow the layout), then the budget presets in order."""
    from peg.envs.registry import env_info

    images = env_info(env).obs_kind == "image"
    cfg = Config(env=env, preset=tuple(presets))
    preset = dict(ENV_PRESETS.get(env, {}))
    if layout is not None and env in POINTMAZE_ENVS:
        preset.update(pointmaze_layout_preset(layout))
        cfg.pointmaze.layout = layout
    for key, value in preset.items():
        _set_field(cfg, key, value)
    for name in presets:
        if name not in BUDGET_PRESETS:
            raise UnknownNameError(
                f"unknown preset {name!r}; valid choices: {', '.join(BUDGET_PRESETS)}"
            )
        for key, value in BUDGET_PRESETS[name].items():
            if key in CNN_FIELDS and not images:
                continue
            _set_field(cfg, key, value)
    cfg.logdir = f"runs/{env}-{cfg.method}"
    return cfg


def picker_and_schedule(cfg: Config) -> tuple[str, str]:
    """The goal picker and episode schedule a config asks for (method, then overrides)."""
    if cfg.method not in METHODS:
        raise UnknownNameError(
            f"unknown method {cfg.method!r}; valid choices: {', '.join(METHODS)}"
        )
    picker, schedule = METHODS[cfg.method]
    return cfg.picker or picker, cfg.schedule or schedule


def _check_finite(section: Any, prefix: str = "") -> None:
    """Every float field, and every value of a float tuple, must be a finite number."""
    for f in dataclasses.fields(section):
        value, name = getattr(section, f.name), prefix + f.name
        if dataclasses.is_dataclass(value):
            _check_finite(value, f"{name}.")
            continue
        values = value if isinstance(value, tuple) else (value,)
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            raise ConfigError(f"{name} must be a finite number, got {value}")


def validate(cfg: Config) -> None:
    """Reject values no run can use, with one line naming the value and what is allowed."""
    _check_finite(cfg)
    positive = {
        "steps": cfg.steps,
        "envs": cfg.envs,
        "batch": cfg.batch,
        "seq_len": cfg.seq_len,
        "train_every": cfg.train_every,
        "replay_capacity": cfg.replay_capacity,
        "eval_every": cfg.eval_every,
        "eval_episodes": cfg.eval_episodes,
        "checkpoint_every": cfg.checkpoint_every,
        "log_every": cfg.log_every,
        "max_faults": cfg.max_faults,
        "model.deter": cfg.model.deter,
        "model.stoch": cfg.model.stoch,
        "model.hidden": cfg.model.hidden,
        "model.units": cfg.model.units,
        "model.cnn_depth": cfg.model.cnn_depth,
        "behavior.units": cfg.behavior.units,
        "behavior.horizon": cfg.behavior.horizon,
        "behavior.ensemble": cfg.behavior.ensemble,
        "behavior.slow_target_every": cfg.behavior.slow_target_every,
        "behavior.td_positives": cfg.behavior.td_positives,
        "planner.samples": cfg.planner.samples,
        "planner.iterations": cfg.planner.iterations,
        "planner.horizon": cfg.planner.horizon,
        "planner.research_every": cfg.planner.research_every,
        "novelty.buffer_size": cfg.novelty.buffer_size,
        "novelty.candidates": cfg.novelty.candidates,
        "novelty.neighbors": cfg.novelty.neighbors,
        "novelty.generations": cfg.novelty.generations,
        "density.fit_states": cfg.density.fit_states,
        "density.candidates": cfg.density.candidates,
        "density.refit_every": cfg.density.refit_every,
        "replay_search.candidates": cfg.replay_search.candidates,
    }
    for name, value in positive.items():
        if value <= 0:
            raise ConfigError(f"{name} must be a positive integer, got {value}")
    if cfg.behavior.horizon < 2:
        raise ConfigError(
            f"behavior.horizon must be at least 2 (the actors learn from the returns of "
            f"states 1..horizon-1), got {cfg.behavior.horizon}"
        )
    for name, value in {
        "prefill": cfg.prefill,
        "pretrain": cfg.pretrain,
        "replay_search.top_k": cfg.replay_search.top_k,
        "density.rtol": cfg.density.rtol,
        "recent_window": cfg.recent_window,
        "model.layers": cfg.model.layers,
        "model.free_nats": cfg.model.free_nats,
        "behavior.layers": cfg.behavior.layers,
        "behavior.imagine_starts": cfg.behavior.imagine_starts,
        "behavior.td_negative_factor": cfg.behavior.td_negative_factor,
        "behavior.actor_entropy": cfg.behavior.actor_entropy,
        "go_explore.goal_steps": cfg.go_explore.goal_steps,
        "go_explore.subgoal_threshold": cfg.go_explore.subgoal_threshold,
        "planner.last_returns": cfg.planner.last_returns,
    }.items():
        if value < 0:
            raise ConfigError(f"{name} must be >= 0, got {value}")
    for name, value in {
        "model.lr": cfg.model.lr,
        "model.eps": cfg.model.eps,
        "model.grad_clip": cfg.model.grad_clip,
        "behavior.actor_lr": cfg.behavior.actor_lr,
        "behavior.critic_lr": cfg.behavior.critic_lr,
        "behavior.td_lr": cfg.behavior.td_lr,
        "behavior.ensemble_lr": cfg.behavior.ensemble_lr,
        "behavior.grad_clip": cfg.behavior.grad_clip,
        "planner.init_std": cfg.planner.init_std,
        "planner.mppi_gamma": cfg.planner.mppi_gamma,
    }.items():
        if not value > 0:
            raise ConfigError(f"{name} must be > 0, got {value}")
    if not 0 <= cfg.seed < 2**32:
        raise ConfigError(f"seed must be in [0, 2**32), got {cfg.seed}")
    if not cfg.logdir.strip():
        raise ConfigError("logdir must not be empty")
    _check_env_sections(cfg)
    _check_seq_len(cfg)
    if cfg.density.bandwidth <= 0:
        raise ConfigError(f"density.bandwidth must be > 0, got {cfg.density.bandwidth}")
    if cfg.behavior.ensemble < 2:
        raise ConfigError(f"behavior.ensemble needs at least 2 heads, got {cfg.behavior.ensemble}")
    for name, value in {
        "behavior.discount": cfg.behavior.discount,
        "behavior.lam": cfg.behavior.lam,
        "model.kl_balance": cfg.model.kl_balance,
        "planner.elite_fraction": cfg.planner.elite_fraction,
        "novelty.scope_shrink": cfg.novelty.scope_shrink,
    }.items():
        if not 0.0 < value <= 1.0:
            raise ConfigError(f"{name} must be in (0, 1], got {value}")
    for name, value in {
        "model.weight_decay": cfg.model.weight_decay,
        "behavior.weight_decay": cfg.behavior.weight_decay,
    }.items():
        if not 0.0 <= value < 1.0:
            raise ConfigError(f"{name} must be in [0, 1), got {value}")
    if cfg.novelty.neighbors > cfg.novelty.buffer_size:
        raise ConfigError(
            f"novelty.neighbors ({cfg.novelty.neighbors}) must not exceed "
            f"novelty.buffer_size ({cfg.novelty.buffer_size})"
        )
    _check_picker_fits_env(cfg)


def _check_env_sections(cfg: Config) -> None:
    """The pointmaze and gym sections apply to their own envs only."""
    if cfg.pointmaze.layout is not None and cfg.env not in POINTMAZE_ENVS:
        raise ConfigError(
            f"pointmaze.layout applies to {', '.join(POINTMAZE_ENVS)} only, not {cfg.env!r}"
        )
    if cfg.gym.kwargs and not cfg.env.startswith("gym:"):
        raise ConfigError(f"gym.kwargs applies to gym:ID envs only, not {cfg.env!r}")
    if cfg.gym.eval_goals <= 0:
        raise ConfigError(f"gym.eval_goals must be a positive integer, got {cfg.gym.eval_goals}")
    for item in cfg.gym.kwargs:
        if "=" not in item or not item.split("=", 1)[0]:
            raise ConfigError(f"gym.kwargs entry {item!r} is not key=value")


def _check_picker_fits_env(cfg: Config) -> None:
    """An environment that cannot render an arbitrary goal vector (Mario) needs goals that are
    stored replay steps; a vector picker's goal would be shown as the nearest evaluation goal."""
    from peg.envs.registry import env_info
    from peg.goals.registry import FRAME_PICKERS

    picker, _ = picker_and_schedule(cfg)
    if not env_info(cfg.env).renders_goals and picker not in FRAME_PICKERS:
        raise ConfigError(
            f"picker {picker!r} proposes goal vectors, which {cfg.env!r} cannot render; "
            f"valid choices there: {', '.join(FRAME_PICKERS)} (e.g. --picker replay-search)"
        )


def _check_seq_len(cfg: Config) -> None:
    """A training sequence needs one transition and must fit inside one episode."""
    from peg.envs.registry import env_info

    if cfg.seq_len < 2:
        raise ConfigError(f"seq_len must be >= 2 (one transition), got {cfg.seq_len}")
    length = env_info(cfg.env).episode_length
    if cfg.env.startswith("gym:"):
        from peg.envs.gym_adapter import episode_length
        from peg.run.env_config import gym_make_kwargs

        length = episode_length(cfg.env, gym_make_kwargs(cfg))  # --gym.kwargs max_episode_steps
    rows = length + 1
    if cfg.seq_len > rows:
        raise ConfigError(
            f"seq_len {cfg.seq_len} can never be sampled: episodes of {cfg.env!r} have "
            f"{rows} rows (episode length {rows - 1} + 1)"
        )


def to_dict(cfg: Config) -> dict[str, Any]:
    """A plain nested dict (tuples as lists) for YAML."""

    def plain(value: Any) -> Any:
        if isinstance(value, tuple | list):
            return [plain(v) for v in value]
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        return value

    return plain(dataclasses.asdict(cfg))


def _type_ok(hint: Any, value: Any) -> bool:
    """Whether a YAML value fits a field's annotation (ints are accepted for floats)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is Literal:
        return value in args
    if origin in (typing.Union, types.UnionType):
        return any(_type_ok(h, value) for h in args)
    if hint is type(None):
        return value is None
    if origin is tuple:
        return isinstance(value, list | tuple) and all(_type_ok(args[0], v) for v in value)
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    return True


def _allows_tuple(hint: Any) -> bool:
    """Whether a field's annotation is a tuple or an optional tuple (YAML gives lists)."""
    if typing.get_origin(hint) is tuple:
        return True
    return any(typing.get_origin(h) is tuple for h in typing.get_args(hint))


def from_dict(data: dict[str, Any]) -> Config:
    """Rebuild a Config from `to_dict` output; unknown or mistyped fields raise ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError(f"config must be a mapping, got {type(data).__name__}")

    def build(cls: type, values: dict[str, Any], prefix: str) -> Any:
        if not isinstance(values, dict):
            raise ConfigError(f"config section {prefix or 'root'!r} must be a mapping")
        known = {f.name: f for f in dataclasses.fields(cls)}
        unknown = set(values) - set(known)
        if unknown:
            raise ConfigError(f"unknown config field {prefix + sorted(unknown)[0]!r}")
        kwargs = {}
        default = cls()
        hints = typing.get_type_hints(cls)
        for name, value in values.items():
            current = getattr(default, name)
            if dataclasses.is_dataclass(current):
                kwargs[name] = build(type(current), value, f"{prefix}{name}.")
                continue
            if not _type_ok(hints[name], value):
                shown = repr(value) if len(repr(value)) <= 60 else repr(value)[:57] + "..."
                hint = hints[name]
                expected = getattr(hint, "__name__", None) if isinstance(hint, type) else None
                expected = expected or str(hint).replace("typing.", "")
                raise ConfigError(f"config field {prefix + name!r} is {shown}, expected {expected}")
            listed = isinstance(value, list) and _allows_tuple(hints[name])
            if isinstance(current, tuple) or listed:
                kwargs[name] = tuple(value) if isinstance(value, list) else value
            else:
                kwargs[name] = value
        return cls(**kwargs)

    return build(Config, data, "")


def diff(a: Config, b: Config) -> dict[str, tuple[Any, Any]]:
    """Fields whose values differ, as {dotted name: (a, b)}."""

    def flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
        out = {}
        for k, v in d.items():
            if isinstance(v, dict):
                out.update(flat(v, f"{prefix}{k}."))
            else:
                out[prefix + k] = v
        return out

    fa, fb = flat(to_dict(a)), flat(to_dict(b))
    return {k: (fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)}
