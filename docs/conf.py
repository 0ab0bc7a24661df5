"""Sphinx configuration of the gridnav docs: MyST Markdown pages, the furo theme, autodoc of the docstrings.

Build (warnings are errors, as in ``tests/test_docs.py``)::

    sphinx-build -W --keep-going -b html docs docs/_build/html
"""

from __future__ import annotations

import importlib.metadata
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the packages of this checkout, installed or not

project = "gridnav"
author = "the gridnav authors"
copyright = "the gridnav authors"
try:
    release = version = importlib.metadata.version("gridnav")
except importlib.metadata.PackageNotFoundError:  # a checkout that is not installed
    release = version = "unknown"

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon"]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build", "data", "figures"]
root_doc = "index"

# MyST: ``page.md#a-heading`` links resolve to the heading's anchor, and a broken one is a warning.
myst_heading_anchors = 3

html_theme = "furo"
html_title = "gridnav"
html_static_path: list[str] = []

# autodoc and napoleon: the docstrings are Google style.
napoleon_google_docstring = True
napoleon_numpy_docstring = False
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
# Documented here is what the package itself says: methods gridnav does not document itself (GridNavEnv.step,
# say) do not inherit the docstrings of Gymnasium or torch, which are written for those projects' own docs.
autodoc_inherit_docstrings = False
autodoc_default_options = {"show-inheritance": True}

# Two plain-text habits of the docstrings that reStructuredText reads otherwise (rules, not exceptions):
# a plural "s" right after an inline literal (``GridMap``s), and several parameters described together in Args,
# one of them **kwargs ("victim, top_k, **scorer_params:").
_GROUPED_ARGS = re.compile(r"^(\s+\w[\w, ]*, )(\*{1,2})(\w+:)")


def _close_literal(parts: list[str], k: int) -> str:
    """The two backquotes that close literal ``parts[k]``, and an escaped space if a letter follows them."""
    return "``\\ " if parts[k + 1][:1].isalpha() else "``"


def _plain_text_to_rst(app, what, name, obj, options, lines: list[str]) -> None:
    for i, line in enumerate(lines):
        parts = line.split("``")
        if len(parts) > 2 and len(parts) % 2 == 1:  # balanced literals: odd parts are their contents
            line = "".join(
                part + ("" if k == len(parts) - 1 else _close_literal(parts, k) if k % 2 else "``")
                for k, part in enumerate(parts)
            )
        lines[i] = _GROUPED_ARGS.sub(lambda m: m[1] + m[2].replace("*", "\\*") + m[3], line)


def setup(app) -> None:
    # Before napoleon (priority 500) turns the Google sections into fields.
    app.connect("autodoc-process-docstring", _plain_text_to_rst, priority=400)
