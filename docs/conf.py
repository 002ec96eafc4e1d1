"""Sphinx configuration of the proxsmc documentation site.

Build (warnings are errors):  python -m sphinx -W -b html docs docs/_build/html
Needs the docs extra:         pip install -e ".[docs]"
"""

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

# the tutorials run proxsmc in Jupyter kernels started from this process: they share one
# compiled-kernel cache (numba compiles on first use; the build's cost is mostly that), kept
# between builds in docs/_build unless PROXSMC_CACHE_DIR is set already
os.environ.setdefault("PROXSMC_CACHE_DIR", str(HERE / "_build" / "proxsmc-cache"))
# one generic kernel serves every tutorial (every plant, law and sensor): compiled once per
# cache, instead of a specialized kernel per kind of run (the same bits either way)
os.environ.setdefault("PROXSMC_KERNELS", "generic")

import proxsmc  # noqa: E402

project = "proxsmc"
author = "the proxsmc developers"
copyright = "the proxsmc developers, MIT license"
release = proxsmc.__version__
version = release

extensions = [
    "myst_nb",  # MyST Markdown pages and tutorials executed at build time
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",  # the numpy-style docstrings
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",  # source links: each documented object links to its code
    "sphinxcontrib.bibtex",
    "proxsmc_docs",  # the generated reference pages (docs/_ext/proxsmc_docs.py)
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb"}
exclude_patterns = ["_build", "examples", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints"]

html_theme = "furo"
html_title = f"proxsmc {release}"
html_static_path = []
# a sub-string match of ambiguous short names (q, u...) in docstring types is not an error
suppress_warnings = ["ref.python"]

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# tutorials: executed on every build (no stored outputs); a cell that raises fails the build
nb_execution_mode = "force"
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

bibtex_bibfiles = ["references.bib"]
bibtex_default_style = "unsrt"

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"undoc-members": False}
napoleon_numpy_docstring = True
napoleon_google_docstring = False
napoleon_use_rtype = False
napoleon_use_ivar = True  # "Attributes" sections as fields (dataclasses list them as members)
autodoc_inherit_docstrings = False  # no third-party docstrings (gymnasium's Env.step...)
