"""Novelty-Search picker: the score by hand, exact neighbours, scopes, buffer policies, resume."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from peg.goals.novelty import DescriptorBuffer, NoveltyPicker, novelty_scores
from peg.goals.registry import make_picker

BUFFER = np.array([[0.0, 1.0], [3.0, 4.0], [6.0, 8.0]])
POINTS = np.array([[0.0, 0.0], [3.0, 0.0]])


def naive_scores(points, buffer, k):
    dist = np.linalg.norm(points[:, None] - buffer[None], axis=-1)
    return np.sort(dist, axis=1)[:, :k].mean(1)


@pytest.mark.parametrize("as_buffer", [False, True])
def test_novelty_score_by_hand(as_buffer):
    buffer = BUFFER
    if as_buffer:
        buffer = DescriptorBuffer(10, "fifo")
        for row in BUFFER:
            buffer.add(row)
    # (0, 0) is 1, 5 and 10 away; (3, 0) is sqrt(10), 4 and sqrt(73) away.
    np.testing.assert_allclose(novelty_scores(POINTS, buffer, 1), [1.0, np.sqrt(10)])
    np.testing.assert_allclose(novelty_scores(POINTS, buffer, 2), [3.0, (np.sqrt(10) + 4) / 2])
    # k is capped at the buffer size.
    np.testing.assert_allclose(
        novelty_scores(POINTS, buffer, 7), [16 / 3, (np.sqrt(10) + 4 + np.sqrt(73)) / 3]
    )


def test_novelty_needs_a_buffer():
    with pytest.raises(ValueError, match="non-empty"):
        novelty_scores(POINTS, np.zeros((0, 2)), 3)


def test_tree_skips_overwritten_rows_exactly():
    """The incremental k-d tree gives the brute-force answer after FIFO overwrote its rows."""
    rng = np.random.default_rng(0)
    buffer = DescriptorBuffer(2000, "fifo")  # large enough for the tree
    # The 40 oldest sit right at (5, 5): once overwritten, a query there must look 4k and 16k deep.
    added = [
        *rng.normal(5.0, 0.001, (40, 2)),
        *rng.normal(1.0, 0.05, (1460, 2)),
        *rng.uniform(-0.5, 9.5, (500, 2)),
    ]
    for row in added:
        buffer.add(row)
    queries = np.vstack([[5.0, 5.0], rng.normal(1.0, 0.05, (5, 2)), rng.uniform(-0.5, 9.5, (5, 2))])
    np.testing.assert_allclose(
        novelty_scores(queries, buffer, 5), naive_scores(queries, np.array(added), 5)
    )
    # Overwrite the oldest rows the tree was built on, below the rebuild threshold sqrt(2000).
    for row in rng.uniform(-0.5, 9.5, (40, 2)):
        buffer.add(row)
        added = [*added[1:], row]
        np.testing.assert_allclose(
            novelty_scores(queries, buffer, 5), naive_scores(queries, np.array(added), 5)
        )
    np.testing.assert_array_equal(buffer.items(), np.array(added))


def test_high_dimensional_descriptors_use_exact_brute_force():
    rng = np.random.default_rng(1)
    buffer = DescriptorBuffer(100, "fifo")
    added = rng.normal(size=(150, 32))
    for row in added:
        buffer.add(row)
    queries = rng.normal(size=(10, 32))
    np.testing.assert_allclose(
        novelty_scores(queries, buffer, 4), naive_scores(queries, added[-100:], 4)
    )


def make(debug_cfg, maze, **novelty):
    for key, value in novelty.items():
        setattr(debug_cfg.novelty, key, value)
    return NoveltyPicker(debug_cfg, maze)


def test_cold_start_adds_a_random_goal(debug_cfg, maze, context, in_bounds):
    picker = make(debug_cfg, maze)
    goal = picker.pick(context())
    in_bounds(goal, maze)
    assert picker.last_generations == []
    np.testing.assert_array_equal(picker.buffer.items(), goal[None])


def test_scopes_shrink_around_each_best(debug_cfg, maze, context, in_bounds):
    picker = make(debug_cfg, maze, generations=3, scope_shrink=0.5, candidates=10)
    ctx = context(seed=3)
    picker.pick(ctx)
    for _ in range(5):
        goal = picker.pick(ctx)
        in_bounds(goal, maze)
        gens = picker.last_generations
        assert len(gens) == 3
        low, high = maze.goal_low, maze.goal_high
        np.testing.assert_array_equal(gens[0].low, low)
        np.testing.assert_array_equal(gens[0].high, high)
        for g in (1, 2):
            half = (high - low) * 0.5**g / 2  # side lengths: 1/2, then 1/4 of the maze
            prev = gens[g - 1].best.astype(np.float64)
            np.testing.assert_allclose(gens[g].low, np.maximum(prev - half, low))
            np.testing.assert_allclose(gens[g].high, np.minimum(prev + half, high))
        for gen in gens:
            assert (gen.best >= gen.low).all() and (gen.best <= gen.high).all()
        np.testing.assert_array_equal(goal, gens[-1].best)


def test_the_goal_is_the_most_novel_candidate(debug_cfg, maze, context):
    picker = make(debug_cfg, maze, generations=1, candidates=10, neighbors=2)
    ctx = context(seed=4)
    for _ in range(4):
        picker.pick(ctx)
    buffer = picker.buffer.items()
    # The same draws as the picker's single generation: 10 uniform points of the goal space.
    twin = np.random.default_rng()
    twin.bit_generator.state = ctx.rng.bit_generator.state
    points = twin.uniform(maze.goal_low, maze.goal_high, (10, 2)).astype(np.float32)
    goal = picker.pick(ctx)
    scores = naive_scores(points.astype(np.float64), buffer, 2)
    np.testing.assert_array_equal(goal, points[np.argmax(scores)])
    assert picker.last_generations[0].score == pytest.approx(scores.max())


@pytest.mark.parametrize("policy", ["fifo", "reset"])
def test_full_buffer_policy(debug_cfg, maze, context, policy):
    picker = make(debug_cfg, maze, buffer_size=3, full_policy=policy, neighbors=2)
    ctx = context()
    goals = [picker.pick(ctx) for _ in range(4)]
    expected = goals[1:] if policy == "fifo" else goals[3:]
    np.testing.assert_array_equal(picker.buffer.items(), np.array(expected))


def test_reached_final_states_join_the_buffer(debug_cfg, maze, context, episode):
    picker = make(debug_cfg, maze, add_reached=True)
    ctx = context()
    first = picker.pick(ctx)
    picker.observe(episode([[0.0, 0.0], [2.0, 3.0], [5.0, 5.0]]))
    second = picker.pick(ctx)
    np.testing.assert_array_equal(picker.buffer.items(), [first, [5.0, 5.0], second])
    ignoring = make(debug_cfg, maze, add_reached=False)
    ignoring.observe(episode([[0.0, 0.0], [5.0, 5.0]]))
    assert ignoring.reached == []


def test_embedding_descriptor_with_real_agent(debug_cfg, maze, agent, context, in_bounds):
    picker = make(debug_cfg, maze, descriptor="embedding", add_reached=True)
    ctx = context(agent=agent)
    for _ in range(4):
        in_bounds(picker.pick(ctx), maze)
        picker.observe({"state": np.array([[0.0, 0.0], [1.0, 2.0]], np.float32)})
    embed_dim = agent.encode_goal(maze.goal_observation(np.zeros(2))[None]).shape[1]
    assert picker.buffer.items().shape == (7, embed_dim)


def test_registered_and_in_bounds_on_the_real_maze(debug_cfg, maze, context, in_bounds):
    picker = make_picker("novelty", debug_cfg, maze)
    assert isinstance(picker, NoveltyPicker)
    ctx = context(seed=5)
    for _ in range(60):  # past the debug buffer size of 50
        in_bounds(picker.pick(ctx), maze)
    assert len(picker.buffer) == debug_cfg.novelty.buffer_size


def test_same_seed_same_goals_and_resume(debug_cfg, maze, context, episode):
    def run(picker, ctx, n):
        goals = []
        for i in range(n):
            goals.append(picker.pick(ctx))
            picker.observe(episode([[0.0, 0.0], [i % 10, (3 * i) % 10]]))
        return np.array(goals)

    kwargs = dict(add_reached=True, buffer_size=20, generations=2)
    a, b = make(debug_cfg, maze, **kwargs), make(debug_cfg, maze, **kwargs)
    ctx_a, ctx_b = context(seed=7), context(seed=7)
    np.testing.assert_array_equal(run(a, ctx_a, 15), run(b, ctx_b, 15))

    saved = io.BytesIO()
    torch.save(a.state_dict(), saved)
    saved.seek(0)
    resumed = make(debug_cfg, maze, **kwargs)
    resumed.load_state_dict(torch.load(saved, weights_only=False))
    ctx_r = context(seed=0)
    ctx_r.rng.bit_generator.state = ctx_a.rng.bit_generator.state
    np.testing.assert_array_equal(run(a, ctx_a, 10), run(resumed, ctx_r, 10))
