"""Sphinx configuration of the ofmpc documentation (``nox -s docs``)."""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "src"))  # document the working tree, not an install
sys.path.insert(0, str(HERE))  # gallery_conf

import ofmpc  # noqa: E402

project = "ofmpc"
author = "ofmpc developers"
copyright = "ofmpc developers"  # noqa: A001
release = ofmpc.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]

exclude_patterns = ["_build", "auto_examples/*.ipynb", "auto_examples/*.py",
                    "auto_examples/*.zip", "auto_examples/*.json"]
templates_path = ["_templates"]
html_static_path: list[str] = []
html_theme = "alabaster"
html_theme_options = {
    "description": "Offset-free MPC on QP solvers",
    "fixed_sidebar": True,
    "page_width": "1100px",
    "sidebar_width": "230px",
}
html_title = f"ofmpc {release}"

# -- API reference -----------------------------------------------------------------------
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "inherited-members": False}
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # numpydoc renders the parameters; types live in annotations
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()

intersphinx_mapping = {
    "python": ("https://docs.python.org/3", None),
    "numpy": ("https://numpy.org/doc/stable/", None),
    "matplotlib": ("https://matplotlib.org/stable/", None),
    "pandas": ("https://pandas.pydata.org/docs/", None),
}
# Offline builds (CI without network) must not fail on -W: intersphinx only warns
# when an inventory cannot be fetched, so skip it unless asked.
if not os.environ.get("OFMPC_DOCS_INTERSPHINX"):
    intersphinx_mapping = {}

# -- gallery: the scripts of examples/, executed -------------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": "../examples",
    "gallery_dirs": "auto_examples",
    # every script except the pytest file, which is shown but not run (it calls pytest)
    "filename_pattern": r"/(?!test_)[^/]+\.py$",
    "reset_argv": "gallery_conf.reset_argv",
    "within_subsection_order": "gallery_conf.ExampleOrder",
    "download_all_examples": False,
    "remove_config_comments": True,
    "show_memory": False,
    "min_reported_time": 1,
    "abort_on_example_error": True,
    "matplotlib_animations": False,
}

warnings.filterwarnings("ignore", message="Matplotlib is currently using agg")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _skip_type_aliases(app, what, name, obj, skip, options):  # noqa: ANN001, ANN202
    """Type aliases (``Outcome = tuple[...]``) are not API objects; autodoc cannot sign them."""
    import types
    import typing

    if isinstance(obj, (types.GenericAlias, typing._GenericAlias)):  # type: ignore[attr-defined]
        return True
    return skip


def setup(app):  # noqa: ANN001, ANN201
    """Sphinx hook: connect the skip rule above."""
    app.connect("autodoc-skip-member", _skip_type_aliases)
