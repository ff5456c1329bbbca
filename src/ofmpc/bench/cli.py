"""The ``ofmpc bench`` command line: run, report, and the QP-set check.

``ofmpc bench``: run the benchmark; ``ofmpc bench report FILE``: re-render a saved run;
``ofmpc bench qp DIR``: time and judge every backend on a folder of QPs (:mod:`.qp`).

Exit status: 0 when every row ran or was skipped (solver not installed), 1 when a row
failed (its error is in the table and the record; for ``bench qp``: an answer that
reached the caller as optimal while its residuals refute it), 2 for a usage error.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from typing import Any

from ..exceptions import ConfigurationError
from .options import (  # noqa: F401  (parse_value, parse_settings: part of this module's API)
    backends,
    blas_threads,
    parse_settings,
    parse_value,
)

EPILOG = """\
examples:
  ofmpc bench                                   quick suite (core scenarios, all backends)
  ofmpc bench --suite full --json run.json      + the scaling sweep, 3 repeats
  ofmpc bench --scenario paper-limits --backend daqp --backend osqp --steps 5000
  ofmpc bench --backend osqp --settings eps_abs=1e-6,polishing=true --settings default
  ofmpc bench --scenario mimo4 --warm --cold    warm and cold start side by side
  ofmpc bench --peers benchmarks/peers          also qpmpc, python-control, CVXPY
  ofmpc bench --problem my_problem.py --repeats 3   your controller on your plant
  ofmpc bench --wide --targets                  + floors, percentiles, internal targets
  ofmpc bench report run.json --plot run.png
  ofmpc bench qp benchmarks/qp_set              every backend on a folder of QPs (npz)
problem file: defines controller_factory (solver -> ofmpc.MPC), plant and reference;
  optional: steps, input_disturbance, output_disturbance, name (see ofmpc.bench.problem).
settings: KEY=VALUE[,KEY=VALUE...] is one variant (repeat --settings for several;
  'default' is the empty one); keys fast_path, warm_start, explicit_gain, limit_tol, kkt_tol,
  time_limit go to ofmpc.MPC, the others to the solver; 'osqp.eps_abs=1e-6' applies to
  the osqp backend only.
"""


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``bench`` (and ``bench report``) to the ``ofmpc`` command."""
    p = subparsers.add_parser(
        "bench",
        help="time every backend in closed loop, against the floors and peers",
        description="Closed-loop benchmark of ofmpc's backends (issue 4).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_run_options(p)
    p.set_defaults(func=main)
    sub = p.add_subparsers(dest="bench_command", metavar="{report,qp}")
    _add_report(sub)
    _add_qp(sub)
    return p  # type: ignore[no-any-return]


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """The options of ``ofmpc bench`` itself: what to run, how long, what to write."""
    p.add_argument(
        "--suite",
        choices=["quick", "full"],
        default="quick",
        help="quick: core scenarios, 1 repeat (default); full: + scaling, 3 repeats",
    )
    p.add_argument(
        "--scenario",
        action="append",
        metavar="NAME",
        help="scenario or group (core, scaling, all); repeatable",
    )
    p.add_argument(
        "--backend",
        action="append",
        metavar="NAME",
        help="backend (qr, daqp, osqp, proxsuite, clarabel, qpsolvers:<name>, all); "
        "repeatable; default: every installed one",
    )
    p.add_argument(
        "--problem",
        metavar="FILE",
        help="benchmark your own problem: a Python file defining controller_factory, "
        "plant and reference (replaces --scenario)",
    )
    p.add_argument("--steps", type=int, help="closed-loop steps (default: the scenario's, 2000)")
    p.add_argument("--repeats", type=int, help="repeats per row, interleaved (default: suite's)")
    p.add_argument("--warmup", type=int, default=200, help="warm-up steps before timing")
    p.add_argument(
        "--warm",
        action="append_const",
        const=True,
        dest="starts",
        help="warm-start the QP solver (the default)",
    )
    p.add_argument(
        "--cold",
        action="append_const",
        const=False,
        dest="starts",
        help="cold-start the QP solver (with --warm: both)",
    )
    p.add_argument(
        "--settings", action="append", metavar="K=V[,K=V]", help="one settings variant; repeatable"
    )
    p.add_argument("--threads", type=int, default=1, help="BLAS threads (default 1)")
    _add_outputs(p)


def _add_outputs(p: argparse.ArgumentParser) -> None:
    """The options of ``ofmpc bench`` that say what to write and show."""
    p.add_argument("--json", metavar="FILE", help="write the full record (JSON)")
    p.add_argument("--csv", metavar="FILE", help="write the rows (CSV)")
    p.add_argument("--plot", metavar="FILE", help="write time distributions + scaling (PNG)")
    p.add_argument(
        "--peers",
        nargs="?",
        const="benchmarks/peers",
        metavar="DIR",
        help="also run the peer implementations in DIR (default benchmarks/peers)",
    )
    p.add_argument(
        "--no-samples", action="store_true", help="leave per-step samples out of the JSON"
    )
    p.add_argument(
        "--no-reference",
        action="store_true",
        help="skip the reference solutions (no first-move deviation)",
    )
    prog = p.add_mutually_exclusive_group()
    prog.add_argument("--progress", action="store_true", default=None, help="progress bar")
    prog.add_argument("--no-progress", action="store_false", dest="progress")
    _add_view(p)
    p.add_argument("--list", action="store_true", help="list scenarios and backends, then exit")
    p.add_argument("--codegen", action="store_true",
                   help="time the generated C controller instead (ofmpc.bench.codegen_rows; "
                        "default scenarios paper, paper-limits)")


def _add_report(sub: Any) -> None:
    """``ofmpc bench report FILE``: re-render a saved record."""
    rep = sub.add_parser("report", help="re-render a saved JSON record")
    rep.add_argument("file", help="JSON written by ofmpc bench --json")
    rep.add_argument("--plot", metavar="FILE", help="write the figure (PNG)")
    rep.add_argument("--csv", metavar="FILE", help="write the rows (CSV)")
    rep.add_argument("--json", metavar="FILE", help="write the record again (e.g. slimmed)")
    rep.add_argument("--markdown", action="store_true", help="print Markdown tables instead")
    _add_view(rep)
    rep.add_argument(
        "--no-samples", action="store_true", help="with --json: leave the per-step samples out"
    )
    rep.set_defaults(func=report_main)


def _add_qp(sub: Any) -> None:
    """``ofmpc bench qp DIR``: every backend on a folder of QPs."""
    qp = sub.add_parser(
        "qp",
        help="time and judge every backend on a folder of QPs (qpsolvers npz layout)",
        description="Each backend on each .npz QP of DIR (qpsolvers' Problem.save layout), "
        "judged by the residuals the solver layer computes: correct / optimal but wrong / "
        "honest failure, median solve time.",
    )
    qp.add_argument("dir", help="folder of .npz QPs (e.g. benchmarks/qp_set)")
    qp.add_argument("--backend", action="append", metavar="NAME",
                    help="backend (repeatable, comma lists); default: every installed one")
    qp.add_argument("--repeats", type=int, default=3, help="solves per problem (default 3)")
    qp.add_argument("--accuracy", type=float, default=None,
                    help="relative residual accuracy (default: the layer's ACCURACY, 1e-6)")
    qp.add_argument("--threads", type=int, default=1, help="BLAS threads (default 1)")
    qp.add_argument("--details", action="store_true", help="list every answer not correct")
    qp.add_argument("--json", metavar="FILE", help="write every outcome (JSON)")
    qp.set_defaults(func=qp_main)


def _add_view(p: argparse.ArgumentParser) -> None:
    p.add_argument("--wide", action="store_true",
                   help="all columns: floors, percentiles (about 190 characters wide)")
    p.add_argument("--targets", action="store_true",
                   help="also check the internal performance targets of issues 4 and 11")


def qp_main(args: argparse.Namespace) -> int:
    """Run ``ofmpc bench qp DIR``: every backend on a folder of QPs (:func:`.qp.run_qp_set`).

    Prints the table of outcomes and, with ``--json``, writes every outcome to that file.

    Parameters
    ----------
    args
        The parsed ``bench qp`` arguments.

    Returns
    -------
    int
        The exit status: 0, 1 when an answer was judged wrong (reported optimal, refuted
        by its residuals), 2 for a usage error (:class:`ConfigurationError`).
    """
    import dataclasses
    import json

    from ..solvers.kkt import ACCURACY
    from . import qp

    try:
        with blas_threads(args.threads):
            outcomes = qp.run_qp_set(args.dir, backends(args.backend), args.repeats,
                                     ACCURACY if args.accuracy is None else args.accuracy)
    except ConfigurationError as exc:
        print(f"ofmpc bench qp: {exc}", file=sys.stderr)
        return 2
    print(qp.table(outcomes, details=args.details))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump([dataclasses.asdict(o) for o in outcomes], fh, indent=1)
        print(f"record: {args.json}")
    return 1 if any(o.verdict == "wrong" for o in outcomes) else 0


def main(args: argparse.Namespace) -> int:
    """Run ``ofmpc bench``: the benchmark over scenarios x backends x settings variants.

    Resolves the scenarios (or the ``--problem`` file), builds one variant per
    ``--settings`` item and ``--warm``/``--cold`` start, runs the suite
    (:func:`.suite.run`), prints the table and writes the ``--json``, ``--csv`` and
    ``--plot`` outputs asked for.  With ``--list``, lists scenarios and backends instead.

    Parameters
    ----------
    args
        The parsed ``bench`` arguments.

    Returns
    -------
    int
        The exit status: 0 when every row ran or was skipped, 1 when a row failed, 2 for
        a usage error (:class:`ConfigurationError`).
    """
    from . import report
    from .runner import RunConfig
    from .scenarios import resolve
    from .suite import SUITES, has_errors, run

    try:
        if args.list:
            return _list()
        if getattr(args, "codegen", False):
            from ..codegen import CompilerNotFound
            from .codegen_rows import codegen_rows, table

            try:
                print(table(codegen_rows(args.scenario, args.steps)))
            except CompilerNotFound as exc:
                print(f"ofmpc bench --codegen: {exc}", file=sys.stderr)
                return 2
            return 0
        suite = SUITES[args.suite]
        if args.problem is not None:
            from .problem import load_problem

            if args.scenario:
                raise ConfigurationError("--problem replaces --scenario: give one of them")
            scenarios: list[Any] = [load_problem(args.problem, args.steps)]
        else:
            scenarios = resolve(args.scenario or suite["scenarios"], args.steps)
        variants = []
        for settings in parse_settings(args.settings):
            for start in args.starts or [None]:
                v = dict(settings) if start is None else {**settings, "warm_start": start}
                if v not in variants:
                    variants.append(v)
        repeats = args.repeats if args.repeats is not None else suite["repeats"]
        if repeats < 1 or (args.steps is not None and args.steps < 1) or args.warmup < 0:
            raise ConfigurationError("--repeats and --steps must be >= 1, --warmup >= 0")
        cfg = RunConfig(
            steps=args.steps,
            repeats=repeats,
            warmup=args.warmup,
            samples=not args.no_samples,
            reference=not args.no_reference,
        )
        results = run(
            scenarios,
            backends(args.backend),
            variants,
            cfg,
            threads=args.threads,
            progress=args.progress,
            peers=args.peers,
            command="ofmpc " + shlex.join(sys.argv[1:]),
        )
    except ConfigurationError as exc:
        print(f"ofmpc bench: {exc}", file=sys.stderr)
        return 2
    print(report.table(results, wide=args.wide, show_targets=args.targets))
    _outputs(results, args.json, args.csv, args.plot)
    return 1 if has_errors(results) else 0


def _outputs(
    results: dict[str, Any], json_path: str | None, csv_path: str | None, plot_path: str | None
) -> None:
    from . import report

    if json_path:
        report.write_json(results, json_path)
        print(f"record: {json_path}")
    if csv_path:
        report.write_csv(results, csv_path)
        print(f"rows: {csv_path}")
    if plot_path:
        from .plot import plot_results

        try:
            plot_results(results, plot_path)
        except ImportError as exc:
            print(f"plot skipped: {exc} (pip install 'ofmpc[plot]')", file=sys.stderr)
        else:
            print(f"figure: {plot_path}")


def report_main(args: argparse.Namespace) -> int:
    """Run ``ofmpc bench report FILE``: re-render a saved JSON record.

    Prints the text table (or Markdown with ``--markdown``) and writes the ``--csv``,
    ``--plot`` and ``--json`` outputs asked for; with ``--no-samples`` the rewritten
    record leaves the per-step samples out.

    Parameters
    ----------
    args
        The parsed ``bench report`` arguments.

    Returns
    -------
    int
        The exit status: 0, or 2 when the file cannot be read or is not a record.
    """
    from . import report

    try:
        results = report.load_json(args.file)
    except (OSError, report.SchemaError) as exc:
        print(f"ofmpc bench report: {exc}", file=sys.stderr)
        return 2
    if args.markdown:
        print(report.markdown(results))
    else:
        print(report.table(results, wide=args.wide, show_targets=args.targets))
    _outputs(results, None, args.csv, args.plot)  # the figure needs the samples
    if args.json:
        if args.no_samples:
            for row in results["rows"]:
                row.pop("samples", None)
        _outputs(results, args.json, None, None)
    return 0


def _list() -> int:
    from ..solvers import available_backends, known_backends
    from .scenarios import GROUPS, SCENARIOS

    print("scenarios: " + ", ".join(SCENARIOS))
    for name, members in GROUPS.items():
        print(f"  group {name}: " + ", ".join(members))
    print("backends known: " + ", ".join(known_backends()))
    print("backends installed: " + ", ".join(available_backends(include_qpsolvers=True)))
    from ..solvers.registry import backend_notes

    for note in backend_notes(include_qpsolvers=True).values():
        print(f"  note: {note}")
    return 0
