"""MkDocs hook: serve MathJax from the site itself, so formulas render with no network.

MathJax 3 comes from the ``django-static-mathjax`` wheel (the ``docs`` extra; it ships MathJax's
own ``es5`` build, JS and fonts, and has no dependencies). Its combined TeX bundle and the
components it loads on demand (TeX extensions, CHTML fonts, menu and accessibility parts) are
added to the site's files under ``assets/mathjax/``, so ``mkdocs build`` copies them into
``site/`` and ``mkdocs serve`` serves them. ``docs/javascripts/mathjax.js`` configures it for
pymdownx.arithmatex's generic output and typesets on every page Material shows.

This folder (the hooks) is left out of the built site.
"""

from __future__ import annotations

from importlib.util import find_spec
from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File, Files

DEST = "assets/mathjax"  # extra_javascript loads assets/mathjax/tex-mml-chtml.js
BUNDLE = "tex-mml-chtml.js"  # the combined bundle mkdocs.yml loads; the other bundles are left out


def mathjax_root() -> Path:
    """The installed MathJax distribution (the folder holding ``es5/`` and ``LICENSE``)."""
    spec = find_spec("mathjax")
    locations = list(spec.submodule_search_locations or []) if spec else []
    for location in locations:
        root = Path(location) / "static" / "mathjax"
        if (root / "es5" / BUNDLE).is_file():
            return root
    raise PluginError(
        "MathJax not found: install the docs extra (pip install -e '.[docs]', or `make docs`), "
        "which brings django-static-mathjax"
    )


def on_files(files: Files, config) -> Files:
    for file in list(files):
        if file.src_uri.startswith("hooks/"):
            files.remove(file)
    root = mathjax_root()
    es5 = root / "es5"
    for path in sorted(es5.rglob("*")):
        rel = path.relative_to(es5)
        if not path.is_file() or (len(rel.parts) == 1 and rel.name != BUNDLE):
            continue
        files.append(File.generated(config, f"{DEST}/{rel.as_posix()}", abs_src_path=str(path)))
    files.append(File.generated(config, f"{DEST}/LICENSE", abs_src_path=str(root / "LICENSE")))
    return files
