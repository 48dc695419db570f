"""Writing outputs safely (SPEC sections 5-6): summary.json, trajectory.csv/.npz, and the
staging every output of the command line goes through.

* :func:`check_output_file` / :func:`check_output_dir` -- validate an output path before any
  work is done: not a directory (or a file), its folder writable (a probe file is created and
  removed), no folder on the way that is a file.  They raise :class:`OutputPathError`.
* :class:`OutputSet` -- every file is written to a random temporary name in its own folder
  (``tempfile``: created exclusively, so never through an existing file or symlink) and renamed
  into place only when every output of the set is complete; a folder (``--out DIR``) is written
  as a temporary folder and swapped in as a whole (``renameat2(RENAME_EXCHANGE)`` where Linux has
  it).  On any failure or interrupt every temporary file or folder is removed (and folders the
  set created on the way); the renames themselves run with Ctrl-C deferred, so an interrupt
  leaves the old outputs or the new ones.
* :func:`dumps_json` -- strict JSON: non-finite numbers become ``null``, a final newline.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import shutil
import signal
import stat
import tempfile
import threading
from pathlib import Path

import numpy as np


class OutputPathError(ValueError):
    """An output path that cannot be written; the message is one line for a person."""


# ----------------------------------------------------------------- JSON
def to_jsonable(obj):
    """Plain JSON values: numpy scalars and arrays converted, non-finite floats as ``None``."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def dumps_json(obj, indent: int | None = 2) -> str:
    """Strict JSON text (RFC 8259: ``null`` for NaN and infinities) ending in a newline."""
    return json.dumps(to_jsonable(obj), indent=indent, allow_nan=False) + "\n"


# ------------------------------------------------------------ validation
def _existing_ancestor(folder: Path, what: str) -> Path:
    """The nearest folder on the way to ``folder`` that exists (a file on the way is an error)."""
    p = folder
    while True:
        try:
            if p.exists():
                break
        except OSError as e:
            raise OutputPathError(f"{what}: cannot use {p}: {e.strerror or e}") from None
        if p.parent == p:
            break
        p = p.parent
    if not p.is_dir():
        raise OutputPathError(f"{what}: {p} is a file, not a folder")
    return p


def _probe(folder: Path, what: str) -> None:
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".contarm-probe.")
    except OSError as e:
        raise OutputPathError(f"{what}: cannot write in {folder}: {e.strerror or e}") from None
    os.close(fd)
    os.unlink(tmp)


def check_output_file(path, what: str) -> Path:
    """Validate a file to be written (see the module docstring); returns it as a ``Path``."""
    try:
        return _check_output_file(path, what)
    except OSError as e:  # a name too long, a loop of symlinks...
        raise OutputPathError(f"{what}: cannot use {path}: {e.strerror or e}") from None


#: characters a staged temporary adds to an output's name (:class:`OutputSet`: ``.NAME.`` and
#: 8 random ones, and the suffix again for a file; ``.NAME.old.`` and 8 for an old version kept
#: while the set is put in place, file or folder)
STAGING_EXTRA_FILE, STAGING_EXTRA_FOLDER = 10, 14


def _check_name_length(p: Path, given, what: str, extra: int) -> None:
    """The name of ``p`` and of its staged temporary fit the file system's limit (a long name
    would otherwise fail only after the plan, naming the temporary)."""
    try:
        limit = os.pathconf(_existing_ancestor(p.parent, what), "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    need = len(os.fsencode(p.name)) + extra
    if len(os.fsencode(p.name)) > limit:  # (the name itself: the system's own words)
        raise OutputPathError(f"{what}: cannot use {given}: {os.strerror(errno.ENAMETOOLONG)}")
    if need > limit:
        raise OutputPathError(
            f"{what}: the name of {given} is too long: {len(os.fsencode(p.name))} bytes, expected at most "
            f"{limit - extra} (the file system's {limit}, less the {extra} its temporary adds while it is written)"
        )


def _check_output_file(path, what: str) -> Path:
    try:
        raw = os.fspath(path)
        p = Path(os.path.abspath(raw))
    except (TypeError, ValueError) as e:
        raise OutputPathError(f"{what}: not a usable path: {e}") from None
    seps = (os.sep, os.altsep) if os.altsep else (os.sep,)
    if (raw.endswith(seps) if isinstance(raw, str) else raw.endswith(tuple(os.fsencode(x) for x in seps))) or (
        os.path.basename(raw) in (".", "..", b".", b"..")
    ):  # (abspath would drop the slash and write a file of the folder's name)
        raise OutputPathError(f"{what}: {path} names a folder; expected a file name")
    _check_name_length(p, path, what, max(STAGING_EXTRA_FILE + len(os.fsencode(p.suffix)), STAGING_EXTRA_FOLDER))
    if p.is_dir():
        raise OutputPathError(f"{what}: {path} is a folder; expected a file name")
    if p.exists() and not p.is_file():
        raise OutputPathError(f"{what}: {path} exists and is not a regular file")
    _probe(_existing_ancestor(p.parent, what), what)
    return p


def check_output_dir(path, what: str, names=()) -> Path:
    """Validate a folder to be replaced as a whole: if it exists it may hold only ``names``
    (the files a previous run wrote), so nothing else is ever deleted."""
    try:
        return _check_output_dir(path, what, names)
    except OSError as e:
        raise OutputPathError(f"{what}: cannot use {path}: {e.strerror or e}") from None


def _check_output_dir(path, what: str, names=()) -> Path:
    try:
        p = Path(os.path.abspath(os.fspath(path)))
    except (TypeError, ValueError) as e:
        raise OutputPathError(f"{what}: not a usable path: {e}") from None
    if p.is_symlink():  # a link to a folder: the folder it points to is replaced, the link kept
        p = Path(os.path.realpath(p))
    _check_name_length(p, path, what, STAGING_EXTRA_FOLDER)
    if p.exists() and not p.is_dir():
        raise OutputPathError(f"{what}: {path} is a file; expected a folder")
    try:
        here = Path(os.path.realpath(os.getcwd()))
    except OSError:  # (the current folder was deleted: nothing of it to replace)
        here = None
    if here is not None and (here == Path(os.path.realpath(p)) or Path(os.path.realpath(p)) in here.parents):
        raise OutputPathError(
            f"{what}: {path} is the current folder or holds it; the folder is replaced as a whole, so give "
            "a folder beside or below the current one"
        )
    if p.is_dir():
        try:
            held = set(os.listdir(p))
        except OSError as e:
            raise OutputPathError(f"{what}: cannot read {path}: {e.strerror or e}") from None
        extra = sorted(held - set(names))
        if extra:
            raise OutputPathError(
                f"{what}: {path} holds {extra[0]!r}, not an output of contarm; the folder is replaced "
                "as a whole, so give a new or empty folder (or one a previous run wrote)"
            )
        for name in sorted(held & set(names)):  # contarm writes files, never folders
            q = p / name
            if q.is_dir() and not q.is_symlink():
                raise OutputPathError(
                    f"{what}: {path} holds a folder {name!r} where contarm writes a file; the folder is "
                    "replaced as a whole, so give a new or empty folder (or one a previous run wrote)"
                )
    if p.parent == p:
        raise OutputPathError(f"{what}: cannot replace the root folder")
    _probe(_existing_ancestor(p.parent, what), what)
    return p


# ------------------------------------------------------------- staging
@contextlib.contextmanager
def deferred_interrupt():
    """Hold Ctrl-C (SIGINT) until the block ends, then raise ``KeyboardInterrupt`` (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got = []
    old = signal.signal(signal.SIGINT, lambda *a: got.append(a))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        if got:
            raise KeyboardInterrupt


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False where unavailable."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    rc = fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE)
    return rc == 0


def _umask() -> int:
    m = os.umask(0o022)
    os.umask(m)
    return m


def _kept_mode(path: Path, default: int) -> int:
    """The permission bits of an existing regular file or folder ``path`` (not a link's), else ``default``."""
    try:
        st = os.lstat(path)
    except OSError:
        return default
    if stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode):
        return stat.S_IMODE(st.st_mode) & 0o777
    return default


class OutputSet:
    """Outputs staged under temporary names and put in place together (see the module docstring).

    >>> with OutputSet() as out:          # doctest: +SKIP
    ...     write_png(out.file("a.png"))  # a temporary path beside a.png
    ...     write_all(out.folder("run"))  # a temporary folder beside run/
    ... # here both are in place; on an exception (or Ctrl-C) neither is, and no temporary is left
    """

    #: set in a process that only writes files its parent has staged already (the picture worker,
    #: :mod:`contarm.viz._background`): :meth:`file` then gives ``path`` itself, so that a killed
    #: worker leaves no temporary of its own (the parent's staging removes ``path`` on a failure)
    in_place = False

    def __init__(self) -> None:
        self._staged: list[tuple[Path, Path, bool]] = []  # (temporary, final, is_folder)
        self._made: list[Path] = []
        self.committed = False

    def _parent(self, final: Path) -> Path:
        missing = []
        p = final.parent
        while not p.exists():
            missing.append(p)
            p = p.parent
        for d in reversed(missing):
            d.mkdir()
            self._made.append(d)
        return final.parent

    def file(self, path) -> Path:
        """A new empty temporary file beside ``path`` (same suffix) to write ``path``'s content to
        (``path`` itself when :attr:`in_place`).  A ``path`` that is a symlink is replaced by the
        file, never followed (a link planted where an output goes cannot make it write elsewhere)."""
        final = Path(os.path.abspath(os.fspath(path)))
        if OutputSet.in_place:
            return final
        parent = self._parent(final)
        fd, tmp = tempfile.mkstemp(dir=parent, prefix=f".{final.name}.", suffix=final.suffix)
        os.close(fd)
        self._staged.append((Path(tmp), final, False))
        return Path(tmp)

    def folder(self, path) -> Path:
        """A new empty temporary folder beside ``path`` to fill with ``path``'s content."""
        final = Path(os.path.abspath(os.fspath(path)))
        parent = self._parent(final)
        tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{final.name}."))
        self._staged.append((tmp, final, True))
        return tmp

    def commit(self) -> None:
        """Put every staged output in place, all or none (Ctrl-C deferred meanwhile).

        A file replaces its old version atomically (``os.replace``; the old one kept under a hard
        link, or moved aside where links fail), a folder is exchanged with its old version
        (``renameat2``) or the old one moved aside.  When any step fails (a file another user owns
        in a sticky folder, an immutable one) the outputs already in place are taken back and
        their old versions restored, and the error names the output, not its temporary.  The old
        versions are deleted once every output is in place."""
        mode = 0o666 & ~_umask()
        done: list[tuple[Path, Path, Path | None, bool]] = []  # (temporary, final, old version, folder)
        with deferred_interrupt():
            for _, final, is_folder in self._staged:  # (checked before anything is moved)
                if not final.is_symlink() and final.exists() and final.is_dir() != is_folder:
                    # a file output where a folder is (or the reverse) would take its whole content
                    # with it: refused (check_output_file says so before a run; this is the last guard)
                    err = IsADirectoryError if final.is_dir() else NotADirectoryError
                    raise err(
                        errno.EISDIR if final.is_dir() else errno.ENOTDIR,
                        "it is a folder" if final.is_dir() else "it is a file",
                        str(final),
                    )
            for tmp, final, is_folder in self._staged:
                # a replaced output keeps its permissions (a 640 picture stays 640); a new one
                # takes the umask's
                os.chmod(tmp, _kept_mode(final, (0o777 if is_folder else 0o666) & ~_umask()))
                if is_folder:
                    for f in tmp.iterdir():
                        os.chmod(f, _kept_mode(final / f.name, mode))
            try:
                for tmp, final, is_folder in self._staged:
                    old = None
                    try:
                        if is_folder and final.is_dir() and not final.is_symlink() and _exchange(tmp, final):
                            done.append((tmp, final, tmp, True))  # tmp holds the old set now
                            continue
                        if final.is_symlink() or final.exists():
                            old = _kept_aside(final, link=not is_folder)
                        os.replace(tmp, final) if not is_folder else os.rename(tmp, final)
                    except OSError as e:
                        if old is not None:
                            with contextlib.suppress(OSError):  # (a hard link: final is still there)
                                os.unlink(old) if os.path.lexists(final) else os.rename(old, final)
                        raise OSError(e.errno, e.strerror, str(final)) from None
                    done.append((tmp, final, old, is_folder))
            except BaseException:
                for tmp, final, old, is_folder in reversed(done):
                    with contextlib.suppress(OSError):
                        if old == tmp and _exchange(tmp, final):  # an exchanged folder: back (tmp: the new set)
                            continue
                        new = _free_name(final, "new")
                        os.rename(final, new)  # the new output out of the way, then removed
                        if old is not None:
                            os.replace(old, final)
                        shutil.rmtree(new) if is_folder else os.unlink(new)
                raise
            for _, _, old, _ in done:  # every output in place: the old versions go
                if old is not None:
                    with contextlib.suppress(OSError):
                        shutil.rmtree(old) if old.is_dir() and not old.is_symlink() else os.unlink(old)
            self._staged.clear()
            self._made.clear()
            self.committed = True

    def rollback(self) -> None:
        """Remove every staged temporary and the folders made for them (a Ctrl-C meanwhile is held
        until they are gone)."""
        with deferred_interrupt():
            for tmp, _, is_folder in self._staged:
                with contextlib.suppress(OSError):
                    if is_folder:
                        shutil.rmtree(tmp)
                    else:
                        os.unlink(tmp)
            self._staged.clear()
            for d in reversed(self._made):
                with contextlib.suppress(OSError):
                    d.rmdir()
            self._made.clear()

    def __enter__(self) -> OutputSet:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            try:
                self.commit()
            except BaseException:
                self.rollback()
                raise
        else:
            self.rollback()


def _free_name(final: Path, tag: str) -> Path:
    """A name beside ``final`` that nothing has (``.NAME.TAG.XXXXXXXX``)."""
    p = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.{tag}."))
    os.rmdir(p)
    return p


def _kept_aside(final: Path, link: bool) -> Path:
    """Keep the old version of an output under a free name beside it: a second hard link to a
    file (``link``: the output is then replaced atomically), else the output moved there."""
    old = _free_name(final, "old")
    if link and not final.is_symlink() and final.is_file():
        try:
            os.link(final, old)
            return old
        except OSError:
            pass
    os.rename(final, old)
    return old


def _atomic(path: Path, write_to) -> None:
    """Call ``write_to(tmp_path)``, then rename the temporary file into place (removed on failure)."""
    with OutputSet() as out:
        write_to(str(out.file(path)))


def _atomic_write(path: Path, write) -> None:
    """A text file written by ``write(f)``, atomically."""

    def to(tmp):
        with open(tmp, "w", newline="") as f:
            write(f)

    _atomic(path, to)


def write_summary(result, path) -> None:
    """``summary.json``: the dict of :meth:`PlanResult.summary`."""
    _atomic_write(Path(path), lambda f: f.write(dumps_json(result.summary())))


def trajectory_header(result) -> list[str]:
    return ["step", "t", "target", *result.joint_names, "tip_x", "tip_y", "tip_z", "clearance"]


def write_trajectory(result, path) -> None:
    """``trajectory.csv``: one row per control step, the start pose first."""

    def write(f):
        f.write(",".join(trajectory_header(result)) + "\n")
        for i in range(len(result.t)):
            vals = [str(i), repr(float(result.t[i])), str(int(result.target[i]))]
            vals += [repr(float(x)) for x in result.q[i]]
            vals += [repr(float(x)) for x in result.tip[i]]
            c = result.clearance[i]
            vals.append(repr(float(c)) if np.isfinite(c) else "inf")
            f.write(",".join(vals) + "\n")

    _atomic_write(Path(path), write)


def backbone_frames(result, arm, points_per_section: int = 10) -> np.ndarray:
    """Backbone frames per step in the CRVisToolkit convention: for each step, one row per
    backbone point (``points_per_section`` per section plus the base), each row a 4x4
    homogeneous transform flattened column-major (MATLAB's ``reshape(T, 1, 16)``).

    Returns
    -------
    ndarray, shape (K, N * points_per_section + 1, 16)
    """
    s = np.linspace(0.0, arm.n_sections, arm.n_sections * points_per_section + 1)
    out = np.empty((len(result.q), len(s), 16))
    for i, q in enumerate(result.q):
        T = arm.transform(q, s)
        out[i] = np.swapaxes(T, 1, 2).reshape(len(s), 16)
    return out


def write_npz(result, arm, path) -> None:
    """``trajectory.npz``: ``t, q, tip, target, clearance, active, saturated, joint_names``,
    ``s`` (the backbone arc parameters) and ``frames`` (:func:`backbone_frames`)."""
    frames = backbone_frames(result, arm)
    s = np.linspace(0.0, arm.n_sections, frames.shape[1])
    arrays = dict(
        t=result.t, q=result.q, tip=result.tip, target=result.target, clearance=result.clearance,
        active=result.active, saturated=result.saturated, joint_names=np.array(result.joint_names), s=s,
        frames=frames,
    )  # fmt: skip
    _atomic(Path(path), lambda tmp: np.savez_compressed(tmp, **arrays))


OUTPUT_NAMES = ("summary.json", "trajectory.csv", "trajectory.npz")


def write_outputs(result, out_dir, arm=None) -> list[Path]:
    """Write ``summary.json``, ``trajectory.csv`` and (given the arm) ``trajectory.npz`` into ``out_dir``
    (each file atomically; the command line stages the whole folder, see :class:`OutputSet`)."""
    out = Path(out_dir)
    paths = [out / "summary.json", out / "trajectory.csv"]
    write_summary(result, paths[0])
    write_trajectory(result, paths[1])
    if arm is not None:
        paths.append(out / "trajectory.npz")
        write_npz(result, arm, paths[2])
    return paths


# ---------------------------------------------------------------- control logs (run --log, replay)
LOG_MAGIC = "# contarm control log 1"


def control_log_columns(joint_names, readings_shape) -> list[str]:
    """The columns of a control log: ``tick,t,<joints>,target_x,target_y,target_z,
    r<band>_<sensor>...,qdot_<joints>`` (bands in :attr:`contarm.Controller.band_s` order)."""
    nb, ns = readings_shape
    return (
        ["tick", "t", *joint_names, "target_x", "target_y", "target_z"]
        + [f"r{b}_{j}" for b in range(nb) for j in range(ns)]
        + [f"qdot_{n}" for n in joint_names]
    )


class ControlLog:
    """Collects the ticks of a control session (``add(t, q, readings, target, qdot)``) and
    writes them with :meth:`write` (the settings the replay needs on a comment line first)."""

    def __init__(self, settings: dict, joint_names, readings_shape) -> None:
        self.settings, self.joint_names, self.readings_shape = settings, list(joint_names), tuple(readings_shape)
        self.rows: list[np.ndarray] = []

    def add(self, t, q, readings, target, qdot) -> None:
        self.rows.append(np.concatenate([[len(self.rows), t], q, target, np.ravel(readings), qdot]))

    def write(self, path) -> None:
        cols = control_log_columns(self.joint_names, self.readings_shape)
        with open(path, "w", newline="") as f:
            f.write(LOG_MAGIC + "\n")
            f.write("# settings: " + json.dumps(self.settings, allow_nan=False, separators=(",", ":")) + "\n")
            f.write(",".join(cols) + "\n")
            for r in self.rows:
                f.write(",".join([f"{int(r[0])}"] + [f"{v:.17g}" for v in r[1:]]) + "\n")


def read_control_log(path):
    """A control log written by :class:`ControlLog`: ``(settings, columns, data (ticks, cols))``.
    Raises :class:`contarm._input.InputError` naming the file and what is wrong."""
    from ._input import MAX_LOG_BYTES, InputError, read_input_file

    try:  # a regular file of at most MAX_LOG_BYTES (not a FIFO, not /dev/zero)
        text = read_input_file(path, MAX_LOG_BYTES).decode("utf-8")
    except InputError as e:
        raise InputError(str(e) if str(path) in str(e) else f"{path}: {e}") from None
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: cannot read: {e}") from None
    text = text.replace("\r\n", "\n")  # (a log that went through Windows or git's autocrlf)
    parts = text.split("\n", 3)
    first, second, header, body = parts + [""] * (4 - len(parts))
    if first != LOG_MAGIC:
        raise InputError(f"{path}: expected a control log (its first line {LOG_MAGIC!r}), got {first[:60]!r}")
    if not second.startswith("# settings: "):
        raise InputError(f"{path}: line 2: expected '# settings: {{...}}' (JSON), got {second[:60]!r}")
    try:
        settings = json.loads(second[len("# settings: ") :])
    except ValueError as e:
        raise InputError(f"{path}: line 2: expected the settings as JSON, got: {e}") from None
    if not isinstance(settings, dict):
        raise InputError(f"{path}: line 2: expected the settings as a JSON object, got {type(settings).__name__}")
    missing = [k for k in ("arm", "sensing", "controller", "planning") if k not in settings]
    if missing:
        raise InputError(f"{path}: line 2: expected the settings' {', '.join(missing)}, got {sorted(settings)}")
    cols = header.split(",")
    rows = body.split("\n")
    while rows and not rows[-1].strip():  # (the file's final line break, or a few)
        rows.pop()
    gap = next((i for i, ln in enumerate(rows) if not ln.strip()), None)
    if gap is not None:  # (every later message names lines as rows + 4: no row may be skipped)
        raise InputError(f"{path}: line {gap + 4}: expected a tick's row, got an empty line")
    data = np.empty((len(rows), len(cols)))
    for i, ln in enumerate(rows):
        parts = ln.split(",")
        if len(parts) != len(cols):
            raise InputError(f"{path}: line {i + 4}: expected {len(cols)} values, got {len(parts)}")
        for j, x in enumerate(parts):
            try:
                data[i, j] = float(x)
            except ValueError:
                raise InputError(f"{path}: line {i + 4}: {cols[j]}: expected a number, got {x[:40]!r}") from None
    return settings, cols, data
