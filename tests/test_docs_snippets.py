"""The code blocks of README.md and of docs/ run, as a reader would run them.

Extraction is generic: every fenced ```python block of README.md and every
``.. code-block:: python`` of docs/**/*.rst.  The blocks of one file run in order in one
namespace (a later block may use what an earlier one defined), in a scratch directory.
A block meant as a fragment is marked on the line before it: ``<!-- no-test -->`` in
Markdown, ``.. no-test`` (an rst comment) in the docs.

A missing optional package (a solver, pandas, matplotlib) skips the file with the
install hint; any other exception fails, naming the file and line of the block.

``pytest -m slow tests/test_docs_snippets.py`` also builds the whole site with warnings
as errors (about 20-30 s: it runs the gallery).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import textwrap
import traceback
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MD_FENCE = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.M | re.S)
MD_SKIP = "<!-- no-test -->"
RST_SKIP = ".. no-test"
OPTIONAL = ("pandas", "matplotlib", "hypothesis", "daqp", "osqp", "clarabel", "proxsuite",
            "qpsolvers")


@dataclass
class Block:
    path: Path
    line: int
    code: str


def markdown_blocks(path: Path) -> list[Block]:
    """The ```python blocks of a Markdown file, without those marked ``<!-- no-test -->``."""
    text = path.read_text(encoding="utf-8")
    blocks = []
    for match in MD_FENCE.finditer(text):
        before = text[: match.start()].rstrip().splitlines()
        if before and before[-1].strip() == MD_SKIP:
            continue
        line = text.count("\n", 0, match.start()) + 2
        blocks.append(Block(path, line, match.group(1)))
    return blocks


def rst_blocks(path: Path) -> list[Block]:
    """The ``.. code-block:: python`` blocks of an rst file, without those after ``.. no-test``."""
    lines = path.read_text(encoding="utf-8").splitlines()
    blocks = []
    i = 0
    while i < len(lines):
        if lines[i].strip() in (".. code-block:: python", ".. code-block:: python3"):
            start = i
            indent = len(lines[i]) - len(lines[i].lstrip())
            j = i + 1
            while j < len(lines) and (not lines[j].strip() or lines[j].lstrip().startswith(":")
                                      and len(lines[j]) - len(lines[j].lstrip()) > indent):
                j += 1  # blank lines and options of the directive
            body = []
            while j < len(lines) and (
                not lines[j].strip() or len(lines[j]) - len(lines[j].lstrip()) > indent
            ):
                body.append(lines[j])
                j += 1
            previous = [x.strip() for x in lines[:start] if x.strip()]
            if not (previous and previous[-1] == RST_SKIP):
                blocks.append(Block(path, start + 1, textwrap.dedent("\n".join(body))))
            i = j
        else:
            i += 1
    return blocks


def documents() -> list[Path]:
    docs = sorted((ROOT / "docs").rglob("*.rst")) if (ROOT / "docs").is_dir() else []
    skip = {"_build", "generated", "auto_examples", "_templates"}
    docs = [p for p in docs if not skip & set(p.relative_to(ROOT / "docs").parts)]
    return [ROOT / "README.md", *docs]


def blocks_of(path: Path) -> list[Block]:
    return markdown_blocks(path) if path.suffix == ".md" else rst_blocks(path)


@pytest.fixture
def scratch(tmp_path, monkeypatch):
    """Run in a scratch directory with a non-interactive matplotlib."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    yield tmp_path
    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")


def test_extraction_is_generic(tmp_path):
    md = tmp_path / "x.md"
    md.write_text("text\n```python\na = 1\n```\n<!-- no-test -->\n```python\nb = c\n```\n"
                  "```bash\nls\n```\n")
    assert [b.code for b in markdown_blocks(md)] == ["a = 1\n"]
    rst = tmp_path / "x.rst"
    rst.write_text("T\n=\n\n.. code-block:: python\n\n    a = 1\n\n    b = a\n\ntext\n\n"
                   ".. no-test\n\n.. code-block:: python\n\n    c = d\n")
    blocks = rst_blocks(rst)
    assert len(blocks) == 1 and blocks[0].code.strip() == "a = 1\n\nb = a"
    assert blocks[0].line == 4


@pytest.mark.parametrize("path", documents(), ids=lambda p: str(p.relative_to(ROOT)))
def test_code_blocks_run(path, scratch):
    blocks = blocks_of(path)
    if not blocks:
        pytest.skip("no python block")
    namespace: dict = {"__name__": "__docs__"}
    for block in blocks:
        where = f"{block.path.relative_to(ROOT)}:{block.line}"
        try:
            exec(compile(block.code, where, "exec"), namespace)  # noqa: S102
        except ImportError as exc:
            name = getattr(exc, "name", None) or ""
            if name.split(".")[0] in OPTIONAL or "pip install" in str(exc):
                pytest.skip(f"{where}: optional package missing: {exc}")
            raise
        except Exception:
            pytest.fail(f"the block at {where} failed:\n{block.code}\n{traceback.format_exc()}")


@pytest.mark.slow
def test_docs_build_without_warnings(tmp_path):
    """The whole site, as ``nox -s docs`` builds it (warnings are errors)."""
    pytest.importorskip("sphinx")
    pytest.importorskip("numpydoc")
    pytest.importorskip("sphinx_gallery")
    src = tmp_path / "repo"
    shutil.copytree(ROOT / "docs", src / "docs",
                    ignore=shutil.ignore_patterns("_build", "generated", "auto_examples"))
    shutil.copytree(ROOT / "examples", src / "examples")
    shutil.copytree(ROOT / "src", src / "src", ignore=shutil.ignore_patterns("__pycache__"))
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               PYTHONPATH=str(src / "src"))
    run = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
         str(src / "docs"), str(tmp_path / "html")],
        capture_output=True, text=True, env=env, timeout=600,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert (tmp_path / "html" / "auto_examples" / "index.html").exists()


OWNED_DOCUMENTED = ("models.py", "plotting/__init__.py", "plotting/step.py",
                    "plotting/trajectory.py", "plotting/_common.py", "signals.py",
                    "simulation.py", "trajectory.py")


@pytest.mark.parametrize("name", OWNED_DOCUMENTED)
def test_public_definitions_have_docstrings(name):
    """Every public module, class, function and method of these modules is documented."""
    import ast

    path = ROOT / "src" / "ofmpc" / name
    tree = ast.parse(path.read_text(encoding="utf-8"))
    missing = [] if ast.get_docstring(tree) else ["module"]

    def visit(body, prefix):
        for node in body:
            if not isinstance(node, (ast.FunctionDef, ast.ClassDef)) or node.name.startswith("_"):
                continue
            decorators = {getattr(d, "id", getattr(d, "attr", "")) for d in node.decorator_list}
            if decorators & {"overload", "setter"}:
                continue
            if not ast.get_docstring(node):
                missing.append(f"{prefix}{node.name} (line {node.lineno})")
            if isinstance(node, ast.ClassDef):
                visit(node.body, f"{node.name}.")

    visit(tree.body, "")
    assert not missing, f"{name}: undocumented public definitions: {missing}"


@pytest.mark.parametrize("name", OWNED_DOCUMENTED)
def test_docstring_examples_run(name, scratch):
    """The ``>>>`` examples of these modules (``+SKIP`` ones are fragments)."""
    import doctest
    import importlib

    dotted = name[:-3].replace("/__init__", "").replace("/", ".")
    module = importlib.import_module(f"ofmpc.{dotted}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
