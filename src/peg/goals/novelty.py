"""Novelty-Search goal picker (paper section 4.2, Algorithm 1).

Each pick runs a short evolutionary search: every generation draws |X| points uniformly in the
generation scope (a box; the first is the whole goal space), scores them by novelty against a
buffer of earlier goals and keeps the best; the next scope is a smaller box centred on that best
point. The best point of the last generation is the goal, and it joins the buffer.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from peg.config import NoveltyConfig
from peg.goals.base import GoalPicker, PickContext
from peg.goals.candidates import goal_embeddings

# Brute force is faster for small buffers (for 2-D goals the measured crossover is near 1,500)
# and in high dimensions, where k-d trees degrade (encoder embeddings).
_TREE_MIN_SIZE = 1500
_TREE_MAX_DIM = 16


def _closest(points: np.ndarray, others: np.ndarray, k: int) -> np.ndarray:
    """The k rows of `others` (M, D) nearest to each of `points` (N, D), as (N, k, D)."""
    if k >= len(others):
        return np.broadcast_to(others, (len(points), *others.shape))
    # |p|^2 is constant per row, so it does not change the ranking.
    sq = (others**2).sum(1)[None, :] - 2.0 * points @ others.T
    return others[np.argpartition(sq, k - 1, axis=1)[:, :k]]


class DescriptorBuffer:
    """Ring buffer of behaviour descriptors with exact k-nearest-neighbour search.

    Large buffers of low-dimensional descriptors are indexed by a k-d tree built over a snapshot;
    descriptors added since the snapshot are searched by brute force, and tree rows they
    overwrote (FIFO) are skipped. Rebuilding only every sqrt(size) additions keeps a pick under a
    millisecond at 100,000 descriptors, where a rebuild takes tens of milliseconds.
    """

    def __init__(self, capacity: int, full_policy: str) -> None:
        self.capacity = capacity
        self.full_policy = full_policy
        self.data: np.ndarray | None = None
        self.added = 0
        """Descriptors added since the last reset; descriptor n lives in slot n % capacity."""
        self._tree: cKDTree | None = None
        self._tree_added = 0
        self._stale = np.zeros(0, bool)
        self._num_stale = 0

    def __len__(self) -> int:
        return min(self.added, self.capacity)

    def clear(self) -> None:
        self.added = 0
        self._tree = None

    def add(self, descriptor: np.ndarray) -> None:
        """Append one descriptor; when full, `fifo` drops the oldest, `reset` empties first."""
        descriptor = np.asarray(descriptor, np.float64)
        if len(self) == self.capacity and self.full_policy == "reset":
            self.clear()
        if self.data is None:
            self.data = np.empty((self.capacity, descriptor.shape[0]))
        slot = self.added % self.capacity
        self.data[slot] = descriptor
        if self._tree is not None and slot < self._tree.n:
            self._stale[slot] = True
            self._num_stale += 1
        self.added += 1

    def items(self) -> np.ndarray:
        """The stored descriptors (n, D), oldest first."""
        if self.data is None:
            return np.zeros((0, 0))
        if self.added <= self.capacity:
            return self.data[: self.added].copy()
        return np.roll(self.data, -(self.added % self.capacity), axis=0)

    def candidates(self, points: np.ndarray, k: int) -> np.ndarray:
        """Descriptors (N, m, D), m >= k, among which are each point's k nearest (k <= len)."""
        assert self.data is not None
        tree = self._index()
        if tree is None:
            return _closest(points, self.data[: len(self)], k)
        parts = []
        k_tree = min(k, tree.n - self._num_stale)
        if k_tree > 0:
            parts.append(self._tree_nearest(points, k_tree))
        fresh = self.data[np.arange(self._tree_added, self.added) % self.capacity]
        if len(fresh):
            parts.append(_closest(points, fresh, min(k, len(fresh))))
        return np.concatenate(parts, axis=1)

    def _index(self) -> cKDTree | None:
        """The k-d tree (rebuilt when enough descriptors arrived since), or None for brute force."""
        assert self.data is not None
        n = len(self)
        if n < _TREE_MIN_SIZE or self.data.shape[1] > _TREE_MAX_DIM:
            return None
        # sqrt(n) balances the O(n log n) rebuild against brute force over the new descriptors.
        if self._tree is None or self.added - self._tree_added > math.isqrt(n):
            self._tree = cKDTree(self.data[:n], copy_data=True, balanced_tree=False)
            self._tree_added = self.added
            self._stale = np.zeros(n, bool)
            self._num_stale = 0
        return self._tree

    def _tree_nearest(self, points: np.ndarray, k: int) -> np.ndarray:
        """Each point's k nearest live tree rows (N, k, D), querying deeper past stale rows."""
        tree = self._tree
        assert tree is not None
        _, idx = tree.query(points, k=k)
        idx = idx.reshape(len(points), k)
        rows, depth = np.flatnonzero(self._stale[idx].any(1)), k
        while len(rows):
            depth = min(4 * depth, tree.n)
            _, deeper = tree.query(points[rows], k=depth)
            deeper = deeper.reshape(len(rows), depth)
            live = ~self._stale[deeper]
            done = live.sum(1) >= k
            # A stable sort moves each row's live neighbours to the front, nearest first.
            first = np.argsort(~live[done], axis=1, kind="stable")[:, :k]
            idx[rows[done]] = np.take_along_axis(deeper[done], first, axis=1)
            rows = rows[~done]
        return tree.data[idx]


def novelty_scores(points: np.ndarray, buffer: np.ndarray | DescriptorBuffer, k: int) -> np.ndarray:
    """Novelty (N,) of `points` (N, D): the mean Euclidean distance to the k nearest neighbours
    in `buffer` ((M, D) array or DescriptorBuffer, M >= 1), k capped at M (paper eq. in 4.2)."""
    if len(buffer) == 0:
        raise ValueError("novelty needs a non-empty buffer")
    points = np.asarray(points, np.float64)
    k = min(k, len(buffer))
    if isinstance(buffer, DescriptorBuffer):
        near = buffer.candidates(points, k)
    else:
        near = _closest(points, np.asarray(buffer, np.float64), k)
    # Exact distances of the candidates, so the score does not depend on how they were found.
    dist = np.sqrt(((points[:, None, :] - near) ** 2).sum(-1))
    return np.sort(dist, axis=1)[:, :k].mean(1)


class Generation(NamedTuple):
    """One generation of a pick: its scope (a box in goal space) and its best point."""

    low: np.ndarray
    high: np.ndarray
    best: np.ndarray
    score: float


class NoveltyPicker(GoalPicker):
    """Algorithm 1: an evolutionary search for the goal most novel against a buffer of goals.

    The behaviour descriptor is the goal-space vector (``descriptor="goal"``) or the agent's
    encoder embedding of the goal observation (``"embedding"``, for pixel envs); the buffer stores
    descriptors. With ``add_reached`` the final state of every observed episode also joins the
    buffer (only the final one: all states would flood it); it is added at the next pick, which
    has the agent needed to embed it.
    """

    name = "novelty"

    def __init__(self, cfg: Any, env: Any) -> None:
        super().__init__(cfg, env)
        self.novelty: NoveltyConfig = cfg.novelty
        self.buffer = DescriptorBuffer(self.novelty.buffer_size, self.novelty.full_policy)
        self.reached: list[np.ndarray] = []
        """Final states of observed episodes not yet added to the buffer."""
        self.last_generations: list[Generation] = []
        """The generations of the last pick (empty for a cold start); not checkpointed."""

    def describe(self, goals: np.ndarray, ctx: PickContext) -> np.ndarray:
        """Behaviour descriptors (N, D) of goal-space vectors (N, G)."""
        if self.novelty.descriptor == "embedding":
            return goal_embeddings(ctx, goals).cpu().numpy().astype(np.float64)
        return np.asarray(goals, np.float64)

    def pick(self, ctx: PickContext) -> np.ndarray:
        if self.reached:
            goals = np.stack([ctx.env.state_to_goal(s) for s in self.reached])
            for d in self.describe(goals, ctx):
                self.buffer.add(d)
            self.reached = []
        self.last_generations = []
        if len(self.buffer) == 0:
            goal = ctx.rng.uniform(self.low, self.high).astype(np.float32)
            descriptor = self.describe(goal[None], ctx)[0]
        else:
            goal, descriptor = self.evolve(ctx)
        self.buffer.add(descriptor)
        return goal

    def evolve(self, ctx: PickContext) -> tuple[np.ndarray, np.ndarray]:
        """Lines 5-10 of Algorithm 1; returns the last generation's best point and descriptor.

        Generation g's scope has the goal space's side lengths times scope_shrink**(g-1), centred
        on the previous best and clipped to the goal bounds (clipping does not compound).
        """
        cfg = self.novelty
        low, high = self.low.astype(np.float64), self.high.astype(np.float64)
        extent = high - low
        for g in range(cfg.generations):
            points = ctx.rng.uniform(low, high, (cfg.candidates, len(low))).astype(np.float32)
            descriptors = self.describe(points, ctx)
            scores = novelty_scores(descriptors, self.buffer, cfg.neighbors)
            top = int(np.argmax(scores))
            best = points[top]
            self.last_generations.append(Generation(low, high, best, float(scores[top])))
            half = extent * cfg.scope_shrink ** (g + 1) / 2
            low = np.maximum(best - half, self.low)
            high = np.minimum(best + half, self.high)
        return best, descriptors[top]

    def observe(self, episode: dict[str, np.ndarray]) -> None:
        if self.novelty.add_reached:
            self.reached.append(np.array(episode["state"][-1], np.float32))

    def state_dict(self) -> dict[str, Any]:
        return {"buffer": self.buffer.items(), "reached": [r.copy() for r in self.reached]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.buffer = DescriptorBuffer(self.novelty.buffer_size, self.novelty.full_policy)
        for d in state["buffer"]:
            self.buffer.add(d)
        self.reached = [np.asarray(r, np.float32) for r in state["reached"]]
