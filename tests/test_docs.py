"""The docs site builds with Sphinx, warnings as errors: broken links, anchors, cross-references and docstrings fail.

The same build as ``sphinx-build -W --keep-going -b html docs docs/_build/html``, into a temporary directory, once
for the module: the tests of the built HTML below read that build. It needs the ``docs`` extra (in ``dev``); without
it those tests are skipped, saying so. The README is not part of the site (GitHub renders it), so its own links into
``docs/`` are checked here too, and so is the width of its code blocks.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
MISSING = [name for name in ("sphinx", "myst_parser", "furo") if importlib.util.find_spec(name) is None]
needs_docs_extra = pytest.mark.skipif(
    bool(MISSING), reason=f"the docs extra is not installed (missing {', '.join(MISSING)}): pip install -e \".[docs]\"")

#: The widest code-block line, in characters, that furo's content column shows whole. furo's column is 46em of the
#: body font (``$content-width``, 16 px: 736 px); a code block's text is ``--code-font-size``, 81.25% of it (13 px),
#: inside 0.875rem of padding on each side (``$code-spacing-horizontal``: 708 px left); a monospace character is
#: 0.6em wide (SFMono, Menlo, DejaVu Sans Mono, Liberation Mono: 7.8 px). 708 / 7.8 = 90.8: 90 characters.
CODE_COLUMN = 90
#: What furo's own sources say, in the order of the derivation above (checked against the installed furo).
FURO_LAYOUT = {"content_width_em": 46.0, "code_font_scale": 0.8125, "code_padding_rem": 0.875}
MONOSPACE_ADVANCE_EM = 0.6

FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})(?P<info>.*)$")
#: Fences whose content is a directive's, not code shown to readers (``{toctree}``, ``{eval-rst}``, ...).
CODE_DIRECTIVES = {"code-block", "code", "sourcecode"}


def pages() -> list[Path]:
    return [ROOT / "README.md", *sorted(p for p in DOCS.rglob("*.md") if "_build" not in p.parts)]


def code_block_lines(page: Path):
    """(line number, line, indent of its fence) of every line inside a fenced code block of ``page``."""
    fence = None
    for number, line in enumerate(page.read_text().splitlines(), 1):
        match = FENCE.match(line)
        if fence is None:
            if match:
                info = match["info"].strip()
                directive = re.match(r"\{([\w-]+)\}", info)
                fence = (match["fence"][0], len(match["fence"]), len(match["indent"]),
                         directive is None or directive[1] in CODE_DIRECTIVES)
            continue
        char, length, indent, is_code = fence
        if match and match["fence"][0] == char and len(match["fence"]) >= length and not match["info"].strip():
            fence = None
        elif is_code:
            yield number, line, indent


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The built site's HTML directory (the build must pass: warnings are errors)."""
    if MISSING:
        pytest.skip(f"the docs extra is not installed (missing {', '.join(MISSING)}): pip install -e \".[docs]\"")
    out = tmp_path_factory.mktemp("docs")
    result = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
         "-d", str(out / "doctrees"), str(DOCS), str(out / "html")],
        cwd=ROOT, capture_output=True, text=True, timeout=900,
    )
    assert result.returncode == 0, f"sphinx-build failed:\n{result.stdout}\n{result.stderr}"
    return out / "html"


@needs_docs_extra
def test_docs_build_without_warnings(site):
    for page in ("index", "results/index", "api/index"):
        assert (site / f"{page}.html").is_file(), page


def test_readme_links_resolve():
    text = (ROOT / "README.md").read_text()
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    local = [t for t in targets if "://" not in t]
    assert local, "the README links to no page of docs/"
    missing = [t for t in local if not (ROOT / t).exists()]
    assert not missing, f"README.md links to files that do not exist: {missing}"


def test_code_blocks_fit_the_column():
    """No code-block line of README.md or docs/ is wider than furo's content column (it would be cut off)."""
    too_wide = []
    for page in pages():
        for number, line, indent in code_block_lines(page):
            width = len(line.expandtabs(4)) - indent
            if width > CODE_COLUMN:
                where = f"{page.relative_to(ROOT).as_posix()}:{number}"
                too_wide.append(f"{where}: {width} characters: {line.strip()[:60]}")
    assert not too_wide, (f"code-block lines wider than the docs' column of {CODE_COLUMN} characters (wrap them: "
                          "a trailing \\ for shell commands, arguments for Python):\n" + "\n".join(too_wide))


def test_code_column_matches_furo():
    """CODE_COLUMN follows from the installed furo's layout (a furo release that changes it is noticed here)."""
    if importlib.util.find_spec("furo") is None:
        pytest.skip("furo is not installed")
    styles = Path(importlib.util.find_spec("furo").origin).parent / "assets" / "styles"
    try:
        layout = (styles / "variables" / "_layout.scss").read_text()
        fonts = (styles / "variables" / "_fonts.scss").read_text()
        code = (styles / "content" / "_code.sass").read_text()
    except FileNotFoundError as error:
        pytest.skip(f"furo's style sources are not where this test looks: {error}")
    scale_name = re.search(r"--code-font-size:\s*var\((--[\w-]+)\)", fonts)[1]
    found = {
        "content_width_em": float(re.search(r"\$content-width:\s*([\d.]+)em", layout)[1]),
        "code_font_scale": float(re.search(re.escape(scale_name) + r":\s*([\d.]+)%", fonts)[1]) / 100,
        "code_padding_rem": float(re.search(r"\$code-spacing-horizontal:\s*([\d.]+)rem", code)[1]),
    }
    assert found == FURO_LAYOUT, f"furo's layout changed: {found}; recompute CODE_COLUMN"
    usable_em = found["content_width_em"] - 2 * found["code_padding_rem"]  # rem = em of the body at 100%
    assert int(usable_em / (found["code_font_scale"] * MONOSPACE_ADVANCE_EM)) == CODE_COLUMN


@needs_docs_extra
def test_wide_tables_scroll_inside_the_column(site):
    """The site's own CSS is linked from every page, and makes wide tables scroll instead of being cut off."""
    css = site / "_static" / "gridnav.css"
    assert css.is_file(), "docs/_static/gridnav.css is not in the built site (html_static_path)"
    rules = re.sub(r"/\*.*?\*/", "", css.read_text(), flags=re.S)
    table_rule = re.search(r"\.table-wrapper[^{]*\{([^}]*)\}", rules)
    assert table_rule and "overflow-x: auto" in table_rule[1], "gridnav.css does not scroll .table-wrapper"
    for page in ("index", "results/beyond", "api/attacks"):
        html = (site / f"{page}.html").read_text()
        assert re.search(r'<link[^>]+href="[./]*_static/gridnav\.css', html), f"{page}.html does not link gridnav.css"
    beyond = (site / "results" / "beyond.html").read_text()
    wide = re.search(r'<div class="table-wrapper[^"]*">\s*<table[^>]*>.*?McNemar p vs paper', beyond, re.S)
    assert wide, "the 11-column table of results/beyond is not inside furo's scrolling table-wrapper"


def attribute_entries(html: str) -> dict[str, str]:
    """id -> the HTML of each documented data, attribute or property entry of an API page."""
    return {m[2]: m[0] for m in re.finditer(
        r'<dl class="py (data|attribute|property)">\s*<dt[^>]*\bid="([^"]+)".*?</dd></dl>', html, re.S)}


def text(html: str) -> str:
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", "", html)).strip()


@needs_docs_extra
def test_labelled_attribute_docstrings_have_no_type_field(site):
    """``#: Label: text`` is prose: napoleon must not read "Label" as the attribute's type (docs/conf.py)."""
    expected = {
        "api/attacks.html": {
            "attacks.search.DEFAULT_TOP_M":
                "Candidates kept per map by greedy and beam search: the top cells by the paper’s score.",
        },
        "api/gridnav_env.html": {"gridnav_env.grid.ACTION_COSTS":
                                 "Cost of each action: 1 for a straight move, sqrt(2) for a diagonal one."},
    }
    type_field = re.compile(r'<dt class="field-\w+">Type<span class="colon">:</span></dt>\s*<dd[^>]*>(.*?)</dd>', re.S)
    for page, docstrings in expected.items():
        entries = attribute_entries((site / page).read_text())
        for name, docstring in docstrings.items():
            assert name in entries, f"{page} does not document {name}"
            assert not type_field.search(entries[name]), f"{name} shows a Type field in {page}"
            assert docstring in text(entries[name]), f"{name}'s text in {page}: {text(entries[name])!r}"
    prose_types = []  # no entry anywhere shows a sentence as its type
    for page in sorted((site / "api").glob("*.html")):
        for name, entry in attribute_entries(page.read_text()).items():
            for field in type_field.findall(entry):
                if re.match(r"[A-Z][a-z]+ [a-z]+ ", text(field)):
                    prose_types.append(f"{name}: {text(field)!r}")
    assert not prose_types, "attributes whose label napoleon shows as a Type:\n" + "\n".join(prose_types)


@needs_docs_extra
def test_options_keep_their_double_dash(site):
    """``--workers`` in a heading or a docstring stays two hyphens (no smartquotes en dash: "–workers")."""
    mangled = [f"{page.relative_to(site)}: {m[0]!r}" for page in sorted(site.rglob("*.html"))
               for m in re.finditer(r".{0,30}\u2013[a-z][\w-]*", page.read_text())]
    assert not mangled, "options rendered with an en dash:\n" + "\n".join(mangled[:20])
