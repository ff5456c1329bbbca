"""nox sessions: tests, lint, typecheck, bench, examples, docs."""

import nox

nox.options.sessions = ["tests", "lint"]
nox.options.reuse_existing_virtualenvs = True


@nox.session
def tests(session: nox.Session) -> None:
    session.install(".[all]")
    session.env.update({"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"})
    session.run("pytest", "-q", *session.posargs)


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
