"""The ``ofmpc`` command: ``demo``, ``info`` and (when present) ``bench`` and ``sweep``."""

from __future__ import annotations

import argparse
import importlib.util
import platform
import sys
from collections.abc import Sequence


def _info(_: argparse.Namespace) -> int:
    import numpy as np

    from . import __version__
    from .solvers import available_backends

    print(f"ofmpc {__version__}, Python {platform.python_version()}, numpy {np.__version__}")
    print("backends installed: " + ", ".join(available_backends(include_qpsolvers=True)))
    return 0


def _demo(args: argparse.Namespace) -> int:
    from . import demo

    return demo.main(out=args.out, plots=not args.no_plots, solver=args.solver)


def build_parser() -> argparse.ArgumentParser:
    """The parser of the ``ofmpc`` command: ``demo``, ``info``, and ``bench`` / ``sweep``.

    Returns
    -------
    argparse.ArgumentParser
        With one sub-command per tool; ``bench`` and ``sweep`` only where those subpackages
        are present.
    """
    parser = argparse.ArgumentParser(prog="ofmpc", description="Offset-free MPC toolkit")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="reproduce the paper's examples")
    demo.add_argument("which", choices=["paper"], help="which demo")
    demo.add_argument("--out", default="out", help="folder for the PNG figures (default: out)")
    demo.add_argument("--no-plots", action="store_true", help="print the table only")
    demo.add_argument("--solver", default="qr", help="backend (default: qr)")
    demo.set_defaults(func=_demo)
    info = sub.add_parser("info", help="versions and installed backends")
    info.set_defaults(func=_info)
    if importlib.util.find_spec(f"{__package__}.bench") is not None:
        from .bench.cli import add_parser

        add_parser(sub)
    if importlib.util.find_spec(f"{__package__}.sweep") is not None:
        from .sweep.cli import add_parser as add_sweep_parser

        add_sweep_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``ofmpc`` command (the console entry point).

    Parameters
    ----------
    argv
        The arguments without the program name; ``None`` reads ``sys.argv``.

    Returns
    -------
    int
        The exit status of the sub-command.
    """
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
