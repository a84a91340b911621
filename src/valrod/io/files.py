"""Files that are written whole or not at all, and read line by line with limits.

Every writer in valrod goes through :func:`write_files`: each file is written to a
temporary file in the target's directory, flushed and fsync'ed, and only then moved onto
the target with ``os.replace`` (which replaces a symlink at the target, never the file it
points to). Several files (a branch CSV and its JSON sidecar) are staged together and
replaced in order, so a failure while writing any of them leaves every earlier file
byte-identical and no temporary file behind. A failure raises :class:`WriteError`, whose
message names the file that could not be written. A second stop signal, which ends the
process at once (valrod.interrupts), removes the temporary files too; it waits for the end
of the renames of the staged files (``interrupts.held``), so it never splits them.

Readers use :func:`csv_lines` (lines of bounded length, a last line without its line end
is reported as cut off) and :func:`read_json` (bounded size, one-line errors).
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from valrod import interrupts

# the header of a shape CSV (valrod.io.output writes it)
SHAPE_COLUMNS = ("s", "x", "y", "z", "q0", "q1", "q2", "q3", "F1", "F2", "F3", "M1", "M2", "M3")
SIDECAR_SUFFIX = ".json"
CSV_SUFFIX = ".csv"
UNKNOWNS_SUFFIX = ".unknowns.csv"  # a branch's solver unknowns, beside its CSV
MAX_LINE = 1 << 20  # characters per CSV line; a branch row of 256 segments is ~85 000
MAX_JSON = 64 << 20  # bytes of a sidecar


# temporary files staged and neither moved onto their target nor removed yet
_temporaries: set[str] = set()


def remove_temporaries() -> None:
    """Remove the temporary files being written (a hard stop's last act: os._exit runs no
    ``finally``)."""
    for tmp in list(_temporaries):
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    _temporaries.clear()


interrupts.before_hard_stop(remove_temporaries)


class WriteError(OSError):
    """A file could not be written; whatever was at that path before is unchanged."""

    def __str__(self) -> str:
        return f"cannot write {self.filename}: {self.strerror}"


def sidecar_of(csv_path: str | Path) -> Path:
    """The JSON sidecar written beside a branch CSV: PATH.csv -> PATH.json (a name
    without a suffix, as older valrod versions wrote, gets .json added)."""
    p = Path(csv_path)
    if p.name in ("", ".", ".."):  # a directory, not a CSV: readers refuse it by name
        return Path(str(p) + SIDECAR_SUFFIX)
    return p.with_suffix(SIDECAR_SUFFIX) if p.suffix else p.with_name(p.name + SIDECAR_SUFFIX)


def csv_name(path: Path) -> Path:
    """The CSV that ``--out PATH`` names: PATH itself if it ends in .csv (any case),
    else PATH.csv (``--out t2b`` writes t2b.csv and t2b.json, ``--out run.v2`` run.v2.csv)."""
    if path.name.lower().endswith(CSV_SUFFIX):
        return path
    return path.with_name(path.name + CSV_SUFFIX)


def unknowns_of(csv_path: str | Path) -> Path:
    """The solver-unknowns file written beside a branch CSV: PATH.csv -> PATH.unknowns.csv."""
    p = Path(csv_path)
    if p.name in ("", ".", ".."):  # a directory, not a CSV: readers refuse it by name
        return Path(str(p) + UNKNOWNS_SUFFIX)
    return p.with_name((p.stem if p.suffix else p.name) + UNKNOWNS_SUFFIX)


def branch_files(csv_path: str | Path) -> tuple[Path, Path, Path]:
    """The three files of a branch, in the order they are written: CSV, unknowns, sidecar."""
    return Path(csv_path), unknowns_of(csv_path), sidecar_of(csv_path)


Writer = Callable[[IO[Any]], Any]


def write_files(items: Sequence[tuple[str | Path, Writer]], binary: bool = False) -> list[Path]:
    """Write each (path, writer) atomically, all staged before any is replaced, in order.

    writer(fh) writes the content to an open file (text, utf-8, newline="" unless binary).
    Missing parent directories are made first. On failure: WriteError naming the path, no
    file replaced (unless the failure is in the final renames, then the files before it are
    new and the rest unchanged), and no temporary file left.
    """
    paths = [Path(p) for p, _ in items]
    staged: list[str] = []
    try:
        for d in dict.fromkeys(p.parent for p in paths):  # "--out new/" was checked to be creatable
            try:
                d.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise WriteError(exc.errno, exc.strerror, str(d)) from None
        for path, (_, writer) in zip(paths, items):
            staged.append(_stage(path, writer, binary))
        with interrupts.held():  # all renamed or none: a hard stop cannot split the files
            for i, (path, tmp) in enumerate(zip(paths, staged)):
                try:
                    os.replace(tmp, path)
                except OSError as exc:
                    raise WriteError(exc.errno, exc.strerror, str(path)) from None
                staged[i] = ""
                _temporaries.discard(tmp)
    finally:
        for tmp in staged:
            _remove(tmp)
    for d in {p.parent for p in paths}:
        _fsync_dir(d)
    return paths


def write_text(path: str | Path, text: str) -> Path:
    """Write text to path atomically (see write_files)."""
    return write_files([(path, lambda fh: fh.write(text))])[0]


def _open_tmp(fd: int, binary: bool) -> IO[Any]:
    if binary:
        return os.fdopen(fd, "wb")
    return os.fdopen(fd, "w", encoding="utf-8", newline="")


def _stage(path: Path, writer: Writer, binary: bool) -> str:
    """Write a complete, fsync'ed temporary file beside path; return its name."""
    tmp = ""
    try:
        with interrupts.held():  # no hard stop between making the file and noting it
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
            _temporaries.add(tmp)
        try:
            os.fchmod(fd, _mode_for(path))
            fh = _open_tmp(fd, binary)
        except BaseException:
            os.close(fd)
            raise
        with fh:
            writer(fh)
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as exc:
        _remove(tmp)
        raise WriteError(exc.errno, exc.strerror or str(exc), str(path)) from None
    except BaseException:
        _remove(tmp)
        raise
    return tmp


def _remove(tmp: str) -> None:
    if tmp:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        _temporaries.discard(tmp)


def _mode_for(path: Path) -> int:
    """The mode of the regular file being replaced, else 0o666 less the umask."""
    try:
        st = os.lstat(path)
        if stat.S_ISREG(st.st_mode):
            return stat.S_IMODE(st.st_mode)
    except OSError:
        pass
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# ------------------------------------------------------------------ output paths
def check_output(path: str, default_name: str, sidecar: bool) -> Path:
    """Resolve an --out/--shape path by valrod's rules, or raise ValueError (bad input).

    The path names the CSV: PATH.csv is written as given, any other PATH as PATH.csv
    (see csv_name); with ``sidecar``, a branch, its sidecar PATH.json and its unknowns
    PATH.unknowns.csv go beside it. A path ending in "/" or naming an existing directory
    is a directory and gets ``default_name`` (created if missing); ".json" (any case) and
    empty paths are refused, so is a branch path ending in ".unknowns.csv", and so are
    targets that exist but are neither regular files nor symlinks (devices, fifos,
    sockets), and directories that cannot be written.
    """
    if not path.strip():
        raise ValueError("the output path is empty")
    p = Path(path)
    if path.endswith(("/", os.sep)) or p.is_dir():
        p = p / default_name
    if p.suffix.lower() == SIDECAR_SUFFIX:
        what = (f"the sidecar is written beside it as {p.with_suffix(SIDECAR_SUFFIX).name}" if sidecar
                else "shape files are CSV")
        raise ValueError(f"{path}: name the CSV file, not .json ({what})")
    if p.name.lower() == CSV_SUFFIX:
        raise ValueError(f"{path}: the file name has nothing before .csv")
    p = csv_name(p)
    if sidecar and p.name.lower().endswith(UNKNOWNS_SUFFIX):
        raise ValueError(f"{path}: name the branch CSV, not an unknowns file (PATH.csv writes "
                         f"its unknowns to PATH{UNKNOWNS_SUFFIX})")
    targets = list(branch_files(p)) if sidecar else [p]
    for t in targets:
        check_target(t)
    check_directory(p, created=path.endswith(("/", os.sep)))
    return p


def check_file_output(path: str, default_name: str) -> Path:
    """Resolve an --out of one file written as named (a path's CSV or JSON) by valrod's rules,
    or raise ValueError: not empty; a path ending in "/" or naming a directory gets
    ``default_name`` there (created if missing); not a device or special file, not in /dev;
    its directory exists (or ends in "/") and can be written."""
    if not path.strip():
        raise ValueError("the output path is empty")
    p = Path(path)
    if path.endswith(("/", os.sep)) or p.is_dir():
        p = p / default_name
    check_target(p)
    check_directory(p, created=path.endswith(("/", os.sep)))
    return p


def check_folder(path: str) -> Path:
    """Check a --shapes DIR before computing, or raise ValueError (bad input): not empty,
    a directory if it exists, else one that can be made (its nearest existing ancestor a
    directory), and a file can really be made in it or in that ancestor (check_directory)."""
    if not path.strip():
        raise ValueError("the directory path is empty")
    d = Path(path)
    if d.is_symlink() and not d.exists():
        raise ValueError(f"{path} is a broken symlink")
    if d.exists() and not d.is_dir():
        raise ValueError(f"{path} exists and is not a directory")
    check_directory(d / "probe", created=True)
    return d


def check_replaceable(targets: Sequence[Path], force: bool = False) -> None:
    """ValueError (one line, naming it) for the first of ``targets`` that exists and that
    valrod did not write (:func:`valrod_file`), unless ``force``; the targets after the
    first are said to be written beside it (a sidecar the user did not name)."""
    if force:
        return
    for i, t in enumerate(targets):
        if os.path.lexists(t) and not valrod_file(t):
            where = f" (it would be written beside {targets[0]})" if i else ""
            raise ValueError(f"{t} exists and is not a file valrod wrote{where}; give --force to replace it")


def valrod_file(path: Path) -> bool:
    """True if the file at ``path`` (a link: the file it points to) begins as a file valrod
    writes: a branch, unknowns, shape or chart-curve CSV header, or a branch or chart
    sidecar (a JSON object with their keys); an empty file too (nothing to lose)."""
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):  # a fifo would block the read
            return False
        with open(path, "rb") as fh:
            head = fh.readline(MAX_LINE + 1)
    except OSError:
        return False
    head = head.removeprefix(b"\xef\xbb\xbf")  # a byte-order mark, read past as the readers do
    if not head:
        return True
    if head.lstrip().startswith(b"{"):
        try:
            value = read_json(path)
        except ValueError:
            return False
        return isinstance(value, dict) and ({"study", "special_points"} <= value.keys()
                                            or {"curves", "codim2"} <= value.keys()
                                            or {"problem", "control", "rows"} <= value.keys())
    try:
        fields = head.decode("utf-8").rstrip("\r\n").split(",")
    except UnicodeDecodeError:
        return False
    return _valrod_header(fields)


def _valrod_header(fields: list[str]) -> bool:
    """The first line of a CSV valrod writes: a branch (format 1 or 2), its unknowns, a
    shape, a chart's curve, or the rows of a problem's path (``valrod path``)."""
    branch = fields[0] == "step" and {"phi", "st", "Q", "T", "special"} <= set(fields)
    unknowns = fields[:2] == ["step", "segments"]
    curve = fields[:3] == ["st", "phi", "Q"] and "converged" in fields
    problem_path = fields[:2] == ["kind", "stable"] and len(fields) > 2
    return branch or unknowns or curve or problem_path or tuple(fields) == SHAPE_COLUMNS


def check_target(t: Path) -> None:
    """ValueError unless ``t`` is missing or a file (or a link) valrod may replace."""
    try:
        st = os.lstat(t)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise ValueError(f"cannot use {t}: {exc.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise ValueError(f"{t} is a directory")
    if stat.S_ISLNK(st.st_mode):
        with contextlib.suppress(OSError):
            st = os.stat(t)  # a link is replaced, but one to a device is a mistake
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode)):
        raise ValueError(f"{t} is a device or special file, not a file valrod can replace")


def check_directory(p: Path, created: bool = False) -> None:
    """ValueError unless a file ``p`` can be written: its directory exists (or, with
    ``created``, will be made in an existing one) and a file can really be made there (a
    probe file, removed at once: /proc, /sys and read-only mounts pass a permission check)."""
    parent = p.parent
    while not parent.exists() and parent != parent.parent:
        if parent.is_symlink():  # dangling link
            raise ValueError(f"{parent} is a broken symlink")
        parent = parent.parent
    if parent.resolve() == Path("/dev"):
        raise ValueError(f"{p} is in /dev: device files are not output files")
    if not parent.is_dir():
        raise ValueError(f"{parent} is not a directory")
    if parent != p.parent and not created:
        raise ValueError(f"directory {p.parent} does not exist (a path ending in / is created)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"cannot write in directory {parent}: permission denied")
    with interrupts.held():  # a second signal does not leave the probe behind
        try:
            fd, probe = tempfile.mkstemp(prefix=".valrod-probe-", dir=parent)
        except OSError as exc:
            raise ValueError(f"cannot write in directory {parent}: {exc.strerror or exc}") from None
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(probe)


# ------------------------------------------------------------------ reading
def csv_lines(fh: IO[str], path: Path) -> Iterator[str]:
    """Lines of a text file of at most MAX_LINE characters, each with its line end;
    ValueError naming the line for a longer line or a last line without line end."""
    n = 0
    while True:
        line = fh.readline(MAX_LINE + 1)
        if not line:
            return
        n += 1
        if not line.endswith("\n"):
            if len(line) > MAX_LINE:
                raise ValueError(f"{path} line {n}: longer than {MAX_LINE} characters")
            raise ValueError(f"{path} line {n}: cut off (the last line has no line end)")
        yield line


def read_json(path: Path) -> Any:
    """The JSON value in path; ValueError (one line, naming the file) if it is not JSON."""
    try:
        size = path.stat().st_size
        if size > MAX_JSON:
            raise ValueError(f"{path}: {size} bytes is too large for a valrod sidecar")
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark is dropped
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not valid JSON: not UTF-8 text") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON: {exc.msg} (line {exc.lineno})") from None
    except RecursionError:
        raise ValueError(f"{path} is not valid JSON: nested too deeply") from None


def show(value: Any, width: int = 40) -> str:
    """repr of a value for an error line, cut to width characters."""
    r = repr(value)
    if len(r) <= width:
        return r
    return r[: width - 4] + "..." + (r[0] if r[0] in "'\"" else "")


def is_number(text: str) -> bool:
    """True if ``text`` parses as a float (a CSV field that readers can take as a number)."""
    try:
        float(text)
    except ValueError:
        return False
    return True
