"""Episode schedules: which policy acts when inside a training episode. Chosen by name."""

from __future__ import annotations

from dataclasses import dataclass

from peg.errors import UnknownNameError


@dataclass(frozen=True)
class EpisodePlan:
    """How one episode runs: who starts, and whether the achiever hands over to the explorer."""

    achiever_first: bool
    hand_over: bool


class Schedule:
    name = ""

    def plan(self, episode: int) -> EpisodePlan:
        raise NotImplementedError


class GoExplore(Schedule):
    """Achiever toward the picked goal until T_G or D's threshold, then the explorer."""

    name = "go-explore"

    def plan(self, episode: int) -> EpisodePlan:
        return EpisodePlan(achiever_first=True, hand_over=True)


class LEXA(Schedule):
    """Achiever-only episodes alternating 1:1 with explorer-only episodes."""

    name = "lexa"

    def plan(self, episode: int) -> EpisodePlan:
        return EpisodePlan(achiever_first=episode % 2 == 0, hand_over=False)


class Plan2Explore(Schedule):
    """Explorer-only episodes (the achiever still trains in imagination and is evaluated)."""

    name = "p2e"

    def plan(self, episode: int) -> EpisodePlan:
        return EpisodePlan(achiever_first=False, hand_over=False)


SCHEDULES: dict[str, type[Schedule]] = {s.name: s for s in (GoExplore, LEXA, Plan2Explore)}


def make_schedule(name: str) -> Schedule:
    if name not in SCHEDULES:
        raise UnknownNameError(f"unknown schedule {name!r}; valid choices: {', '.join(SCHEDULES)}")
    return SCHEDULES[name]()
