"""mkdocs-gallery's configuration script (mkdocs.yml: ``plugins: gallery: conf_script``).

Each ``docs/examples/plot_*.py`` runs with ``TORCHFEM_EXAMPLE_OUT`` set to the folder of its
generated page, ``docs/gallery/<example>/``: what it writes (result directories, STL, WAV, PNG)
is copied into the site beside the page (``gallery/<example>/index.html``), so the page links
and plays it by its bare name, and nothing an example writes is committed.

The size is the examples' own switch: ``TORCHFEM_EXAMPLE_SMALL=1`` (CI, ``.ci/run``) runs them
at the reduced size of the tests, without it at the gallery's full size. mkdocs-gallery skips an
example whose source did not change (an ``.md5`` beside its page); a build at the other size
than the last one forgets those, so no page shows pictures of the other size.
"""

import os
from pathlib import Path

GALLERY = Path(__file__).resolve().parents[1] / "gallery"  # mkdocs.yml: gallery_dirs


def _size() -> str:
    return "small" if os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1" else "full"


def _forget_other_size() -> None:
    stamp = GALLERY / "size.txt"
    if stamp.is_file() and stamp.read_text().strip() != _size():
        for md5 in GALLERY.glob("*.md5"):
            md5.unlink()
    GALLERY.mkdir(parents=True, exist_ok=True)
    stamp.write_text(_size() + "\n")


def _example_output(gallery_conf, file) -> None:
    """Before each example (``file``, its source; None on entering the folder): its files go to
    its page's folder, named relative to the example's folder, where mkdocs-gallery runs it (so
    the paths the page prints are ``../gallery/...``, not the build machine's)."""
    if file is not None:
        out = os.path.relpath(GALLERY / Path(file).stem, Path(file).parent)
        os.environ["TORCHFEM_EXAMPLE_OUT"] = out


_forget_other_size()
conf = {"reset_modules": ("matplotlib", _example_output)}
