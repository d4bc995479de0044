"""The `peg` command line: train, eval, envs, bench, figures, sweep, report."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from peg.errors import PegError, WriteError

USAGE = """usage: peg COMMAND [ARGS]

commands:
  train   train an agent (default: vector PEG on Point Maze, cpu preset); rerun to resume
  eval    evaluate the latest checkpoint of a run directory: peg eval --logdir DIR
  envs    list the environments
  bench   benchmarks: peg bench update [--json] [--repeats N] [train options]
  figures draw a run's figures into DIR/figures: peg figures --logdir DIR
  sweep   run a sweep file's trials on Ray Tune: peg sweep SPEC.yaml; rerun to resume
  report  an HTML report of run or sweep directories: peg report DIR... [--out DIR];
          the results index and reproduction figure: --index DIR, --reproduction CSV

`peg COMMAND --help` lists a command's options."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose errors are one line (a PegError) instead of usage text and exit."""

    def error(self, message: str):  # type: ignore[override]
        raise PegError(f"{self.prog}: {message} (see {self.prog} --help)")


def _pre_parse(args: Sequence[str]) -> argparse.Namespace:
    """The fields that select presets, read before the full config is parsed."""
    pre = ArgumentParser(prog="peg train", add_help=False)
    pre.add_argument("--env", default="pointmaze")
    pre.add_argument("--preset", nargs="+", default=["cpu"])
    pre.add_argument("--method", default="peg")
    pre.add_argument("--logdir", default=None)
    pre.add_argument("--pointmaze.layout", dest="layout", default=None)
    known, _ = pre.parse_known_args(list(args))
    return known


def parse_train_config(args: Sequence[str]):
    """Defaults, environment preset, budget presets, then every command-line override."""
    import tyro

    from peg import config as config_lib

    known = _pre_parse(args)
    default = config_lib.base_config(known.env, tuple(known.preset), known.layout)
    default.method = known.method
    default.logdir = known.logdir or f"runs/{known.env}-{known.method}"
    if "-h" in args or "--help" in args:
        return tyro.cli(config_lib.Config, default=default, args=list(args), prog="peg train")
    stderr = io.StringIO()
    try:
        with contextlib.redirect_stderr(stderr):
            cfg = tyro.cli(config_lib.Config, default=default, args=list(args), prog="peg train")
    except SystemExit as e:
        raise PegError(_tyro_error(stderr.getvalue())) from e
    config_lib.validate(cfg)
    return cfg


def _positive_int(text: str) -> int:
    """An argparse type: a whole number above 0."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a whole number above 0, got {text!r}")
    return value


def _check_seed(seed: int) -> None:
    if not 0 <= seed < 2**32:
        raise PegError(f"--seed must be in [0, 2**32), got {seed}")


def _output_failed(e: OSError, what: str, intact: str) -> WriteError:
    """A failed write of a command's output (figures, a report) as one line."""
    where = f" ({e.filename})" if e.filename else ""
    return WriteError(
        f"could not write {what}{where}: {e.strerror or e}; {intact}; "
        "free space and rerun the same command"
    )


def _tyro_error(text: str) -> str:
    """Condense tyro's boxed parse error into one line."""
    # rich draws the box with unicode lines on a terminal or pipe, with dashes elsewhere.
    lines = [ln.strip(" │╭╮╰╯─") for ln in text.splitlines()]
    lines = [
        ln
        for ln in lines
        if ln.strip("-─ ") and not ln.startswith(("For full helptext", "Usage", "usage"))
    ]
    if len(lines) > 1:
        lines = lines[1:]  # the box title ("Value error", ...) repeats what follows
    return " ".join(" ".join(lines).split()) or "invalid arguments (see peg train --help)"


def cmd_train(args: Sequence[str]) -> int:
    cfg = parse_train_config(args)
    from peg.run.trainer import Trainer

    result = Trainer(cfg).train()
    if result:
        print(
            json.dumps({"success_mean": result["success_mean"], "env_steps": result["env_steps"]})
        )
    return 0


def cmd_eval(args: Sequence[str]) -> int:
    parser = ArgumentParser(prog="peg eval", description="Evaluate a run's latest checkpoint.")
    parser.add_argument("--logdir", required=True, help="run directory")
    parser.add_argument("--episodes", type=int, default=None, help="episodes per goal")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--precision",
        choices=("auto", "fp32", "bf16"),
        default=None,
        help="act at this precision instead of the run's",
    )
    ns = parser.parse_args(list(args))
    if ns.episodes is not None and ns.episodes <= 0:
        raise PegError(f"--episodes must be a positive integer, got {ns.episodes}")
    _check_seed(ns.seed)
    from peg.run.evaluate import evaluate_run

    print(json.dumps(evaluate_run(Path(ns.logdir), ns.episodes, ns.seed, ns.precision)))
    return 0


def cmd_envs(args: Sequence[str]) -> int:
    ArgumentParser(prog="peg envs", description="List the environments.").parse_args(list(args))
    from rich.console import Console
    from rich.table import Table

    from peg.envs.registry import describe_envs

    table = Table("name", "observation", "action space", "episode length", "eval goals", "extra")
    for row in describe_envs():
        table.add_row(
            row["name"],
            row["obs_kind"],
            row["action_space"],
            str(row["episode_length"]),
            str(row["num_eval_goals"]),
            row["extra"] or "-",
        )
    Console(width=120).print(table)
    return 0


def cmd_bench(args: Sequence[str]) -> int:
    parser = ArgumentParser(
        prog="peg bench",
        description="Benchmarks; every `peg train` option selects the config. `update`: seconds "
        "per update of a preset, its FLOPs and the fraction of the measured matmul rate. "
        "`pickers`: milliseconds per pick of every goal picker and its share of the loop. "
        "`env`: random-action env steps per second of --env (and with a 64x64 frame per step "
        "for MuJoCo state envs).",
    )
    parser.add_argument("what", choices=["update", "pickers", "env"])
    parser.add_argument("--json", action="store_true", help="print JSON (pickers: a list)")
    parser.add_argument(
        "--repeats", type=int, default=5, help="timed repetitions (median; update, pickers)"
    )
    parser.add_argument(
        "--warmup",
        type=int,
        default=1,
        help="untimed updates first (update; with --compile the first one compiles)",
    )
    ns, rest = parser.parse_known_args(list(args))
    if ns.repeats <= 0:
        raise PegError(f"--repeats must be a positive integer, got {ns.repeats}")
    if ns.warmup < 0:
        raise PegError(f"--warmup must be a non-negative integer, got {ns.warmup}")
    cfg = parse_train_config(rest)
    from peg.bench import bench_env, bench_pickers, bench_update

    if ns.what == "pickers":
        rows = bench_pickers(cfg, repeats=ns.repeats)
        if ns.json:
            print(json.dumps(rows))
        else:
            for row in rows:
                buffer = f" (buffer {row['buffer']})" if "buffer" in row else ""
                print(
                    f"{row['picker'] + buffer:>26}: {row['ms_per_pick']:10.3f} ms/pick, "
                    f"loop share {row['loop_share']:.2e}"
                )
        return 0
    if ns.what == "update":
        result = bench_update(cfg, warmup=ns.warmup, repeats=ns.repeats)
    else:
        result = bench_env(cfg)
    if ns.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>22}: {v:.4g}" if isinstance(v, float) else f"{k:>22}: {v}")
    return 0


def cmd_figures(args: Sequence[str]) -> int:
    parser = ArgumentParser(
        prog="peg figures",
        description="Figures of a run's latest checkpoint (open-loop prediction, final states, "
        "an evaluation GIF, replay memory) into LOGDIR/figures/; nothing else is written.",
    )
    parser.add_argument("--logdir", required=True, help="run directory")
    parser.add_argument("--context", type=int, default=5, help="frames observed before imagining")
    parser.add_argument("--episode", type=int, default=-1, help="replay episode: index or -k")
    parser.add_argument("--goal", type=int, default=0, help="evaluation goal of the GIF")
    parser.add_argument("--seed", type=int, default=0)
    ns = parser.parse_args(list(args))
    if ns.context <= 0:
        raise PegError(f"--context must be a positive integer, got {ns.context}")
    _check_seed(ns.seed)
    from peg.report.figures import make_figures

    try:
        written = make_figures(Path(ns.logdir), ns.context, ns.goal, ns.seed, ns.episode)
    except OSError as e:
        raise _output_failed(
            e, f"the figures into {Path(ns.logdir) / 'figures'}", "the rest of the run is only read"
        ) from e
    print(json.dumps(written))
    return 0


def cmd_sweep(args: Sequence[str]) -> int:
    parser = ArgumentParser(
        prog="peg sweep",
        description="Run the trials of a sweep file on Ray Tune, each a run directory under "
        "the sweep directory. Rerunning skips finished trials and resumes the others. Exit "
        "code 1 when a trial failed (the others still run) or the sweep was stopped.",
    )
    parser.add_argument("spec", type=Path, help="sweep file (YAML; see sweeps/)")
    parser.add_argument(
        "--address",
        default=None,
        help="an existing Ray cluster (ray://... or "
        "host:port); default: a local Ray with --num-cpus",
    )
    parser.add_argument(
        "--num-cpus", type=int, default=None, help="CPUs of the local Ray (default: all)"
    )
    parser.add_argument(
        "--cpus-per-trial", type=float, default=None, help="override the sweep file's resources.cpu"
    )
    parser.add_argument(
        "--gpus-per-trial", type=float, default=None, help="override the sweep file's resources.gpu"
    )
    parser.add_argument("--dir", type=Path, default=None, help="override the sweep directory")
    ns = parser.parse_args(list(args))
    from peg.sweep import run_sweep, summary
    from peg.sweep_spec import load_spec

    spec = load_spec(ns.spec)
    for key, value in (("cpu", ns.cpus_per_trial), ("gpu", ns.gpus_per_trial)):
        if value is not None:
            if value < 0 or (key == "cpu" and value == 0):
                bound = "> 0" if key == "cpu" else ">= 0"
                raise PegError(f"--{key}s-per-trial must be {bound}, got {value}")
            spec.resources[key] = value
    if ns.dir is not None:
        spec.dir = ns.dir
    rows = run_sweep(spec, address=ns.address, num_cpus=ns.num_cpus)
    print(summary(rows))
    print(f"sweep directory: {spec.dir} (peg report {spec.dir}; tensorboard --logdir {spec.dir})")
    return 1 if any(r["status"] in ("failed", "stopped") for r in rows) else 0


def cmd_report(args: Sequence[str]) -> int:
    parser = ArgumentParser(
        prog="peg report",
        description="A self-contained report.html with PNG figures of run and sweep "
        "directories: success curves over seeds, final-success table with the published "
        "numbers, per-run figures, a sweep's trials. Works while runs are going.",
    )
    parser.add_argument("dirs", nargs="*", type=Path, help="run or sweep directories")
    parser.add_argument(
        "--out", type=Path, default=None, help="output directory (default: DIR/report for one DIR)"
    )
    parser.add_argument(
        "--figures",
        action="store_true",
        help="draw the missing per-run figures first (as peg figures does)",
    )
    parser.add_argument(
        "--reproduction",
        type=Path,
        default=None,
        help="a reproduction table (CSV): draw OUT/reproduction_ENV.png, ours against the paper",
    )
    parser.add_argument(
        "--index",
        type=Path,
        default=None,
        help="a results folder: regenerate the table of its README.md from its reproduction.csv "
        "and raw/ runs",
    )
    parser.add_argument(
        "--readme", type=Path, default=None, help="with --index: this README's table as well"
    )
    parser.add_argument(
        "--goal-maps",
        type=_positive_int,
        nargs="+",
        default=None,
        metavar="STEP",
        help="draw only OUT/goal_maps.png (paper Figure 9) of the run directories: goals and "
        "hand-over positions of the training episodes up to each of these env steps",
    )
    parser.add_argument(
        "--goal-map-window",
        type=_positive_int,
        default=5000,
        metavar="STEPS",
        help="with --goal-maps: env steps of episodes shown per map (default 5000)",
    )
    ns = parser.parse_args(list(args))
    if ns.out is not None:
        from peg.run.rundir import check_writable

        check_writable(ns.out, "--out")
    if ns.readme is not None and ns.index is None:
        raise PegError("--readme needs --index RESULTS_DIR")
    if ns.index is not None:
        from peg.report.index import write_index

        for page in write_index(ns.index, ns.readme):
            print(page)
    if ns.reproduction is not None:
        if ns.out is None:
            raise PegError("--reproduction needs --out DIR")
        from peg.report.reproduction import plot_reproduction, read_rows

        for path in plot_reproduction(read_rows(ns.reproduction), ns.out):
            print(path)
    if ns.goal_maps is not None:
        if ns.out is None or not ns.dirs:
            raise PegError("--goal-maps needs run directories and --out DIR")
        from peg.report.goal_map import plot_goal_maps

        runs = {d.resolve().name: d for d in ns.dirs}
        out = ns.out / "goal_maps.png"
        try:
            plot_goal_maps(runs, out, at_steps=ns.goal_maps, window_steps=ns.goal_map_window)
        except OSError as e:
            raise _output_failed(e, str(out), "the run directories are only read") from e
        print(out)
        return 0
    if not ns.dirs:
        if ns.index is None and ns.reproduction is None:
            raise PegError("peg report needs run directories, --index or --reproduction")
        return 0
    if ns.out is None and len(ns.dirs) > 1:
        raise PegError("several directories need --out DIR")
    from peg.report.build import make_report

    out = ns.out or ns.dirs[0] / "report"
    try:
        print(make_report(ns.dirs, out, draw_figures=ns.figures))
    except OSError as e:
        raise _output_failed(
            e, f"the report into {out}", "the run directories are only read"
        ) from e
    return 0


COMMANDS = {
    "train": cmd_train,
    "eval": cmd_eval,
    "envs": cmd_envs,
    "bench": cmd_bench,
    "figures": cmd_figures,
    "sweep": cmd_sweep,
    "report": cmd_report,
}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE, file=sys.stdout if argv else sys.stderr)
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command not in COMMANDS:
        print(
            f"peg: error: unknown command {command!r}; valid choices: {', '.join(COMMANDS)}",
            file=sys.stderr,
        )
        return 2
    try:
        return COMMANDS[command](rest)
    except PegError as e:
        print(f"peg: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # Before training installs its handler (or in a command that only reads): every write
        # is atomic, so nothing is lost.
        print("peg: interrupted; nothing was lost, rerun the same command", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
