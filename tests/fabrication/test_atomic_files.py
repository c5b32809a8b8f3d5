"""Atomic writes (torchfem.io, used by every writer): a failed or refused write leaves no file, no
temporary file and every old file as it was; a folder no file can be created in is a clear error.

The unwritable folder is made four ways, because root ignores permission bits (CI runs as root):
permission bits for a normal user; for root an immutable folder (``chattr +i``), a read-only bind
mount, or a forked child that drops to the user ``nobody``. The mount and the attribute skip
where the machine does not allow them; the forked child works wherever root may change its user.
"""

import contextlib
import io
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
from fab_fields import annulus
from fab_resultdirs import write_result

from cli.main import main
from fabrication import cut_paths, export, export_files
from torchfem.errors import TorchFEMError
from torchfem.io import atomic_path, atomic_paths, write_atomic

NOBODY = 65534


@pytest.fixture(scope="module")
def cut():
    return cut_paths(annulus(), cell_size_mm=1.0)


def test_a_crash_inside_the_block_leaves_the_old_file(tmp_path):
    target = tmp_path / "x.stl"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("crash")
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["x.stl"]


def test_several_files_are_written_all_or_none(tmp_path):
    (tmp_path / "a.txt").write_text("old a")
    with pytest.raises(RuntimeError), atomic_paths([tmp_path / "a.txt", tmp_path / "b.txt"]) as t:
        t[0].write_text("new a")
        t[1].write_text("new b")
        raise RuntimeError("crash after both were written")
    assert sorted(os.listdir(tmp_path)) == ["a.txt"] and (tmp_path / "a.txt").read_text() == "old a"
    with atomic_paths([tmp_path / "a.txt", tmp_path / "b.txt"]) as t:
        t[0].write_text("new a")
        t[1].write_text("new b")
    assert [(tmp_path / n).read_text() for n in ("a.txt", "b.txt")] == ["new a", "new b"]


def test_export_files_reports_the_targets(cut, tmp_path):
    reports = export_files(cut, [tmp_path / "a.svg", tmp_path / "a.dxf"])
    assert [r["path"] for r in reports] == [str(tmp_path / "a.svg"), str(tmp_path / "a.dxf")]
    assert [r["format"] for r in reports] == ["svg", "dxf"]
    assert reports[0]["area_mm2"] == pytest.approx(cut.area_mm2)
    assert sorted(os.listdir(tmp_path)) == ["a.dxf", "a.svg"]
    with pytest.raises(TorchFEMError, match="no writer for '.xyz'"):
        export_files(cut, [tmp_path / "b.svg", tmp_path / "b.xyz"])
    assert sorted(os.listdir(tmp_path)) == ["a.dxf", "a.svg"]


def test_files_get_the_permissions_of_a_plain_open(tmp_path):
    old = os.umask(0o027)
    try:
        path = write_atomic(tmp_path / "a.txt", "x")
        export_files(cut_paths(annulus()), [tmp_path / "a.svg"])
    finally:
        os.umask(old)
    assert os.stat(path).st_mode & 0o777 == 0o640
    assert os.stat(tmp_path / "a.svg").st_mode & 0o777 == 0o640


@pytest.mark.parametrize(
    "where, message",
    [
        ("missing/a.svg", r"folder '.*missing' does not exist"),
        ("a_file/a.svg", r"'.*a_file' is not a folder"),
        ("a_folder.svg", r"cannot write '.*a_folder.svg': it is a directory"),
    ],
)
def test_paths_no_one_can_write(cut, tmp_path, where, message):
    """Root cannot write these either."""
    (tmp_path / "a_file").write_text("a file, not a folder")
    (tmp_path / "a_folder.svg").mkdir()
    with pytest.raises(TorchFEMError, match=message):
        export(cut, tmp_path / where)
    assert sorted(os.listdir(tmp_path)) == ["a_file", "a_folder.svg"]


def _in_child_as_nobody(func):
    """Run ``func`` in a forked child with the user and group ``nobody``; return what it raised
    (``"TypeName: message"``) or ``""``. Everything it needs must be imported already: the child
    may not be able to read the interpreter's files."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: report and leave without running the parent's cleanup
        try:
            os.setgroups([])
            os.setgid(NOBODY)
            os.setuid(NOBODY)
            func()
            os.write(write, b"")
        except BaseException as exc:  # SystemExit from the CLI included
            os.write(write, f"{type(exc).__name__}: {exc}".encode())
        finally:
            os._exit(0)
    os.close(write)
    with os.fdopen(read, "rb") as fh:
        out = fh.read().decode()
    os.waitpid(pid, 0)
    return out


def _lock(folder, how):
    """Make ``folder`` refuse new files; return (undo, run) or skip where this way is unavailable.

    ``run(func)`` calls ``func`` where the lock applies and returns what it raised, as
    :func:`_in_child_as_nobody` does."""

    def here(func):
        try:
            func()
        except BaseException as exc:
            return f"{type(exc).__name__}: {exc}"
        return ""

    if how == "permissions":
        os.chmod(folder, 0o500)
        return (lambda: os.chmod(folder, 0o700)), here
    if how == "nobody":
        return (lambda: None), _in_child_as_nobody
    tool = {"immutable": ["chattr", "+i"], "read-only mount": ["mount", "--bind", "-o", "ro"]}
    undo = {"immutable": ["chattr", "-i"], "read-only mount": ["umount"]}
    args = [str(folder)] * (2 if how == "read-only mount" else 1)
    if shutil.which(tool[how][0]) is None:
        pytest.skip(f"{tool[how][0]} is not installed")
    done = subprocess.run([*tool[how], *args], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"{' '.join(tool[how])} is not permitted here: {done.stderr.strip()}")
    return (lambda: subprocess.run([*undo[how], str(folder)], check=True)), here


# root ignores permission bits; a normal user can make none of the others
LOCKS = ["immutable", "read-only mount", "nobody"] if os.geteuid() == 0 else ["permissions"]


@pytest.fixture(params=LOCKS)
def locked(request, tmp_path):
    if request.param == "nobody":
        # root's folder that nobody can reach and read but not write (pytest's tmp_path is
        # private to root, so a folder there would look missing rather than unwritable)
        base = Path(tempfile.mkdtemp(prefix="torchfem-locked-"))
        os.chmod(base, 0o755)
    else:
        base = tmp_path
    folder = base / "locked"
    folder.mkdir(mode=0o755)
    (folder / "old.svg").write_text("old")
    undo, run = _lock(folder, request.param)
    try:
        # the lock holds: not even this process (or the child) can create a file there
        probe = run(lambda: open(folder / "probe", "x").close())
        assert probe.startswith(("PermissionError", "OSError")), probe
        yield folder, run
    finally:
        undo()
        if base != tmp_path:
            shutil.rmtree(base)


def test_unwritable_folder_is_a_clear_error(cut, locked):
    folder, run = locked
    error = run(lambda: export(cut, folder / "a.svg"))
    assert (
        error
        == f"TorchFEMError: cannot write '{folder / 'a.svg'}': folder '{folder}' is not writable"
    )
    error = run(lambda: export(cut, folder / "old.svg"))  # replacing needs a new entry too
    assert "is not writable" in error
    assert os.listdir(folder) == ["old.svg"] and (folder / "old.svg").read_text() == "old"


def test_unwritable_folder_found_when_writing(cut, locked, monkeypatch):
    """Where ``os.access`` cannot tell (ACLs, network file systems), the failure to create the
    temporary file is the same clear error."""
    folder, run = locked
    monkeypatch.setattr(os, "access", lambda *args, **kwargs: True)
    error = run(lambda: export(cut, folder / "a.svg"))
    reasons = "Permission denied|Operation not permitted|Read-only file system"
    assert error.startswith(f"TorchFEMError: cannot write '{folder / 'a.svg'}': "), error
    assert error.split(": ")[-1] in reasons.split("|"), error
    assert os.listdir(folder) == ["old.svg"]


def test_unwritable_folder_through_the_cli(tmp_path, locked):
    folder, run = locked
    res = write_result(tmp_path / "r", annulus())
    os.chmod(tmp_path, 0o755)  # the result must be readable by the forked child too
    main(["export", str(res), "--svg", str(tmp_path / "warm.svg")])  # imports done here

    def cli():
        buf = io.StringIO()
        with contextlib.redirect_stderr(buf):
            try:
                main(["export", str(res), "--svg", str(folder / "a.svg")])
            except SystemExit as exc:
                raise RuntimeError(f"exit {exc.code}: {buf.getvalue()}") from None

    error = run(cli)
    expected = f"cannot write '{folder / 'a.svg'}': folder '{folder}' is not writable"
    assert error == f"RuntimeError: exit 2: torchfem: error: {expected}\n"
    assert os.listdir(folder) == ["old.svg"]
