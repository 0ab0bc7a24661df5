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
# Smart quotes, but no dashes: "--workers" in a heading or a docstring is an option, not an en dash.
smartquotes_action = "qe"

html_theme = "furo"
html_title = "gridnav"
html_static_path = ["_static"]
# Wide tables and code blocks scroll inside the content column instead of being cut off at its edge.
html_css_files = ["gridnav.css"]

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


# Attribute docstrings (``#: ...`` comments, a property's docstring) that open with a label, "Candidates kept per
# map by greedy and beam search: the top cells ...": napoleon reads a first line "X: text" as "type: description",
# so the label would show as a TYPE field. A label is prose, not a type: it has two words side by side (outside
# brackets and literals), calls something ("atomic_path()"), or is one whole ``literal``. A real type ("int",
# "tuple[int, ...] | None", "list of int", "int ``(n, 2)``") is left to napoleon.
_ATTRIBUTE_KINDS = {"attribute", "data", "property"}
_LITERAL_OR_ROLE = re.compile(r"``.+?``|:[\w:.+-]+:`.+?`|`.+?`")
_BRACKETED = re.compile(r"\([^()]*\)|\[[^\[\]]*\]")
_TWO_WORDS = re.compile(r"[\w'\u2019\"]\s+[\w'\u2019\"]")
_TYPE_OF_TYPE = re.compile(r"[\w.]+ of [\w.]+")


def _split_on_napoleons_colon(line: str) -> tuple[str, str] | None:
    """``line`` before and after the colon where napoleon splits an inline "type: description"; None: no colon."""
    from sphinx.ext.napoleon.docstring import _single_colon_regex, _xref_or_code_regex

    for i, part in enumerate(_xref_or_code_regex.split(line)):
        match = _single_colon_regex.search(part) if i % 2 == 0 else None
        if match:
            cut = len("".join(_xref_or_code_regex.split(line)[:i])) + match.start()
            return line[:cut], line[cut + 1:]
    return None


def _is_label(before: str) -> bool:
    text = before.strip()
    if not text:
        return False
    if _LITERAL_OR_ROLE.fullmatch(text) and text.startswith("``"):
        return True  # ``policy_kwargs["activation_fn"]``: ...
    if re.search(r"\w\(", text):
        return True  # a call: types are written with [], never ()
    rest = _LITERAL_OR_ROLE.sub("", text)
    while _BRACKETED.search(rest):
        rest = _BRACKETED.sub("", rest)
    rest = rest.strip()
    return bool(_TWO_WORDS.search(rest)) and not _TYPE_OF_TYPE.fullmatch(rest)


def _label_is_not_a_type(app, what, name, obj, options, lines: list[str]) -> None:
    """Break a labelled first line after its colon: napoleon then keeps "Label:" as prose (same paragraph)."""
    if what not in _ATTRIBUTE_KINDS:
        return
    first = next((i for i, line in enumerate(lines) if line.strip()), None)
    if first is None:
        return
    split = _split_on_napoleons_colon(lines[first])
    if split is None or not split[1].strip() or not _is_label(split[0]):
        return
    before, after = split
    lines[first:first + 1] = [before + ":", after.strip()]


def setup(app) -> None:
    # Before napoleon (priority 500) turns the Google sections into fields.
    app.connect("autodoc-process-docstring", _plain_text_to_rst, priority=400)
    app.connect("autodoc-process-docstring", _label_is_not_a_type, priority=450)
