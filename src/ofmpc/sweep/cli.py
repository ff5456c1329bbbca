"""``ofmpc sweep STUDY``: run a study; ``ofmpc sweep report OUT``: redraw its report.

Exit status: 0 when every run succeeded, 1 when some run failed (each failure is a row
with its exception and seed), 2 for a bad study file or a usage error.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..exceptions import OFMPCError

EPILOG = """\
examples:
  ofmpc sweep examples/studies/paper_robustness.toml              local processes, out/<name>
  ofmpc sweep study.toml --workers 2 --out out/s1
  ofmpc sweep study.toml --out out/s1 --resume                    continue a killed sweep
  ofmpc sweep study.toml --scheduler tcp://10.0.0.5:8786           a Dask cluster
  ofmpc sweep report out/s1                                        redraw summary and figures
"""


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``sweep`` (and ``sweep report``) to the ``ofmpc`` command."""
    p = subparsers.add_parser(
        "sweep",
        help="Monte-Carlo robustness and tuning studies (local processes or Dask)",
        description="Run a study file (.toml or .py), or 'report OUT' to redraw a report.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("study", help="study file (.toml or .py), or 'report'")
    p.add_argument("report_out", nargs="?", help=argparse.SUPPRESS)
    p.add_argument("--out", help="output folder (default: out/<study name>)")
    p.add_argument("--workers", type=int, help="local processes (default: CPU count)")
    p.add_argument("--serial", action="store_true", help="run in this process, no workers")
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786")
    p.add_argument("--resume", action="store_true", help="skip the runs already in --out")
    p.add_argument("--chunk-size", type=int, help="runs per task (default: from a pilot run)")
    p.add_argument("--no-figures", action="store_true", help="table and summary only")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main)
    return p


def main(args: argparse.Namespace) -> int:
    """``ofmpc sweep STUDY`` (run, write the summary, print it) or ``ofmpc sweep report OUT``.

    Returns
    -------
    int
        The exit status: 2 for a study or a folder that cannot be used, 1 when some runs
        failed, else 0.
    """
    from . import report as rep
    from .driver import run_study
    from .study import load_study

    if args.study == "report":
        if not args.report_out:
            print("ofmpc sweep report: the output folder is required", file=sys.stderr)
            return 2
        try:
            print(rep.write_report(args.report_out, figures=not args.no_figures), end="")
        except (OFMPCError, OSError) as exc:
            print(f"ofmpc sweep report: {exc}", file=sys.stderr)
            return 2
        return 0
    if args.report_out:
        print(f"ofmpc sweep: unexpected argument {args.report_out!r}", file=sys.stderr)
        return 2
    if args.serial and args.scheduler:
        print("ofmpc sweep: --serial and --scheduler exclude each other", file=sys.stderr)
        return 2
    try:
        study = load_study(args.study)
        out = Path(args.out) if args.out else Path("out") / study.name
        engine = "serial" if args.serial else (args.scheduler or None)
        df = run_study(
            study,
            out,
            engine=engine,
            workers=args.workers,
            resume=args.resume,
            chunk_size=args.chunk_size,
            progress=not args.quiet,
        )
        text = rep.write_report(out, figures=not args.no_figures)
    except OFMPCError as exc:
        print(f"ofmpc sweep: {exc}", file=sys.stderr)
        return 2
    print(text, end="")
    print(f"{len(df)} rows in {out}/ (runs table, summary.md, figures/)")
    return 0 if (df["outcome"] == "ok").all() else 1
