"""``nnmpc experiment paper``: rerun the paper's experiments and write a results folder."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from nnmpc_controller.analysis.experiments import PaperExperimentSpec, run_paper_experiments, update_readme
from nnmpc_controller.execution import JobsFailed
from nnmpc_controller.tools.cli.defaults import add_execution_options, execution_from, field_default, number

__all__ = ["add_parser", "run"]

_DESCRIPTION = (
    "nnmpc experiment paper: every experiment of the paper's section 4.3 from the shipped models, in process and seeded:\n"
    "the tracking matrix of every controller on R_d1-R_d3 (Case 1, Case 3 and Figure 19, Table 3's computing time),\n"
    "Case 2's sample lengths, a robustness sweep over the disturbance std and seeds, and the ablations\n"
    "(linearisation point, black-box vs gray-box, horizon). Writes results.json, results.md (the paper's numbers\n"
    "beside ours) and the figures. About 35 min on 2 cores; --quick is the CI-sized run (about 3 min)."
)
_EPILOG = (
    "examples:\n  nnmpc experiment paper --out bags/paper\n  nnmpc experiment paper --out /tmp/paper --quick\n"
    "  nnmpc experiment paper --out bags/paper --readme README.md     # also regenerate the README's Results block\n"
    "  nnmpc experiment paper --out /tmp/paper --quick --workers 2    # two flights at once (local Ray)\n"
    "  nnmpc experiment paper --out bags/paper_retrained --retrain --data bags/train --train-minutes 12"
)


def _quick_help() -> str:
    """What ``--quick`` changes, read from the spec's quick mode."""
    q = PaperExperimentSpec(quick=True)
    return f"CI-sized: {number(q.duration)} s flights, {len(q.sigmas)} disturbance levels x {q.seeds} seeds, {len(q.horizons)} horizons"


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``experiment``; its defaults are :class:`PaperExperimentSpec`'s."""
    p = subparsers.add_parser(
        "experiment",
        help="rerun the paper's experiments (Cases 1-3, Table 3, robustness, ablations) and write a results folder",
        description=_DESCRIPTION,
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    seed, data, minutes = (field_default(PaperExperimentSpec, n) for n in ("seed", "data", "train_minutes"))
    p.add_argument("what", choices=("paper",), help="which experiments (paper: the paper's section 4.3)")
    p.add_argument("--out", required=True, metavar="DIR", help="results folder")
    p.add_argument(
        "--quick", action="store_true", default=field_default(PaperExperimentSpec, "quick"), help=_quick_help()
    )
    p.add_argument("--seed", type=int, default=seed, help=f"base seed of the disturbance draws (default {seed})")
    p.add_argument(
        "--model",
        metavar="MODEL_DIR",
        default=field_default(PaperExperimentSpec, "model"),
        help="the NNMPC's model (default: the shipped one)",
    )
    p.add_argument(
        "--retrain",
        action="store_true",
        default=field_default(PaperExperimentSpec, "retrain"),
        help="retrain the Case-2 and ablation models (graybox-l51, graybox-l151, blackbox-l51) from --data first",
    )
    p.add_argument(
        "--data",
        nargs="+",
        default=list(data),
        metavar="BAG_OR_DIR",
        help=f"--retrain: the flights (default {' '.join(data)})",
    )
    p.add_argument(
        "--train-minutes", type=float, default=minutes, help=f"--retrain: budget per model (default {number(minutes)})"
    )
    p.add_argument(
        "--readme",
        metavar="README",
        help="also replace this README's generated Results block (figures to docs/results/)",
    )
    add_execution_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the experiments. 0 done, 1 failed, 2 a bad option, 130 interrupted."""
    try:
        spec = PaperExperimentSpec(
            quick=args.quick,
            seed=args.seed,
            retrain=args.retrain,
            data=tuple(args.data),
            train_minutes=args.train_minutes,
            model=args.model,
        )
        execution = execution_from(args)
    except ValueError as exc:
        print(f"nnmpc experiment paper: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    try:
        run_paper_experiments(spec, out, progress=not args.quiet, execution=execution)
        if args.readme:
            update_readme(Path(args.readme), out)
            print(f"nnmpc experiment paper: updated the generated Results block of {args.readme}", file=sys.stderr)
    except (FileNotFoundError, ValueError, OSError, JobsFailed) as exc:
        print(f"nnmpc experiment paper: FAILED: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\nnnmpc experiment paper: interrupted; no results written", file=sys.stderr)
        return 130
    return 0
