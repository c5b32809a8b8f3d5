"""The pictures and numbers of docs/exports.md: each exported file opened in the program it is for.

The files come from the toolkit's own commands (``torchfem run compliance`` and ``torchfem
export``): an MBB beam 240 mm wide for the laser cutter (SVG, DXF) and a 3D cantilever for the
printer and the CAD system (STL, STEP). Each file is then opened in a real program, on a virtual
X display (Xvfb), and the program's window is photographed (ImageMagick's ``import``):

* ``exports_inkscape.png``: Inkscape with the SVG open, the drawing selected (its size in mm in the
  toolbar); the numbers from ``inkscape --query-all``, headless.
* ``exports_prusaslicer.png``: PrusaSlicer's G-code viewer on the STL sliced headless
  (``prusa-slicer --export-gcode``, 100 % infill so that the filament is the part's volume);
  the numbers from ``--info`` (size, manifold, volume) and the G-code's statistics.
* ``exports_librecad.png``: LibreCAD with the DXF open (zoom auto), and below it the status bar
  after Select All (entities and total length); ``exports_openscad.png``: OpenSCAD's render of
  the DXF extruded to the plate's thickness; the numbers from the STL OpenSCAD writes of it.
* ``exports_freecad.png``: FreeCAD with the STEP open and Part > Check geometry run on it; the
  numbers from ``freecadcmd`` (solids, validity, volume, bounding box) and from that panel.

Needs the Debian packages ``inkscape prusa-slicer openscad librecad freecad xvfb imagemagick
xdotool locales``, and the locale en_US.UTF-8 (PrusaSlicer's window refuses to
start without it: ``sed -i 's/^# *en_US.UTF-8/en_US.UTF-8/' /etc/locale.gen && locale-gen``).
The window manipulations (pan, zoom, clicks) are at fixed pixel positions for these designs on
these screen sizes; a different design may need them moved.

Usage::

    python benchmarks/export_screenshots.py [--work out/exports] [--images docs/images]
        [--reuse] [--json report.json]

``--reuse`` keeps result directories already in ``--work`` (the two optimizations take about
three minutes on two cores); everything else is redone each time.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# the console script of this environment (the commands a user types)
TORCHFEM = [shutil.which("torchfem", path=str(Path(sys.executable).parent)) or "torchfem"]
PROGRAMS = ("inkscape", "prusa-slicer", "openscad", "librecad", "freecadcmd", "freecad")
HELPERS = ("Xvfb", "xdotool", "import")
PACKAGES = ("inkscape", "prusa-slicer", "openscad", "librecad", "freecad", "xvfb", "imagemagick")
PACKAGES += ("xdotool",)  # the versions the page reports; `locales` for en_US.UTF-8

MBB = ["--problem", "mbb", "--nelx", "120", "--nely", "40", "--max-iter", "100"]
CANTILEVER = ["--problem", "cantilever", "--nelx", "48", "--nely", "16", "--nelz", "12"]
CANTILEVER += ["--max-iter", "60"]
MBB_EXPORT = ["--width-mm", "240", "--kerf-mm", "0.15", "--thickness-mm", "3"]
CANTILEVER_EXPORT = ["--cell-size-mm", "2"]
# solid infill so the extruded filament is the part's volume; no skirt (it is not the part);
# PLA's density for the grams
SLICE = ["--fill-density", "100%", "--fill-pattern", "rectilinear", "--skirts", "0"]
SLICE += ["--filament-density", "1.24"]
WIDTH, HEIGHT = 1100, 720


# --------------------------------------------------------------------------------------------
# running things


def run(cmd, *, env=None, cwd=None, timeout=900, check=True) -> subprocess.CompletedProcess:
    out = subprocess.run(
        [str(c) for c in cmd], env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout
    )
    if check and out.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed ({out.returncode}):\n{out.stderr}")
    return out


def program_env(home: Path, display: str | None = None) -> dict:
    """A fresh home per program (first-run dialogs are the same every time) and a UTF-8 locale."""
    shutil.rmtree(home, ignore_errors=True)
    (home / "runtime").mkdir(parents=True)
    (home / "runtime").chmod(0o700)
    env = {
        "HOME": str(home),
        "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
        "XDG_RUNTIME_DIR": str(home / "runtime"),
        "LANG": "en_US.UTF-8",
        "LC_ALL": "en_US.UTF-8",
        # FreeCAD's start page is a QtWebEngine view, which will not start as root sandboxed
        "QTWEBENGINE_DISABLE_SANDBOX": "1",
        "NO_AT_BRIDGE": "1",
    }
    if display:
        env["DISPLAY"] = display
    return env


@contextmanager
def xvfb(width=WIDTH, height=HEIGHT):
    """A virtual X display (with GLX, for the OpenGL views); yields its name, e.g. ``:3``."""
    read, write = os.pipe()
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", f"{width}x{height}x24",
         "+extension", "GLX", "-nolisten", "tcp"],
        pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    os.close(write)
    try:
        with os.fdopen(read) as f:
            number = f.readline().strip()
        if not number:
            raise RuntimeError("Xvfb did not start")
        yield f":{number}"
    finally:
        proc.terminate()
        proc.wait(10)


@contextmanager
def gui(cmd, env, log: Path):
    """Start a GUI program in its own process group; stop that group (and only it) afterwards."""
    with open(log, "w") as f:
        proc = subprocess.Popen(
            [str(c) for c in cmd], env=env, stdout=f, stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip
    try:
        yield proc
    finally:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(15)
        except ProcessLookupError:
            pass
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)


def xdo(env, *args) -> str:
    return run(["xdotool", *args], env=env, check=False, timeout=60).stdout.strip()


def wait_window(env, name: str, proc, timeout=120) -> str:
    """The id of the first visible window whose title matches the regular expression ``name``."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        ids = xdo(env, "search", "--onlyvisible", "--name", name).split()
        if ids:
            return ids[0]
        if proc.poll() is not None:
            raise RuntimeError(f"the program exited ({proc.returncode}) before a window {name!r}")
        time.sleep(0.5)
    raise RuntimeError(f"no window {name!r} after {timeout} s")


def drag(env, button: int, start, end, steps=10):
    """Drag with a mouse button in small moves (OpenGL views follow motion events, not jumps)."""
    xdo(env, "mousemove", *map(str, start), "mousedown", str(button))
    time.sleep(0.3)
    for s in range(1, steps + 1):
        x = start[0] + (end[0] - start[0]) * s // steps
        y = start[1] + (end[1] - start[1]) * s // steps
        xdo(env, "mousemove", str(x), str(y))
        time.sleep(0.1)
    xdo(env, "mouseup", str(button))


def screenshot(env, path: Path) -> Path:
    run(["import", "-window", "root", path], env=env, timeout=60)
    return path


def save_png(source: Path | bytes, target: Path, *, max_kb=150) -> dict:
    """Write a screenshot as a 256-colour PNG (GUI screenshots have few colours), after checking
    it is not blank: a uniform picture (black window, empty canvas) raises."""
    from PIL import Image

    image = Image.open(io.BytesIO(source) if isinstance(source, bytes) else source)
    image = image.convert("RGB")
    pixels = np.asarray(image)
    # the most common colour covers less than 90 % of a real screenshot
    _, counts = np.unique(pixels.reshape(-1, 3), axis=0, return_counts=True)
    if counts.max() > 0.9 * counts.sum():
        share = counts.max() / counts.sum()
        raise RuntimeError(f"{target.name}: the screenshot is blank ({share:.0%} one colour)")
    buf = io.BytesIO()
    image.quantize(256, method=Image.Quantize.MAXCOVERAGE, dither=Image.Dither.NONE).save(
        buf, "PNG", optimize=True
    )
    if len(buf.getvalue()) > max_kb * 1024:
        raise RuntimeError(f"{target.name}: {len(buf.getvalue()) // 1024} kB > {max_kb} kB")
    target.write_bytes(buf.getvalue())
    return {"path": target.name, "size_px": list(image.size),
            "kB": round(len(buf.getvalue()) / 1024, 1)}  # fmt: skip


def versions() -> dict:
    out = {}
    for pkg in PACKAGES:
        q = run(["dpkg-query", "-W", "-f", "${Version}", pkg], check=False)
        out[pkg] = q.stdout.strip() if q.returncode == 0 else None
    out["inkscape --version"] = run(["inkscape", "--version"], check=False).stdout.strip()
    head = run(["prusa-slicer", "--help"], check=False).stdout
    out["prusa-slicer --help"] = next((ln for ln in head.splitlines() if "PrusaSlicer" in ln), "")
    out["openscad --version"] = run(["openscad", "--version"], check=False).stderr.strip()
    return out


# --------------------------------------------------------------------------------------------
# the files, made by the toolkit's commands


def make_files(work: Path, reuse: bool) -> dict:
    made = {}
    for name, problem, export, files in (
        ("mbb", MBB, MBB_EXPORT, ("svg", "dxf", "stl", "step")),
        ("cantilever", CANTILEVER, CANTILEVER_EXPORT, ("stl", "step")),
    ):
        result = work / name
        cmd = [*TORCHFEM, "run", "compliance", *problem, "--no-progress", "--no-plot"]
        cmd += ["--out", result, "--json"]
        if not (reuse and (result / "result.json").exists()):
            shutil.rmtree(result, ignore_errors=True)
            print("$ torchfem " + " ".join(map(str, cmd[1:])), flush=True)
            summary = json.loads(run(cmd, cwd=ROOT).stdout)
            print(f"  {summary['iterations']} iterations, c = {summary['compliance']:.4f}")
        outputs = [a for ext in files for a in (f"--{ext}", work / f"{name}.{ext}")]
        cmd = [*TORCHFEM, "export", result, *outputs, *export, "--json"]
        print("$ torchfem " + " ".join(map(str, cmd[1:])), flush=True)
        report = json.loads(run(cmd, cwd=ROOT).stdout)
        made[name] = {f["format"]: f for f in report["files"]}
        made[name]["grid_shape"] = report["grid_shape"]
        made[name]["cell_size_mm"] = report["cell_size_mm"]
    return made


def mesh_numbers(path: Path) -> dict:
    import trimesh

    mesh = trimesh.load(path)
    lo, hi = mesh.bounds
    return {"volume_mm3": float(mesh.volume), "size_mm": (hi - lo).tolist(),
            "watertight": bool(mesh.is_watertight)}  # fmt: skip


# --------------------------------------------------------------------------------------------
# Inkscape: the SVG


def inkscape(work: Path, images: Path, made: dict) -> dict:
    svg = work / "mbb.svg"
    env = program_env(work / "home" / "inkscape")
    rows = run(["inkscape", "--query-all", svg], env=env).stdout.split()
    boxes = {r.split(",")[0]: [float(v) for v in r.split(",")[1:]] for r in rows}
    px = 25.4 / 96  # Inkscape answers in CSS pixels
    x, y, w, h = boxes["cut"]
    # the page, as Inkscape sees it: its PNG export of the page at 254 dpi, 10 px per mm
    from PIL import Image

    page_png = work / "inkscape_page.png"
    run(["inkscape", "--export-type=png", "--export-area-page", "--export-dpi=254",
         f"--export-filename={page_png}", svg], env=env)  # fmt: skip
    page = [n / 10 for n in Image.open(page_png).size]
    # headless render (Inkscape's own PNG export): the cut paths must show
    png = work / "inkscape_export.png"
    run(["inkscape", "--export-type=png", f"--export-width={WIDTH}", "--export-background=white",
         "--export-background-opacity=1", f"--export-filename={png}", svg], env=env)  # fmt: skip
    drawn = np.asarray(Image.open(png).convert("RGB")).min(axis=2) < 200
    numbers = {
        "drawing_mm": [w * px, h * px],
        "drawing_origin_mm": [x * px, y * px],
        "paths": sum(1 for k in boxes if k.startswith("part")),
        "page_mm_at_0.1": page,
        "export_png_drawn_pixels": int(drawn.sum()),
    }
    with xvfb(WIDTH + 100, HEIGHT + 40) as display:
        env = program_env(work / "home" / "inkscape", display)
        with gui(["inkscape", svg], env, work / "inkscape.log") as proc:
            win = wait_window(env, "Inkscape", proc)
            time.sleep(8)  # the document and its toolbars settle
            size = (str(WIDTH + 100), str(HEIGHT + 40))
            xdo(env, "windowmove", win, "0", "0", "windowsize", win, *size)
            time.sleep(3)
            xdo(env, "mousemove", "600", "400")
            xdo(env, "key", "5")  # zoom to the page
            time.sleep(1)
            xdo(env, "key", "ctrl+a")  # select all: the toolbar shows X, Y, W, H in mm
            time.sleep(3)
            shot = screenshot(env, work / "inkscape_gui.png")
    numbers["image"] = save_png(shot, images / "exports_inkscape.png")
    return numbers


# --------------------------------------------------------------------------------------------
# PrusaSlicer: the STL


def _gcode_stats(gcode: str) -> dict:
    def value(key):
        m = re.search(rf"^; {re.escape(key)} = (.+)$", gcode, re.M)
        return m.group(1).strip() if m else None

    return {
        "filament_mm": float(value("filament used [mm]")),
        "filament_cm3": float(value("filament used [cm3]")),
        "filament_g": float(value("filament used [g]")),
        "print_time": value("estimated printing time (normal mode)"),
        "layers": gcode.count(";LAYER_CHANGE"),
        "layer_height_mm": float(value("layer_height")),
        "first_layer_height_mm": float(value("first_layer_height")),
        "nozzle_mm": float(value("nozzle_diameter")),
        "filament_diameter_mm": float(value("filament_diameter")),
        "bed_shape": value("bed_shape"),
    }


def _info(text: str) -> dict:
    return {k: v.strip() for k, v in re.findall(r"^(\w+) = (.*)$", text, re.M)}


def prusaslicer(work: Path, images: Path, made: dict) -> dict:
    env = program_env(work / "home" / "prusa-slicer")
    datadir = ["--datadir", work / "home" / "prusa-slicer" / "data"]
    numbers = {}
    for name in ("cantilever", "mbb"):
        info = _info(
            run(["prusa-slicer", *datadir, "--info", work / f"{name}.stl"], env=env).stdout
        )
        numbers[f"{name}_info"] = {
            "size_mm": [float(info[f"size_{a}"]) for a in "xyz"],
            "manifold": info["manifold"],
            "parts": int(info["number_of_parts"]),
            "facets": int(info["number_of_facets"]),
            "volume_mm3": float(info["volume"]),
        }
    gcode = work / "cantilever.gcode"
    out = run(["prusa-slicer", *datadir, "--export-gcode", *SLICE, "-o", gcode,
               work / "cantilever.stl"], env=env)  # fmt: skip
    numbers["warnings"] = [ln for ln in out.stdout.splitlines() if "warning" in ln.lower()]
    numbers["slice"] = _gcode_stats(gcode.read_text())
    with xvfb() as display:
        env = program_env(work / "home" / "prusa-slicer", display)
        cmd = ["prusa-slicer", *datadir, "--loglevel", "1", "--gcodeviewer", gcode]
        with gui(cmd, env, work / "prusa-slicer.log") as proc:
            win = wait_window(env, "G-code Viewer", proc)
            time.sleep(3)
            xdo(env, "windowmove", win, "0", "0", "windowsize", win, str(WIDTH), str(HEIGHT))
            time.sleep(3)
            # the part opens under the legend: pan it (middle button) to the free bed, then
            # zoom three steps about it
            drag(env, 2, (450, 250), (600, 420))
            time.sleep(1)
            xdo(env, "mousemove", "560", "400")
            for _ in range(3):
                xdo(env, "click", "4")
                time.sleep(0.3)
            time.sleep(3)
            shot = screenshot(env, work / "prusa-slicer_gui.png")
    numbers["image"] = save_png(shot, images / "exports_prusaslicer.png")
    return numbers


# --------------------------------------------------------------------------------------------
# OpenSCAD and LibreCAD: the DXF


def openscad(work: Path, images: Path, made: dict) -> dict:
    thickness = 3.0
    scad = work / "mbb_dxf.scad"
    scad.write_text(f'linear_extrude(height={thickness}) import("mbb.dxf");\n')
    env = program_env(work / "home" / "openscad")
    out = run(["openscad", "-o", work / "mbb_openscad.stl", scad], env=env, cwd=work)
    numbers = {"thickness_mm": thickness, **mesh_numbers(work / "mbb_openscad.stl")}
    numbers["warnings"] = [ln for ln in out.stderr.splitlines() if "WARNING" in ln]
    with xvfb(1280, 1024) as display:
        env = program_env(work / "home" / "openscad", display)
        # top view, orthographic, on the beam's centre, with OpenSCAD's mm scales
        run(["openscad", "-o", work / "openscad.png", "--render", f"--imgsize={WIDTH},480",
             "--camera=120,40,0,0,0,0,380", "--view=axes,scales", "--projection=o",
             "--colorscheme=Tomorrow", scad], env=env, cwd=work)  # fmt: skip
    numbers["image"] = save_png(work / "openscad.png", images / "exports_openscad.png")
    return numbers


def librecad(work: Path, images: Path, made: dict) -> dict:
    from PIL import Image

    dxf = work / "mbb.dxf"
    with xvfb() as display:
        env = program_env(work / "home" / "librecad", display)
        with gui(["librecad", dxf], env, work / "librecad.log") as proc:
            welcome = wait_window(env, "^Welcome$", proc)  # first start: units and language
            xdo(env, "windowfocus", welcome)
            time.sleep(0.5)
            xdo(env, "key", "Return")
            win = wait_window(env, "^LibreCAD", proc)
            time.sleep(3)
            xdo(env, "windowmove", win, "0", "0", "windowsize", win, str(WIDTH), str(HEIGHT))
            time.sleep(3)
            # "za" on LibreCAD's command line: zoom auto
            xdo(env, "mousemove", "945", "601", "click", "1")
            time.sleep(0.5)
            xdo(env, "type", "za")
            xdo(env, "key", "Return")
            time.sleep(2)
            drawing = screenshot(env, work / "librecad_gui.png")
            xdo(env, "key", "Escape")
            xdo(env, "mousemove", "420", "540")
            time.sleep(0.5)
            xdo(env, "key", "ctrl+a")  # select all: the status bar counts and measures
            time.sleep(2)
            selected = screenshot(env, work / "librecad_selected.png")
    top = Image.open(drawing).convert("RGB")
    bar = Image.open(selected).convert("RGB").crop((0, HEIGHT - 62, WIDTH, HEIGHT))
    # the window as opened, then a strip: its status bar after Select All
    stacked = Image.new("RGB", (WIDTH, HEIGHT + 6 + bar.height), (90, 90, 90))
    stacked.paste(top, (0, 0))
    stacked.paste(bar, (0, HEIGHT + 6))
    buf = io.BytesIO()
    stacked.save(buf, "PNG")
    return {"image": save_png(buf.getvalue(), images / "exports_librecad.png")}


# --------------------------------------------------------------------------------------------
# FreeCAD: the STEP

FREECAD_CHECK = """
import json, sys, FreeCAD, Part
out = {"version": ".".join(FreeCAD.Version()[:3])}
for name in ("cantilever", "mbb"):
    shape = Part.Shape()
    shape.read(f"{work}/{name}.step")
    bb = shape.BoundBox
    out[name] = {"solids": len(shape.Solids), "shells": len(shape.Shells),
                 "faces": len(shape.Faces), "closed": all(s.isClosed() for s in shape.Shells),
                 "valid": shape.isValid(), "volume_mm3": shape.Volume, "area_mm2": shape.Area,
                 "size_mm": [bb.XLength, bb.YLength, bb.ZLength]}
open(f"{work}/freecad_check.json", "w").write(json.dumps(out))
"""

FREECAD_GUI = """
import json, traceback
try:
    import FreeCAD, FreeCADGui as Gui
    import ImportGui, PartGui
    from PySide2 import QtCore, QtWidgets
    p = FreeCAD.ParamGet("User parameter:BaseApp/Preferences/Mod/Part/CheckGeometry")
    p.SetBool("RunBOPCheck", False)
    p.SetBool("ExpandShapeContent", True)
    p.SetBool("AdvancedShapeContent", True)
    doc = FreeCAD.newDocument("cantilever")
    ImportGui.insert("{work}/cantilever.step", doc.Name)
    obj = doc.Objects[0]
    obj.ViewObject.ShapeColor = (0.62, 0.72, 0.85)
    obj.ViewObject.LineColor = (0.25, 0.3, 0.4)
    mw = Gui.getMainWindow()
    dock = mw.findChild(QtWidgets.QDockWidget, "Combo View")
    mw.resizeDocks([dock], [430], QtCore.Qt.Horizontal)
    Gui.activeDocument().activeView().viewIsometric()
    # Part > Check geometry on the solid: validity and the shape's content (volume, area...)
    Gui.Selection.addSelection(obj)
    Gui.runCommand("Part_CheckGeometry")
    Gui.updateGui()
    for b in mw.findChildren(QtWidgets.QPushButton):
        if b.text().replace("&", "") == "Run check":
            b.click()
            break
    Gui.Selection.clearSelection()
    Gui.updateGui()
    Gui.SendMsgToActiveView("ViewFit")
    report = ""
    for w in mw.findChildren(QtWidgets.QTextEdit):
        if w.toPlainText().startswith("Checked object"):
            report = w.toPlainText()
            w.setMinimumHeight(240)
            Gui.updateGui()
            c = w.document().find("Volume:")
            c.movePosition(c.EndOfLine)
            w.setTextCursor(c)
            w.ensureCursorVisible()
    summary = [lab.text() for lab in mw.findChildren(QtWidgets.QLabel) if "invalid" in lab.text()]
    Gui.updateGui()
    result = {{"shape_content": report, "summary": summary}}
except Exception:
    result = {{"error": traceback.format_exc()}}
open("{work}/freecad_gui.json", "w").write(json.dumps(result))
"""


def freecad(work: Path, images: Path, made: dict) -> dict:
    env = program_env(work / "home" / "freecad")
    script = work / "freecad_check.py"
    script.write_text(f"work = {str(work)!r}\n" + FREECAD_CHECK)
    run(["freecadcmd", script], env=env, timeout=600)
    numbers = json.loads((work / "freecad_check.json").read_text())
    macro = work / "freecad_gui.py"
    macro.write_text(FREECAD_GUI.format(work=work))
    done = work / "freecad_gui.json"
    done.unlink(missing_ok=True)
    with xvfb() as display:
        env = program_env(work / "home" / "freecad", display)
        with gui(["freecad", macro], env, work / "freecad.log") as proc:
            t0 = time.monotonic()
            while not done.exists():
                if proc.poll() is not None or time.monotonic() - t0 > 300:
                    raise RuntimeError(f"FreeCAD did not run the macro; see {work}/freecad.log")
                time.sleep(1)
            time.sleep(3)
            shot = screenshot(env, work / "freecad_gui.png")
    gui_report = json.loads(done.read_text())
    if "error" in gui_report:
        raise RuntimeError("FreeCAD's macro failed:\n" + gui_report["error"])
    content = dict(re.findall(r"^(\w+):\s+(.+)$", gui_report["shape_content"], re.M))
    numbers["check_geometry"] = {
        "summary": " ".join(gui_report["summary"]),
        **{k: content.get(k) for k in ("Solids", "Shells", "Faces", "Volume", "Area")},
    }
    numbers["image"] = save_png(shot, images / "exports_freecad.png")
    return numbers


# --------------------------------------------------------------------------------------------


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, default=ROOT / "out" / "exports")
    parser.add_argument("--images", type=Path, default=ROOT / "docs" / "images")
    parser.add_argument("--reuse", action="store_true", help="keep existing result directories")
    parser.add_argument("--json", type=Path, help="also write the numbers to this file")
    args = parser.parse_args(argv)
    missing = [p for p in PROGRAMS + HELPERS if shutil.which(p) is None]
    if missing:
        install = f"apt-get install {' '.join(PACKAGES)} locales"
        sys.exit(f"missing programs: {' '.join(missing)} ({install})")
    if "en_US.utf8" not in run(["locale", "-a"], check=False).stdout:
        fix = "sed -i 's/^# *en_US.UTF-8/en_US.UTF-8/' /etc/locale.gen && locale-gen"
        sys.exit(f"PrusaSlicer's window needs the locale en_US.UTF-8: {fix}")
    work = args.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    args.images.mkdir(parents=True, exist_ok=True)
    report = {"versions": versions(), "toolkit": make_files(work, args.reuse)}
    steps = {"inkscape": inkscape, "prusaslicer": prusaslicer, "openscad": openscad,
             "librecad": librecad, "freecad": freecad}  # fmt: skip
    for name, step in steps.items():
        t0 = time.monotonic()
        print(f"-- {name}", flush=True)
        report[name] = step(work, args.images.resolve(), report["toolkit"])
        print(json.dumps(report[name], indent=1), f"({time.monotonic() - t0:.0f} s)", flush=True)
    print(json.dumps(report["versions"], indent=1))
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    with tempfile.NamedTemporaryFile("w", dir=work, delete=False, suffix=".json") as f:
        json.dump(report, f, indent=1)
    os.replace(f.name, work / "report.json")
    print(f"numbers in {work / 'report.json'}")


if __name__ == "__main__":
    main()
