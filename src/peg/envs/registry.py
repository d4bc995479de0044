"""The registry of peg's environments.

Adding an environment takes one `EnvInfo` entry in `ENV_SPECS`; its module is imported only when
the environment is made, so optional heavy dependencies (MuJoCo, the NES emulator) are needed only
for the environments that use them.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Literal

from gymnasium.envs.registration import EnvSpec

from peg.envs.base import GoalEnv
from peg.envs.gym_adapter import PREFIX as GYM_PREFIX
from peg.errors import MissingExtraError, UnknownNameError


@dataclass(frozen=True)
class EnvInfo:
    """Static facts about a registered environment, known without importing it.

    ``entry_point`` is ``"module:Class"``; ``kwargs`` are passed to the class (overridable in
    `make_env`); ``extra`` names the pip extra the environment needs (None: core install).
    """

    name: str
    obs_kind: Literal["state", "image"]
    episode_length: int
    num_eval_goals: int
    description: str
    extra: str | None
    entry_point: str
    action_space: str
    kwargs: dict[str, Any] = field(default_factory=dict, hash=False)
    renders_goals: bool = True
    """Whether any goal-space vector can be shown as its goal observation (Mario cannot: it only
    has the frames of its stored goals)."""


_POINTMAZE_ACTIONS = "Box(-1.0, 1.0, (2,), float32)"
_STACK3_ACTIONS = "Box(-1.0, 1.0, (4,), float32)"

ENV_SPECS: dict[str, EnvInfo] = {
    info.name: info
    for info in (
        EnvInfo(
            name="pointmaze",
            obs_kind="state",
            episode_length=50,
            num_eval_goals=11,
            description="10x10 point maze, observation (x, y)",
            extra=None,
            entry_point="peg.envs.pointmaze:PointMazeEnv",
            action_space=_POINTMAZE_ACTIONS,
            kwargs={"pixel": False},
        ),
        EnvInfo(
            name="pointmaze-pixel",
            obs_kind="image",
            episode_length=50,
            num_eval_goals=11,
            description="10x10 point maze, 64x64 top-down images",
            extra=None,
            entry_point="peg.envs.pointmaze:PointMazeEnv",
            action_space=_POINTMAZE_ACTIONS,
            kwargs={"pixel": True},
        ),
        EnvInfo(
            name="walker",
            obs_kind="state",
            episode_length=150,
            num_eval_goals=4,
            description="dm_control planar walker, observation 9-d qpos, goals x = +-6, +-12 m",
            extra="mujoco",
            entry_point="peg.envs.walker:WalkerEnv",
            action_space="Box(-1.0, 1.0, (6,), float32)",
        ),
        EnvInfo(
            name="antmaze",
            obs_kind="state",
            episode_length=500,
            num_eval_goals=32,
            description="MuJoCo ant in a 5x6 maze of 2 m cells, observation 29-d qpos + qvel",
            extra="mujoco",
            entry_point="peg.envs.antmaze:AntMazeEnv",
            action_space="Box(-1.0, 1.0, (8,), float32)",
        ),
        EnvInfo(
            name="stack3",
            obs_kind="state",
            episode_length=150,
            num_eval_goals=15,
            description="3-Block Stack: gripper and three cubes, 14-d normalised state",
            extra="mujoco",
            entry_point="peg.envs.stack3:Stack3Env",
            action_space=_STACK3_ACTIONS,
            kwargs={"pixel": False},
        ),
        EnvInfo(
            name="stack3-pixel",
            obs_kind="image",
            episode_length=150,
            num_eval_goals=15,
            description="3-Block Stack, 64x64 front-camera images, success on the state",
            extra="mujoco",
            entry_point="peg.envs.stack3:Stack3Env",
            action_space=_STACK3_ACTIONS,
            kwargs={"pixel": True},
        ),
        EnvInfo(
            name="mario",
            obs_kind="image",
            episode_length=150,
            num_eval_goals=11,
            description="NES Super Mario Bros World 1-1, 64x64 frames, 7 buttons sets as argmax",
            extra="mario",
            entry_point="peg.envs.mario:MarioEnv",
            action_space="Box(-1.0, 1.0, (7,), float32)",
            renders_goals=False,
        ),
    )
}


def env_names() -> list[str]:
    """The registered environment names, in registration order."""
    return list(ENV_SPECS)


def env_info(name: str) -> EnvInfo:
    """The `EnvInfo` of ``name`` (for ``gym:ID``, from its gymnasium registration); raises
    `UnknownNameError` for an unregistered name."""
    if name.startswith(GYM_PREFIX):
        return _gym_info(name)
    try:
        return ENV_SPECS[name]
    except KeyError:
        choices = ", ".join(env_names())
        raise UnknownNameError(f"unknown env {name!r}; valid choices: {choices}") from None


def _gym_info(name: str) -> EnvInfo:
    from peg.envs import gym_adapter

    spec = gym_adapter.gym_spec(name)
    entry = spec.entry_point if isinstance(spec.entry_point, str) else ""
    return EnvInfo(
        name=name,
        obs_kind="state",
        episode_length=gym_adapter.episode_length(name),
        num_eval_goals=10,
        description=f"gymnasium goal env {spec.id}, adapted (peg.envs.gym_adapter)",
        extra="robotics" if entry.startswith("gymnasium_robotics") else None,
        entry_point="peg.envs.gym_adapter:GymGoalEnv",
        action_space="the env's, scaled to [-1, 1]",
        kwargs={"env_id": spec.id},
    )


def make_env(name: str, **kwargs: Any) -> GoalEnv:
    """Construct the environment ``name``; ``kwargs`` override the registered constructor
    arguments (e.g. ``render_mode="rgb_array"``)."""
    info = env_info(name)
    module_name, class_name = info.entry_point.split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        if info.extra is None:
            raise
        raise MissingExtraError(
            f"env {name!r} needs the {info.extra!r} extra: pip install 'peg[{info.extra}]' ({e})"
        ) from e
    merged = {**info.kwargs, **kwargs}
    env = getattr(module, class_name)(**merged)
    # A spec lets gymnasium tools (e.g. the env checker) re-create and identify the env.
    env.spec = EnvSpec(id=name, entry_point=info.entry_point, kwargs=merged)
    return env


def describe_envs() -> list[dict[str, Any]]:
    """One row per environment for listings: name, observation kind, action space, episode
    length, number of evaluation goals, description and required extra."""
    return [
        {
            "name": info.name,
            "obs_kind": info.obs_kind,
            "action_space": info.action_space,
            "episode_length": info.episode_length,
            "num_eval_goals": info.num_eval_goals,
            "description": info.description,
            "extra": info.extra,
        }
        for info in ENV_SPECS.values()
    ]
