"""Sphinx configuration of the formation_lib documentation site (``make docs``).

Built offline from the lock: no intersphinx (the machines reach no documentation site), the
committed notebooks rendered as they are (never executed), MathJax from a package's files, and
a static site that opens from ``file://`` with its search.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(DOCS / "_ext"))

project = "formation_lib"
author = "formation_lib contributors"
copyright = "formation_lib contributors, MIT licence"  # noqa: A001 - Sphinx's name
release = version = "0.1.0"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "myst_nb",
    "formation_docs",
]

root_doc = "index"
exclude_patterns = ["_build", "**/.ipynb_checkpoints", "_templates"]
templates_path = ["_templates"]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}

# every cross-reference must resolve (-W turns a miss into an error)
nitpicky = True
nitpick_ignore_regex = [
    # Types of Python and of the third-party libraries that appear in signatures and docstrings:
    # their inventories (objects.inv) are on the web, which the build machines cannot reach.
    (r"py:.*", r"(collections\.abc|typing|os|pathlib|dataclasses|enum|concurrent|threading"
               r"|signal|contextlib|types)\..*"),
    (r"py:.*", r"(numpy|np|matplotlib|mpl|pandas|pd|cvxpy|cp|numba|scipy|dask|distributed"
               r"|pyarrow|ipywidgets|tqdm|nbformat)(\..*)?"),
    (r"py:class", r"(int|float|str|bool|bytes|object|dict|list|tuple|set|frozenset|type|None"
                  r"|Path|PathLike|Callable|Sequence|Mapping|Iterable|Iterator|Any)"),
    (r"py:(exc|class)", r"(ValueError|TypeError|RuntimeError|KeyError|OSError"
                        r"|KeyboardInterrupt|Exception|ArithmeticError|FloatingPointError)"),
]

# --- autodoc, autosummary, numpydoc
autosummary_generate = ["generated/api.rst"]  # the stubs themselves are not scanned
autosummary_imported_members = False
# A module's page documents its __all__ (its declared public API); a name a package re-exports
# from one of its modules is documented once, on the page of the module that defines it
# (docs/_ext/formation_docs.py, skip_reexport).
autodoc_default_options = {"members": True, "undoc-members": True, "member-order": "bysource"}
autodoc_typehints = "signature"
autodoc_mock_imports: list[str] = []
numpydoc_show_class_members = False  # autodoc lists the members; no second table
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False  # parameter types are prose ("ndarray, shape (n, 3)")
numpydoc_validation_checks: set[str] = set()

# --- MyST and myst-nb: render the committed outputs, never execute
nb_execution_mode = "off"
nb_merge_streams = True
nb_output_stderr = "show"
nb_ipywidgets_js: dict = {}  # the widgets' JavaScript would come from a CDN: offline, no
myst_enable_extensions = ["colon_fence", "deflist", "dollarmath"]
myst_heading_anchors = 3

# --- HTML: the pydata theme, MathJax from jupyter-server-mathjax's files
html_theme = "pydata_sphinx_theme"
html_title = "formation_lib"
html_static_path = ["_static"]
html_css_files = ["formation.css"]
html_show_sourcelink = False
html_copy_source = False
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "header_links_before_dropdown": 7,
    "use_edit_page_button": False,
    "navbar_end": ["theme-switcher", "navbar-icon-links"],
}
html_last_updated_fmt = None

# MathJax 2 as files (jupyter-server-mathjax's static folder), served from _static/mathjax/:
# the formulas of the docstrings render offline. Copied once into docs/generated/ (gitignored).
try:
    import jupyter_server_mathjax
except ImportError:  # the docs extra is not installed
    raise SystemExit("make docs needs the docs extra (jupyter-server-mathjax): make venv") from None
_MATHJAX = DOCS / "generated" / "static" / "mathjax"
if not (_MATHJAX / "MathJax.js").is_file():
    shutil.copytree(Path(jupyter_server_mathjax.__file__).parent / "static", _MATHJAX,
                    dirs_exist_ok=True)
html_static_path.append(str(_MATHJAX.parent))
mathjax_path = "mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full"
# the package ships MathJax's STIX-Web fonts only (not the TeX ones MathJax 2 prefers)
mathjax2_config = {
    "HTML-CSS": {"availableFonts": ["STIX-Web"], "preferredFont": "STIX-Web",
                 "webFont": "STIX-Web", "imageFont": None},
    "SVG": {"font": "STIX-Web"},
}
