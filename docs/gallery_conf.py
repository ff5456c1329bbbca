"""Callables of the sphinx-gallery configuration (importable, so Sphinx can cache the config)."""

from __future__ import annotations

import tempfile
from pathlib import Path

#: Order of the gallery: the paper first, then features, then testing.
ORDER = (
    "paper_figures",
    "constrained_tracking",
    "mimo_dead_times",
    "adaptive_tracking",
    "robustness_sweep",
    "test_your_controller",
)
_OUT = Path(tempfile.gettempdir()) / "ofmpc-gallery-out"


def reset_argv(gallery_conf: dict, script_vars: dict) -> list[str]:
    """Each example writes its files to a scratch directory, never into the source tree."""
    return ["--out", str(_OUT / Path(script_vars["src_file"]).stem)]


class ExampleOrder:
    """Sort key of the gallery's examples: :data:`ORDER`, then by file name."""

    def __init__(self, src_dir: str) -> None:
        self.src_dir = src_dir

    def __call__(self, filename: str) -> tuple[int, str]:
        stem = Path(filename).stem
        return (ORDER.index(stem) if stem in ORDER else len(ORDER), stem)

    def __repr__(self) -> str:
        return "ExampleOrder"
