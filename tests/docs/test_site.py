"""The documentation site as a reader sees it.

The site is built once (``mkdocs build --strict`` from a copy of mkdocs.yml and docs/ in a
temporary folder, its gallery at the reduced size of CI, ``TORCHFEM_EXAMPLE_SMALL=1``), served on
a local port, and its pages are opened in headless Chromium (``--dump-dom``: the DOM after the
page's scripts ran). Checked: every formula is typeset by the MathJax the site serves itself (no
raw ``\\(``/``\\[`` left, no TeX error, nothing fetched from outside), the API pages' doctest
examples are code blocks, the home page's example runs and prints what it says, and every
gallery page shows the pictures its example drew (the glockenspiel's also plays its WAV).

Chromium is Debian's ``chromium`` package (``.ci/run`` installs it); without it the browser
checks skip and say so.
"""

from __future__ import annotations

import functools
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from html.parser import HTMLParser
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # a site build with its gallery (2-3 CPU-minutes), pages in a browser

ROOT = Path(__file__).resolve().parents[2]
BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
VOID = {
    "area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source",
    "track", "wbr",
}  # fmt: skip


def _browser() -> str:
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    pytest.skip(
        "no headless browser: install Debian's chromium (apt-get install chromium; .ci/run "
        "does) to check how the built pages render"
    )


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site, built once for this module with ``mkdocs build --strict``. It builds from a
    copy of mkdocs.yml and docs/ (the packages linked in), so the gallery the build generates
    lands in the copy and the working tree's docs/gallery, perhaps of the other size, is left
    alone."""
    pytest.importorskip("mkdocs", reason="the docs extra is not installed")
    work = tmp_path_factory.mktemp("docs")
    shutil.copy(ROOT / "mkdocs.yml", work)
    shutil.copytree(
        ROOT / "docs", work / "docs", ignore=shutil.ignore_patterns("gallery", "__pycache__")
    )
    for package in ("torchfem", "designs", "fabrication", "cli"):
        (work / package).symlink_to(ROOT / package, target_is_directory=True)
    out = work / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "TORCHFEM_EXAMPLE_SMALL": "1"}
    env.pop("TORCHFEM_EXAMPLE_OUT", None)  # each example writes beside its page
    build = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(out)],
        cwd=work, env=env, capture_output=True, text=True, timeout=1500,
    )  # fmt: skip
    assert build.returncode == 0, build.stdout[-5000:] + build.stderr[-5000:]
    return out


class _Handler(SimpleHTTPRequestHandler):
    misses: list[str]

    def log_message(self, format, *args):
        """Keep the test's output free of one line per request."""

    def send_error(self, code, message=None, explain=None):
        self.misses.append(f"{code} {self.path}")
        super().send_error(code, message, explain)


@pytest.fixture(scope="module")
def server(site):
    """The built site on a local port: (base URL, the requests that found nothing)."""
    misses: list[str] = []
    handler = type("Handler", (_Handler,), {"misses": misses})
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(handler, directory=site))
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}", misses
    httpd.shutdown()
    httpd.server_close()


@pytest.fixture(scope="module")
def dom(server):
    """``dom(page)``: the page's DOM (``page`` like ``"topopt/"``) after its scripts ran."""
    browser = _browser()
    base, _ = server
    cache: dict[str, str] = {}

    def load(page: str) -> str:
        if page not in cache:
            with tempfile.TemporaryDirectory() as profile:
                run = subprocess.run(
                    [browser, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                     "--no-default-browser-check", "--disable-extensions",
                     f"--user-data-dir={profile}", "--virtual-time-budget=15000",
                     "--dump-dom", f"{base}/{page}"],
                    capture_output=True, text=True, timeout=120,
                )  # fmt: skip
            assert run.returncode == 0 and "</html>" in run.stdout, run.stderr[-2000:]
            cache[page] = run.stdout
        return cache[page]

    return load


class _Page(HTMLParser):
    """What a reader sees in a page: its visible text, its code blocks, its typeset formulas."""

    HIDDEN = {"script", "style", "noscript", "template", "textarea", "title", "head"}

    def __init__(self, html: str):
        super().__init__(convert_charrefs=True)
        self.stack: list[tuple[str, set[str]]] = []
        self.text: list[str] = []  # visible text outside code and typeset math
        self.blocks: list[list[str]] = []  # each <pre>'s text, with its ancestors' classes
        self.block_classes: list[set[str]] = []
        self.formulas = 0  # .arithmatex elements
        self.typeset = 0  # ... with an mjx-container inside
        self.errors: list[str] = []  # MathJax's TeX errors (mjx-merror)
        self.feed(html)
        self.close()

    def _inside(self, tags) -> bool:
        return any(tag in tags for tag, _ in self.stack)

    def _classes(self) -> set[str]:
        return set().union(*(classes for _, classes in self.stack)) if self.stack else set()

    def handle_starttag(self, tag, attrs):
        if tag in VOID:
            return
        attrs = dict(attrs)
        classes = set((attrs.get("class") or "").split())
        if "arithmatex" in classes:
            self.formulas += 1
        if tag == "mjx-container" and "arithmatex" in self._classes():
            if not self._inside({"mjx-container"}):
                self.typeset += 1
        if tag == "mjx-merror":
            self.errors.append(attrs.get("data-mjx-error") or "TeX error")
        if tag == "pre":
            self.blocks.append([])
            self.block_classes.append(self._classes() | classes)
        self.stack.append((tag, classes))

    def handle_endtag(self, tag):
        for i in range(len(self.stack) - 1, -1, -1):
            if self.stack[i][0] == tag:
                del self.stack[i:]
                return

    def handle_data(self, data):
        if self._inside(self.HIDDEN):
            return
        if self._inside({"pre"}):
            self.blocks[-1].append(data)
        elif not self._inside({"code", "mjx-container"}):
            self.text.append(data)

    @property
    def visible(self) -> str:
        return " ".join(self.text)

    def code_blocks(self) -> list[tuple[str, set[str]]]:
        return [("".join(b), c) for b, c in zip(self.blocks, self.block_classes, strict=True)]


def _pages_with_math(site: Path) -> list[str]:
    pages = []
    for html in sorted(site.rglob("index.html")):
        if 'class="arithmatex"' in html.read_text(encoding="utf-8"):
            rel = html.parent.relative_to(site).as_posix()
            pages.append("" if rel == "." else f"{rel}/")
    return pages


def test_formulas_are_typeset_by_the_sites_own_mathjax(site, dom, server):
    pages = _pages_with_math(site)
    assert {"", "compliance/", "topopt/"} <= set(pages), pages
    assert (site / "assets/mathjax/tex-mml-chtml.js").is_file()
    problems = []
    for page in pages:
        seen = _Page(dom(page))
        raw = re.findall(r"\\[(\[].{0,40}", seen.visible)
        if seen.formulas == 0 or seen.typeset != seen.formulas or raw or seen.errors:
            problems.append(
                f"{page or 'home'}: {seen.typeset}/{seen.formulas} formulas typeset, "
                f"raw TeX {raw[:3]}, errors {seen.errors[:3]}"
            )
    assert not problems, "\n".join(problems)
    _, misses = server
    assert not misses, misses  # every script, style and font a page asked for was there


def test_pages_fetch_nothing_from_outside(site):
    outside = re.compile(
        r"<(?:script|link|img|iframe|source)\b[^>]*\b(?:src|href)=\"(?:https?:)?//"
    )
    found = []
    for html in sorted(site.rglob("*.html")):
        for match in outside.finditer(html.read_text(encoding="utf-8")):
            found.append(f"{html.relative_to(site)}: {match.group(0)}")
    assert not found, "\n".join(found[:10])


def test_api_doctest_examples_are_code_blocks(dom):
    html = dom("api/torchfem/")
    seen = _Page(html)
    assert ">>>" not in seen.visible  # no doctest line left as text (Markdown's nested quotes)
    assert "<blockquote" not in html
    blocks = seen.code_blocks()
    # Assembler.scaled_values' "Example" section and io.write_atomic's bare doctest
    for line in (">>> g = Grid((2, 1))", '>>> write_atomic(folder / "a.txt", "hello")'):
        hits = [(text, classes) for text, classes in blocks if line in text]
        assert hits, f"{line!r} is in no code block"
        text, classes = hits[0]
        assert "highlight" in classes, classes
        assert "\n>>> " in text  # one doctest line per line, not run together
    assert html.count('<span class="gp">&gt;&gt;&gt; </span>') > 50  # lexed as pycon: prompts


def test_api_field_tables_put_descriptions_in_their_column(site):
    """``name : description`` entries: the text lands in the Description column (numpydoc would
    read it as the type), the type comes from the signature, and no Sphinx role shows raw."""
    html = (site / "api" / "torchfem" / "index.html").read_text(encoding="utf-8")
    start = html.index('id="torchfem.Elasticity"')
    rows = re.findall(r'<tr class="doc-section-item">(.*?)</tr>', html[start:], flags=re.S)
    cells = [
        re.sub(r"<[^>]+>", "", c).strip() for c in re.findall(r"<td[^>]*>(.*?)</td>", rows[0], re.S)
    ]
    assert cells[:3] == ["mesh", "Mesh", "a Mesh or Grid."], cells
    for page in ("api/torchfem", "api/designs", "api/fabrication"):
        text = (site / page / "index.html").read_text(encoding="utf-8")
        assert ":class:" not in text and ":func:" not in text, page


def test_home_page_example_runs(site, dom):
    source = (ROOT / "docs/index.md").read_text(encoding="utf-8")
    blocks = re.findall(r"^```python\n(.*?)^```", source, flags=re.S | re.M)
    assert len(blocks) == 1, "the home page has one Python example"
    (example,) = blocks
    run = subprocess.run(
        [sys.executable, "-c", example], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.strip() == "compliance 203.1925"  # what its last comment says
    home = _Page(dom(""))
    assert any("SensitivityFilter(grid" in text for text, _ in home.code_blocks())
    assert "make demo" in "".join(text for text, _ in home.code_blocks())
    html = (site / "index.html").read_text(encoding="utf-8")
    for image in re.findall(r'<img [^>]*src="([^"]+)"', html):
        assert (site / image).is_file(), image
    assert re.search(r'<img [^>]*src="gallery/plot_lbracket_bridge/', html)  # the example's
    for page in ("compliance/", "appearance/", "material/", "frequency/", "mass/", "domain/"):
        assert f'href="{page}"' in html, page


# The capabilities, one gallery page each (more may come; each must show its pictures)
GALLERY = (
    "plot_mbb", "plot_lbracket_bridge", "plot_cantilever3d", "plot_material_l0_vs_l2",
    "plot_appearance_bridge", "plot_appearance_scenarios", "plot_glockenspiel", "plot_bell",
    "plot_make_it_stand", "plot_stress_lbracket", "plot_twoscale_beam", "plot_shape_edit",
)  # fmt: skip


def test_gallery_pages_show_the_pictures_their_examples_drew(site):
    from matplotlib.image import imread

    built = site.parent / "docs" / "examples"  # the copy the site was built from
    examples = sorted(path.stem for path in built.glob("plot_*.py"))
    assert set(GALLERY) <= set(examples), set(GALLERY) - set(examples)
    index = (site / "gallery" / "index.html").read_text(encoding="utf-8")
    problems = []
    for name in examples:
        page = site / "gallery" / name / "index.html"
        if not page.is_file() or f'href="{name}/"' not in index:
            problems.append(f"{name}: no page in the gallery")
            continue
        sources = re.findall(r'<img [^>]*src="([^"]+)"', page.read_text(encoding="utf-8"))
        drawn = [src for src in sources if f"mkd_glr_{name}_" in src]
        if not drawn:
            problems.append(f"{name}: shows no picture its example drew")
        for src in drawn:
            path = page.parent / src
            if not path.is_file():
                problems.append(f"{name}: {src} is not in the site")
            elif imread(path)[..., :3].std() < 0.02:
                problems.append(f"{name}: {src} is blank")
    assert not problems, "\n".join(problems)


def test_glockenspiel_page_plays_the_wav_its_example_wrote(site, dom):
    from scipy.io import wavfile

    page = site / "gallery" / "plot_glockenspiel" / "index.html"
    sources = re.findall(r'<audio [^>]*src="([^"]+)"', page.read_text(encoding="utf-8"))
    assert "melody.wav" in sources, sources
    for src in sources:
        rate, pcm = wavfile.read(page.parent / src)  # served beside the page
        assert rate == 44100 and len(pcm) > rate, src
    assert "<audio" in dom("gallery/plot_glockenspiel/")
