"""The output folder of a sweep, written as it goes so a killed sweep loses no finished row.

::

    OUT/study.json                    the study's source text, digest and size
    OUT/parts/part-000123.parquet     the rows of one finished chunk (written atomically)
    OUT/runs.parquet                  every row, one per run (written when the sweep ends)
    OUT/summary.md, OUT/figures/      the report (``ofmpc sweep report OUT`` redraws it)

Parquet needs ``pyarrow`` (``pip install "ofmpc[sweep]"``); without it the tables are CSV.
Rows whose chunk was lost with its worker (``outcome == "lost"``) are run again by a resume.
"""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..exceptions import ConfigurationError
from .metrics import METRIC_COLUMNS, PATH_COLUMNS, STATUS_COLUMNS, TIMING_COLUMNS
from .study import Study, from_source

ID_COLUMNS = ("run", "tuning", "sample", "seed", "study")


def _pandas() -> Any:
    try:
        import pandas as pd
    except ImportError:
        raise ImportError('the sweep needs pandas: pip install "ofmpc[sweep]"') from None
    return pd


def table_format() -> str:
    """``"parquet"`` when pyarrow is installed, else ``"csv"``."""
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return "csv"
    return "parquet"


def order_columns(columns: Sequence[str], study: Study) -> list[str]:
    """Ids, tuning keys, drawn values, metrics, timings, outcome, error."""
    first = [*ID_COLUMNS, *study.grid]
    last = [*METRIC_COLUMNS, *TIMING_COLUMNS, "outcome", "error"]
    middle = [c for c in columns if c not in first and c not in last]
    return [c for c in first if c in columns] + middle + [c for c in last if c in columns]


class Store:
    """Rows of one study in folder ``out``."""

    def __init__(self, out: str | Path, study: Study | None = None) -> None:
        self.out = Path(out)
        self.parts = self.out / "parts"
        self.study = study if study is not None else load_study_of(self.out)
        self.fmt = table_format()

    def open(self, resume: bool) -> None:
        """Create the folder; on ``resume`` check it holds the same study.

        Without ``resume``, refuse a folder that already holds rows.
        """
        meta = self.out / "study.json"
        if meta.exists():
            found = json.loads(meta.read_text()).get("digest")
            if resume and found != self.study.digest:
                raise ConfigurationError(
                    f"--resume: {self.out} holds another study (digest {found}, this study "
                    f"{self.study.digest}); use another --out"
                )
            if not resume and self.has_rows():
                raise ConfigurationError(
                    f"--out: {self.out} already holds the rows of a sweep; pass --resume to "
                    "continue it or choose another folder"
                )
        self.parts.mkdir(parents=True, exist_ok=True)
        kind, text = self.study.source
        payload = {
            "name": self.study.name,
            "digest": self.study.digest,
            "kind": kind,
            "source": text,
            "runs": self.study.n_runs,
        }
        _atomic_write_text(meta, json.dumps(payload, indent=1))

    def has_rows(self) -> bool:
        """True when the folder already holds rows (parts or a merged table)."""
        return any(self.parts.glob("part-*")) or any(self.out.glob("runs.*"))

    def write_part(self, rows: list[dict[str, Any]]) -> None:
        """Write the rows of one chunk, atomically (a temporary file renamed)."""
        if not rows:
            return
        pd = _pandas()
        df = pd.DataFrame(rows)
        first = min(r["run"] for r in rows)
        name = self.parts / f"part-{first:07d}-{len(rows)}-{uuid.uuid4().hex[:8]}.{self.fmt}"
        tmp = name.with_suffix(".tmp")
        if self.fmt == "parquet":
            df.to_parquet(tmp, index=False)
        else:
            df.to_csv(tmp, index=False)
        os.replace(tmp, name)

    def read(self) -> Any:
        """Every row written so far (the consolidated table and the parts), one per run."""
        pd = _pandas()
        frames = []
        for path in [*sorted(self.out.glob("runs.*")), *sorted(self.parts.glob("part-*"))]:
            if path.suffix == ".parquet":
                frames.append(pd.read_parquet(path))
            elif path.suffix == ".csv":
                frames.append(pd.read_csv(path, keep_default_na=False, na_values=[""]))
        frames = [f for f in frames if len(f)]
        if not frames:
            return pd.DataFrame(columns=list(ID_COLUMNS))
        df = pd.concat(frames, ignore_index=True)
        if "outcome" in df:  # a lost row never hides the row of its run that came later
            df = df.sort_values("outcome", key=lambda o: o != "lost", kind="stable")
        df = df.drop_duplicates("run", keep="last").sort_values("run", ignore_index=True)
        if "error" in df:  # empty in every row: CSV reads it back as NaN floats
            df["error"] = [v if isinstance(v, str) else "" for v in df["error"]]
        return restore_dtypes(df[order_columns(list(df.columns), self.study)], self.study)

    def done(self) -> set[int]:
        """Runs that have a row (a lost chunk's rows do not count: they are run again)."""
        df = self.read()
        if "outcome" in df:
            df = df[df["outcome"] != "lost"]
        return set(int(r) for r in df["run"])

    def consolidate(self) -> Any:
        """Write ``runs.parquet`` (or ``runs.csv``) with every row, then drop the parts."""
        df = self.read()
        target = self.out / f"runs.{self.fmt}"
        tmp = target.with_suffix(".tmp")
        if self.fmt == "parquet":
            df.to_parquet(tmp, index=False)
        else:
            df.to_csv(tmp, index=False)
        os.replace(tmp, target)
        for old in self.out.glob("runs.*"):
            if old != target and old.suffix in (".parquet", ".csv"):
                old.unlink()
        for part in self.parts.glob("part-*"):
            part.unlink()
        return df


def restore_dtypes(df: Any, study: Study) -> Any:
    """Integer and boolean columns as such again where no row lacks them.

    Rows of failed runs have no metrics, and a table that held them reads back as floats and
    objects.
    """
    ints = [*ID_COLUMNS[:4], "fallbacks", *STATUS_COLUMNS, *PATH_COLUMNS]
    ints += [k for k, values in study.grid.items() if all(type(v) is int for v in values)]
    for col in df.columns:
        if df[col].isna().any():
            continue
        if col in ints and df[col].dtype != "int64":
            df[col] = df[col].astype("int64")
        elif col in ("offset_free", "within_limits") and df[col].dtype != bool:
            df[col] = df[col].astype(bool)
    return df


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def load_study_of(out: str | Path) -> Study:
    """The study whose rows are in ``out`` (from its ``study.json``)."""
    meta = Path(out) / "study.json"
    if not meta.is_file():
        raise ConfigurationError(f"{out}: not the output of a sweep (no study.json)")
    data = json.loads(meta.read_text())
    return from_source(data["kind"], data["source"], where=str(meta))


def load_results(out: str | Path) -> Any:
    """The rows of the sweep in folder ``out`` as a pandas ``DataFrame``, one per run."""
    return Store(out).read()
