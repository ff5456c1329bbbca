"""Every row of ``ofmpc bench`` gives p99 and max beside the median (JSON, CSV, tables).

The figures are recomputed here from the record's own per-step samples, by hand (linear
interpolation between closest ranks, the maximum of the list), not with the bench's
statistics helper.
"""

from __future__ import annotations

import csv
import math

import pytest

from ofmpc.bench import report
from ofmpc.bench.cells import COLUMNS
from ofmpc.bench.markdown import MARKDOWN_COLUMNS
from ofmpc.bench.table import NARROW
from ofmpc.cli import main
from ofmpc.solvers import registry

needs_qp = pytest.mark.skipif(
    registry.default_qp_backend() is None, reason="no QP backend installed"
)


def quantile(values: list[float], q: float) -> float:
    """The q-quantile by linear interpolation between closest ranks."""
    xs = sorted(values)
    pos = q * (len(xs) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


def tails(samples_ns: list[int]) -> dict[str, float]:
    us = [ns / 1e3 for ns in samples_ns]
    return {"median": quantile(us, 0.5), "p99": quantile(us, 0.99), "max": max(us)}


def shown(cell: str, value: float) -> None:
    """A table cell shows ``value`` to its three significant figures."""
    assert float(cell) == pytest.approx(value, rel=6e-3, abs=1e-9), (cell, value)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tails")
    out = tmp / "run.json"
    rc = main(["bench", "--scenario", "paper-limits", "--scenario", "paper", "--backend", "qr",
               "--steps", "300", "--warmup", "10", "--repeats", "2", "--no-progress",
               "--no-reference", "--json", str(out), "--csv", str(tmp / "run.csv")])
    assert rc == 0
    data = report.load_json(out)
    with open(tmp / "run.csv", newline="", encoding="utf-8") as fh:
        csv_rows = {r["key"]: r for r in csv.DictReader(fh)}
    return data, csv_rows


@needs_qp
def test_json_and_csv_give_median_p99_and_max_of_the_samples(run):
    data, csv_rows = run
    rows = [r for r in data["rows"] if r["status"] == "ok"]
    assert {r["scenario"] for r in rows} == {"paper", "paper-limits"}
    for row in rows:
        step_ns = row["samples"]["step_ns"]
        assert len(step_ns) == 2 * 300 == row["step_us"]["n"]
        qp_mask = row["samples"]["qp_step"]
        assert len(qp_mask) == len(step_ns)
        expect = {"step_us": tails(step_ns)}
        qp_ns = [ns for ns, qp in zip(step_ns, qp_mask, strict=True) if qp]
        if row["scenario"] == "paper-limits":
            assert qp_ns, "the limits bind: some steps call the QP solver"
            expect["qp_step_us"] = tails(qp_ns)
        else:
            assert not qp_ns and row["qp_step_us"] is None
        flat = csv_rows[row["key"]]
        for name, figures in expect.items():
            for stat, value in figures.items():
                assert row[name][stat] == pytest.approx(value, rel=1e-12), (name, stat)
                assert float(flat[f"{name}.{stat}"]) == pytest.approx(value, rel=1e-12)


@needs_qp
def test_text_tables_show_p99_and_max_beside_the_median(run):
    data, _ = run
    narrow = report.table(data).splitlines()
    wide = report.table(data, wide=True).splitlines()
    header = next(line for line in narrow if line.startswith("scenario"))
    assert header.split()[4:7] == ["step", "p99", "max"]
    assert set(NARROW) <= {name for name, _ in COLUMNS}
    starts, pos = {}, 0
    for name, width in COLUMNS:  # the wide table's fixed-width cells
        starts[name] = (pos, pos + width)
        pos += width + 1
    for row in (r for r in data["rows"] if r["status"] == "ok"):
        step = tails(row["samples"]["step_ns"])
        line = next(t for t in narrow if t.startswith(row["scenario"] + " "))
        cells = dict(zip(header.split(), line.split(), strict=True))
        for col, stat in (("step", "median"), ("p99", "p99"), ("max", "max")):
            shown(cells[col], step[stat])
        line = next(t for t in wide if t.startswith(row["scenario"] + " "))
        cell = {name: line[a:b].strip() for name, (a, b) in starts.items()}
        for col, stat in (("step", "median"), ("p99", "p99"), ("max", "max")):
            shown(cell[col], step[stat])
        if row["scenario"] == "paper-limits":
            mask = row["samples"]["qp_step"]
            qp = tails([ns for ns, q in zip(row["samples"]["step_ns"], mask, strict=True) if q])
            for col, stat in (("qp-step", "median"), ("qp p99", "p99"), ("qp max", "max")):
                shown(cell[col], qp[stat])
    assert max(len(t) for t in narrow) <= 100


@needs_qp
def test_markdown_rows_give_median_p99_and_max(run):
    data, _ = run
    text = report.markdown(data)
    lines = text.splitlines()
    header = next(t for t in lines if t.startswith("| scenario | backend"))
    names = [c.strip() for c in header.strip("|").split("|")]
    heads = [h for h, _ in MARKDOWN_COLUMNS]
    assert names[3:] == heads
    for h in ("step med", "step p99", "step max", "QP-step med", "QP-step p99", "QP-step max"):
        assert h in heads
    for row in (r for r in data["rows"] if r["status"] == "ok"):
        line = next(t for t in lines if t.startswith(f"| {row['scenario']} |"))
        cells = dict(zip(names, (c.strip() for c in line.strip("|").split("|")), strict=True))
        step = tails(row["samples"]["step_ns"])
        shown(cells["step med"], step["median"])
        shown(cells["step p99"], step["p99"])
        shown(cells["step max"], step["max"])
