"""The reproduction campaign's table on docs/results/pointmaze.md, from the committed data.

    python benchmarks/campaign_table.py docs/results/raw/issue24-campaign \
        --page docs/results/pointmaze.md [--csv docs/results/reproduction.csv]

One row per 5e4 env steps that a campaign run has reached: each run's success (its
reproduction.csv row, 5 episodes per goal, at the checkpoint's env steps), the paper's PEG at
those steps, the maze cells visited by each run and by random actions (DIR/coverage.json) and
each run's reach (DIR/NAME/rings_STEPS.jsonl). In a second block, from the fitness probe of
each kept milestone of each run (DIR/NAME/fitness_STEPS.json, `benchmarks/fitness_map.py`): what
PEG's goal fitness rewards, and where the achiever's imagined rollouts end with the explorer's
intrinsic reward on their states. In a third, success by maze distance from the start, real
(the reach measure) and imagined (the probe). In a fourth, how each kept milestone's world model
predicts the achiever's real episodes open loop (DIR/NAME/open_loop_reach_STEPS.jsonl): through
walls or not. The tables replace the page's four generated blocks; `scripts/campaign.sh save`
runs it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from eval_distances import BAND, band_label, band_means, by_band
from open_loop_reach import pooled
from preset_study_table import reach_measures

from peg.envs.pointmaze import EVAL_GOALS
from peg.report.index import replace_block
from peg.report.reproduction import milestones, paper_at, read_rows, run_identity

COMMAND = "benchmarks/campaign_table.py"
FITNESS_BLOCK = f"{COMMAND}, PEG fitness"
DISTANCE_BLOCK = f"{COMMAND}, by distance"
WORLD_MODEL_BLOCK = f"{COMMAND}, world model"


def campaign_runs(folder: Path) -> list[Path]:
    """The campaign runs kept in `folder`, PEG first."""
    return sorted(
        (p for p in folder.iterdir() if (p / "config.yaml").is_file()),
        key=lambda p: ("-peg-" not in p.name, p.name),
    )


def table(folder: Path, csv_rows: list[dict[str, str]]) -> str:
    """The Markdown table of the campaign runs kept in `folder`."""
    runs = campaign_runs(folder)
    coverage = {
        r["run"]: r["coverage_at"] for r in json.loads((folder / "coverage.json").read_text())
    }
    names = [run.name.removeprefix("pointmaze-") for run in runs]
    head = ["env steps", *(f"{n}: success" for n in names), "paper's PEG"]
    head += [
        f"cells visited: {' / '.join([*names, 'random'])}",
        f"reach (success over every cell): {' / '.join(names)}",
    ]
    rows = []
    measured = milestones(csv_rows)
    ours = {}
    for run in runs:
        like = run_identity(run)
        ours[run.name] = measured.get((like["env"], like["method"], like["seed"]), {})
    for m in sorted({m for at in ours.values() for m in at}):
        cells = []
        for run in runs:
            row = ours[run.name].get(m)
            cells.append(
                f"{float(row['success_mean']):.2f} ({int(row['env_steps']):,})" if row else "-"
            )
        paper = paper_at(csv_rows, "pointmaze", "peg", m)
        cells.append("-" if paper is None else f"{paper:.2f}")
        visited = [coverage.get(key, {}).get(str(m)) for key in [*names, "random actions"]]
        cells.append(" / ".join("-" if v is None else f"{round(v * 100)}" for v in visited))
        reached = []
        for run in runs:
            rings = run / f"rings_{m}.jsonl"
            if rings.exists():
                farthest, every_cell = reach_measures(rings)
                reached.append(f"{farthest} ({every_cell:.2f})")
            else:
                reached.append("-")
        cells.append(" / ".join(reached))
        rows.append([f"{m:,}", *cells])
    return markdown(head, rows)


def milestone_files(folder: Path, prefix: str, suffix: str) -> list[tuple[int, Path, Path]]:
    """(milestone M, run, file) for each run's file PREFIX_M.SUFFIX in `folder`, by milestone and
    PEG first."""
    found = [
        (int(path.name.removeprefix(f"{prefix}_").removesuffix(f".{suffix}")), run, path)
        for run in campaign_runs(folder)
        for path in run.glob(f"{prefix}_*.{suffix}")
    ]
    return sorted(found, key=lambda x: (x[0], "-peg-" not in x[1].name))


def row_label(run: Path, milestone: int, env_steps: int) -> str:
    """'peg-s0, 100,000 (101,400)': the run, the milestone and the checkpoint's env steps."""
    return f"{run.name.removeprefix('pointmaze-')}, {milestone:,} ({env_steps:,})"


def fitness_probes(folder: Path) -> list[tuple[str, dict, Path]]:
    """The fitness probes kept in `folder`, by milestone and PEG first: (row label, probe, the
    milestone's reach measure rings_M.jsonl beside it)."""
    probes = []
    for m, run, path in milestone_files(folder, "fitness", "json"):
        probe = json.loads(path.read_text())
        probes.append((row_label(run, m, probe["env_steps"]), probe, run / f"rings_{m}.jsonl"))
    return probes


def markdown(head: list[str], rows: list[list[str]]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows]) + "\n"


def fitness_table(folder: Path) -> str:
    """The Markdown tables of the fitness probes kept in `folder`, one row per milestone and run:
    what the fitness rewards and where the searches end; then where the achiever's imagined
    rollouts end and the explorer's intrinsic reward on their states."""
    probes = fitness_probes(folder)
    head = [
        "run, milestone (checkpoint)",
        "rank correlation of fitness with visits",
        "never-visited cells (their mean fitness percentile)",
        "best cell's visits",
        "fitness variance a quadratic in (x, y) explains",
        "fitness range (rollout sd)",
        "searches: visits of the cells they end in (the median cell's); their fitness percentile",
        "achiever's imagined moves through a wall, jumps of a cell (decoded real moves)",
    ]
    rows = []
    for label, p, _ in probes:
        never = p["unvisited_fitness_percentile"]
        low, high = p["fitness_range"]
        ends = sorted(p["search_cells_visits"])
        ranks = p["search_cells_fitness_percentile"]
        rows.append(
            [
                label,
                f"{p['spearman_fitness_visits']:.2f}",
                f"{p['unvisited_cells']}" + ("" if never is None else f" ({never:.2f})"),
                f"{p['best_cells'][0]['visits']:,}",
                f"{p['fitness_r2_quadratic_xy']:.2f}",
                f"{low:.1f}-{high:.1f} ({p['rollout_std_mean']:.2f})",
                f"{len(ends)}: {ends[0]:,}-{ends[-1]:,} ({p['median_visits']:,.0f});"
                f" {min(ranks):.2f}-{max(ranks):.2f}",
                f"{p['imagined_wall_crossings_per_move']:.1%}, {p['imagined_jumps_per_move']:.1%}"
                f" ({p['real_decoded_wall_crossings_per_move']:.1%},"
                f" {p['real_decoded_jumps_per_move']:.1%})",
            ]
        )
    imagination = [
        "run, milestone (checkpoint)",
        "rollouts to visited goals: ending in the goal's cell",
        "rollouts to never-visited goals: ending in the goal's cell, in any never-visited cell",
        "imagined states in never-visited cells (how many)",
        "intrinsic reward of imagined states: in visited cells, in never-visited ones (ratio)",
        "intrinsic reward of real states: rank correlation with their cell's visits;"
        " least- over most-visited quarter",
        "feature distance to the nearest real state: imagined states in visited cells,"
        " in never-visited ones; real states",
    ]
    imagined = []
    for label, p, _ in probes:
        end, new_end = p["imagined_end_in_goal_cell"], p["imagined_end_in_unvisited_cell"]
        reward = p["intrinsic_reward_of_imagined_states"]
        new_states = p["imagined_states_in_unvisited_cells"]
        real = p["intrinsic_reward_of_real_states"]
        least, most = real["by_visits_quarter"][0], real["by_visits_quarter"][-1]
        near = p["feature_distance_to_real_states"]
        far = near["imagined_in_unvisited_cells"]
        seen, unseen = reward["visited_cells"], reward["unvisited_cells"]
        imagined.append(
            [
                label,
                f"{end['visited_goals']:.0%}",
                "-"
                if end["unvisited_goals"] is None
                else f"{end['unvisited_goals']:.0%}, {new_end['unvisited_goals']:.0%}",
                f"{new_states['count'] / new_states['of']:.1%} ({new_states['count']:,})",
                f"{seen:.4f}, -"
                if unseen is None
                else f"{seen:.4f}, {unseen:.4f} ({unseen / seen:.2f})",
                f"{real['spearman_with_cell_visits']:.2f}; {least['reward'] / most['reward']:.2f}",
                f"{near['imagined_in_visited_cells']:.2f}, "
                + ("-" if far is None else f"{far:.2f}")
                + f"; {near['real_states']:.2f}",
            ]
        )
    return markdown(head, rows) + "\n" + markdown(imagination, imagined)


def per_cell(probe: dict) -> list[dict]:
    """A fitness probe's per-cell table as one dict per cell."""
    table = probe["per_cell"]
    return [dict(zip(table["columns"], row, strict=True)) for row in table["rows"]]


def _goals(n: int) -> str:
    return f"{n} goal" + "s" * (n != 1)


def distance_table(folder: Path) -> str:
    """Success by maze distance from the start, one row per run and kept milestone, in bands of
    BAND cells: real (the reach measure, rings_M.jsonl: the deterministic achiever's 50-step
    episode enters the goal's cell, one per cell) and imagined (the fitness probe: the decoded
    last state of its 25-step rollouts is in the goal's cell, 16 per cell), over every cell of
    the band, then the mean temporal distance D (env steps) from the start to the band's goals,
    the achiever's reward. The header counts the evaluation goals in each band."""
    probes = fitness_probes(folder)
    cells = per_cell(probes[0][1])
    distance = {(c["x"], c["y"]): c["cells_from_start"] for c in cells}
    bands = range(max(distance.values()) // BAND + 1)
    goals = [distance[(float(x), float(y))] // BAND for x, y in EVAL_GOALS]
    head = ["run, milestone (checkpoint)"]
    head += [f"{band_label(b)} cells ({_goals(goals.count(b))})" for b in bands]
    rows = []
    for label, probe, rings in probes:
        real = {}
        if rings.exists():
            real = by_band([json.loads(line) for line in rings.read_text().splitlines()])
        ours_cells = per_cell(probe)
        distances = np.array([c["cells_from_start"] for c in ours_cells])
        imagined = band_means([c["imagined_end_in_goal_cell"] for c in ours_cells], distances)
        steps = band_means([c["temporal_distance_from_start"] for c in ours_cells], distances)
        row = [label]
        for b in bands:
            ours = f"{real[b]:.2f}" if b in real else "-"
            row.append(f"{ours} / {imagined[b]:.2f} / {steps[b]:.1f}")
        rows.append(row)
    return markdown(head, rows)


def world_model_table(folder: Path) -> str:
    """How each kept milestone's world model predicts the achiever's real episodes open loop
    (DIR/NAME/open_loop_reach_M.jsonl, `benchmarks/open_loop_reach.py`): the share of predicted
    paths that go through a wall within the imagination horizon, over every cell and per band of
    maze distance beside the mean position error at that horizon (cells; "-": no episode of the
    band lasts that long), and the posterior's mean error (the decoder's)."""
    tables = [
        (m, run, [json.loads(x) for x in path.read_text().splitlines()])
        for m, run, path in milestone_files(folder, "open_loop_reach", "jsonl")
    ]
    horizon = tables[0][2][0]["imagination_horizon"]
    head = ["run, milestone (checkpoint)", "every cell"]
    head += [f"{x['cells_from_start']} cells" for x in tables[0][2]]
    head.append("decoder error")
    rows = []
    for m, run, lines in tables:
        row = [row_label(run, m, lines[0]["env_steps"])]
        row.append(f"{pooled(lines, 'predicted_paths_through_walls_within_it'):.2f}")
        for x in lines:
            error = x["position_error_by_horizon"].get(str(horizon))
            shown = "-" if error is None else f"{error:.2f}"
            row.append(f"{x['predicted_paths_through_walls_within_it']:.2f} / {shown}")
        row.append(f"{pooled(lines, 'posterior_position_error'):.2f}")
        rows.append(row)
    return markdown(head, rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dir", type=Path)
    parser.add_argument("--page", type=Path, required=True)
    parser.add_argument("--csv", type=Path, default=Path("docs/results/reproduction.csv"))
    ns = parser.parse_args()
    ns.page.write_text(replace_block(ns.page, table(ns.dir, read_rows(ns.csv)), COMMAND))
    ns.page.write_text(replace_block(ns.page, fitness_table(ns.dir), FITNESS_BLOCK))
    ns.page.write_text(replace_block(ns.page, distance_table(ns.dir), DISTANCE_BLOCK))
    ns.page.write_text(replace_block(ns.page, world_model_table(ns.dir), WORLD_MODEL_BLOCK))


if __name__ == "__main__":
    main()
