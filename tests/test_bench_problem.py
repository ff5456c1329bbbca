"""``ofmpc bench`` on the user's own problem, the 100-column report and its recommendation."""

from __future__ import annotations

import textwrap

import pytest

from ofmpc import bench
from ofmpc.bench import recommend, report
from ofmpc.cli import main
from ofmpc.exceptions import ConfigurationError

TINY = ["--steps", "40", "--warmup", "5", "--no-progress"]

PROBLEM = '''
import numpy as np
import ofmpc
from ofmpc.models import ARXModel

model = ARXModel(A=[[[-0.8]]], B=[[[0.2]]], dt=1.0)
limits = ofmpc.Limits(du_min=-0.2, du_max=0.2)

def controller_factory(solver, **options):
    return ofmpc.MPC(model, N=8, Nu=3, limits=limits, solver=solver, **options)

plant = ARXModel(A=[[[-0.78]]], B=[[[0.22]]], dt=1.0)
reference = lambda steps: np.where(np.arange(steps) % 20 < 10, 0.0, 1.5)
'''


def write(tmp_path, text, name="my_problem.py"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


# -- the recommendation from constructed rows ----------------------------------------------
def row(backend, median, repeats=(), dev=1e-9, nopt=0, status="ok", scenario="s", label="default"):
    out = {"kind": "ofmpc", "scenario": scenario, "backend": backend, "settings_label": label,
           "status": status, "steps": 100, "repeats": max(1, len(repeats))}
    if status == "ok":
        out |= {"step_us": {"median": median}, "repeat_median_us": list(repeats) or [median],
                "deviation": {"max": dev}, "violation": 0.0, "nonoptimal_steps": nopt}
    return out


def say(*rows):
    return recommend.recommendation({"rows": list(rows)})


def test_fastest_passing_backend_beyond_the_noise():
    line = say(row("osqp", 20.0, (19.5, 20.5)), row("daqp", 10.0, (9.8, 10.3)),
               row("slow", 40.0, (40.0, 41.0)))
    assert line == ("recommended: daqp, 10 us/step, 100% ahead of osqp: "
                    "beyond the noise (spread 5.1%)")


def test_overlapping_repeats_are_within_the_noise():
    line = say(row("a", 10.0, (9.0, 11.5)), row("b", 10.5, (10.0, 11.0)))
    assert "a, 10 us/step, 5.0% ahead of b: within the noise" in line


def test_long_names_drop_the_spread_to_stay_on_100_columns():
    line = say(row("qpsolvers:daqp", 1234.0, (1230.0, 1240.0)),
               row("qpsolvers:osqp", 2468.0, (2460.0, 2470.0)))
    assert len(line) <= 100 and line.endswith(": beyond the noise")


def test_one_repeat_leaves_the_noise_unknown():
    line = say(row("a", 10.0), row("b", 12.0))
    assert line.endswith("20% ahead of b: noise unknown, try --repeats 3")


def test_inaccurate_fallback_and_failed_rows_are_not_recommended():
    rows = [row("fast", 5.0, dev=1e-2), row("flaky", 6.0, nopt=2), row("broken", 1.0,
            status="error"), row("ok", 9.0), row("missing", 0, status="skipped")]
    rows[2]["error"] = "boom"
    assert say(*rows) == "recommended: ok, 9 us/step; the only backend that passed"
    assert say(row("fast", 5.0, dev=1e-2)).startswith("recommended: none")


def test_a_backend_failing_one_scenario_is_out_everywhere():
    rows = [row("a", 5.0, scenario="x"), row("a", 5.0, scenario="y", dev=1.0),
            row("b", 8.0, scenario="x"), row("b", 8.0, scenario="y")]
    assert say(*rows).startswith("recommended: b, 8 us/step; the only")


def test_several_scenarios_compare_on_the_shared_ones():
    rows = [row("qr", 1.0, scenario="free"),  # the only row there: no choice, not compared
            row("qr", 12.0, scenario="x"), row("daqp", 8.0, scenario="x"),
            row("qr", 12.0, scenario="y"), row("daqp", 12.5, scenario="y")]
    ranked = recommend.candidates({"rows": rows})
    assert [c.label for c in ranked] == ["daqp", "qr"]
    assert [c.median_us for c in ranked] == pytest.approx([10.0, 12.0])  # geometric means
    assert say(*rows).startswith("recommended: daqp, 10 us/step, 20% ahead of qr:")


# -- the user's problem from Python and from a file ----------------------------------------
def test_problem_file_end_to_end(tmp_path, capsys):
    path = write(tmp_path, PROBLEM)
    out = tmp_path / "run.json"
    rc = main(["bench", "--problem", str(path), *TINY, "--repeats", "2", "--backend", "qr",
               "--backend", "daqp", "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    data = report.load_json(out)
    assert {r["scenario"] for r in data["rows"]} == {"my_problem"}
    assert all(r["status"] in ("ok", "skipped") for r in data["rows"])
    lines = text.rstrip().splitlines()
    assert max(len(line) for line in lines) <= 100, max(lines, key=len)
    assert "target" not in text.lower() and "issue" not in text.lower()
    assert lines[-1] == f"record: {out}"  # the table ends with the recommendation
    assert lines[-3].startswith("pass: dev <=")
    assert lines[-2].startswith("recommended: ")
    if len([r for r in data["rows"] if r["status"] == "ok"]) == 2:
        assert "the noise (spread" in lines[-2]


def test_targets_only_on_request(tmp_path, capsys):
    path = write(tmp_path, PROBLEM)
    assert main(["bench", "--problem", str(path), *TINY, "--backend", "qr", "--targets"]) == 0
    assert "targets" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("text", "missing"),
    [
        ("plant = 1\nreference = 1.0\n", "controller_factory"),
        ("def controller_factory(s):\n    pass\nreference = 1.0\n", "plant"),
        ("", "controller_factory, plant, reference"),
    ],
)
def test_bad_problem_file_names_what_is_missing(tmp_path, capsys, text, missing):
    path = write(tmp_path, text)
    with pytest.raises(ConfigurationError, match=f"does not define {missing} "):
        bench.load_problem(path)
    assert main(["bench", "--problem", str(path), *TINY]) == 2
    assert f"does not define {missing}" in capsys.readouterr().err


def test_problem_file_errors(tmp_path):
    with pytest.raises(ConfigurationError, match="no such file"):
        bench.load_problem(tmp_path / "absent.py")
    with pytest.raises(ConfigurationError, match="ZeroDivisionError"):
        bench.load_problem(write(tmp_path, "x = 1 / 0\n"))
    bad = PROBLEM + "\ndef controller_factory(solver, **options):\n    return 42\n"
    with pytest.raises(ConfigurationError, match="returned int, expected an ofmpc.MPC"):
        bench.load_problem(write(tmp_path, bad))


def test_problem_from_python_and_short_reference():
    ns: dict = {}
    exec(PROBLEM, ns)  # noqa: S102 - the test's own problem text
    sc = bench.problem(ns["controller_factory"], ns["plant"], 1.0, steps=30, name="mine")
    assert (sc.N, sc.Nu, sc.constrained, sc.name) == (8, 3, True, "mine")
    results = bench.run(sc, backends=["qr"], cfg=bench.RunConfig(steps=30, warmup=5))
    (r,) = results["rows"]
    assert r["status"] == "ok" and r["steps"] == 30
    with pytest.raises(ConfigurationError, match="reference: has 10 samples, the run needs 30"):
        bench.problem(ns["controller_factory"], ns["plant"], [1.0] * 10, steps=30)


def test_quick_suite_report_fits_100_columns_and_recommends(capsys):
    assert main(["bench", "--suite", "quick", *TINY, "--no-reference"]) == 0
    lines = capsys.readouterr().out.rstrip().splitlines()
    assert max(len(line) for line in lines) <= 100, max(lines, key=len)
    assert not any("target" in line.lower() or "issue" in line.lower() for line in lines)
    assert lines[-1].startswith("recommended: ")
    assert "noise unknown, try --repeats 3" in lines[-1] or "the only backend" in lines[-1]


def test_peers_are_refused_with_a_problem(tmp_path, capsys):
    path = write(tmp_path, PROBLEM)
    assert main(["bench", "--problem", str(path), *TINY, "--peers", str(tmp_path)]) == 2
    assert "leave --peers out with --problem" in capsys.readouterr().err
    assert main(["bench", "--problem", str(path), "--scenario", "paper", *TINY]) == 2
    assert "--problem replaces --scenario" in capsys.readouterr().err


def test_settings_reach_the_factory_as_keywords(tmp_path):
    path = write(tmp_path, PROBLEM)
    out = tmp_path / "run.json"
    rc = main(["bench", "--problem", str(path), *TINY, "--backend", "qr", "--settings",
               "fast_path=false", "--json", str(out)])
    (r,) = report.load_json(out)["rows"]
    assert rc == 0 and r["status"] == "ok" and r["settings_label"] == "fast_path=false"
    assert r["paths"].get("fast", 0.0) == 0.0  # the option did reach the controller
