"""nox sessions: tests, lint, typecheck, bench, examples, docs; long checks: soak, mutants,
properties (the hypothesis dev profile; ``-- nightly`` for the nightly one)."""

import nox

nox.options.sessions = ["tests", "lint"]
nox.options.reuse_existing_virtualenvs = True


@nox.session
def tests(session: nox.Session) -> None:
    session.install(".[all]")
    session.env.update({"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"})
    session.run("pytest", "-q", *session.posargs)


_PINNED = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


@nox.session
def soak(session: nox.Session) -> None:
    """The 10^6-step soak with planted faults (about 70-120 s)."""
    session.install(".[all]")
    session.env.update(_PINNED)
    session.run("pytest", "-q", "-m", "slow", "-s", "tests/test_soak.py", *session.posargs)


@nox.session
def mutants(session: nox.Session) -> None:
    """Planted mutants of the controller, each to be caught by the suite's own checks."""
    session.install(".[all]")
    session.env.update(_PINNED)
    session.run("pytest", "-q", "-m", "slow", "-s", "tests/test_mutants.py", *session.posargs)


@nox.session
def properties(session: nox.Session) -> None:
    """The property suite under a longer hypothesis profile (``dev``; ``-- nightly``)."""
    session.install(".[all]")
    profile = session.posargs[0] if session.posargs else "dev"
    session.env.update({**_PINNED, "HYPOTHESIS_PROFILE": profile})
    session.run("pytest", "-q", "tests/properties", *session.posargs[1:])


@nox.session
def lint(session: nox.Session) -> None:
    session.install("ruff")
    session.run("ruff", "check", "src", "tests", "benchmarks", "examples", "noxfile.py")


@nox.session
def typecheck(session: nox.Session) -> None:
    session.install(".[all]", "mypy")
    session.run("mypy")


@nox.session
def bench(session: nox.Session) -> None:
    session.install(".[all]")
    session.run("ofmpc", "bench", *session.posargs)


@nox.session
def examples(session: nox.Session) -> None:
    session.install(".[all]")
    for script in sorted(__import__("pathlib").Path("examples").glob("*.py")):
        session.run("python", str(script), "--out", "out/examples")


@nox.session
def docs(session: nox.Session) -> None:
    """Build the HTML documentation, warnings as errors (runs the gallery: about 20 s)."""
    session.install(".[all,docs]")
    session.env.update({"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"})
    session.run("sphinx-build", "-W", "-b", "html", "docs", "docs/_build/html", *session.posargs)
