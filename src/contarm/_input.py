"""The input boundary: every byte that comes from a user's file passes here.

* :func:`check_input_file` / :func:`read_input_file` -- a path must name a
  regular file (not a directory, device, FIFO or socket: ``/dev/zero`` is
  refused before a byte is read) no larger than a cap; reading stops at the cap
  even if the file grows meanwhile.  Scenario files are capped at
  :data:`MAX_SCENARIO_BYTES`, data files (point clouds, meshes, scans) at
  :data:`MAX_DATA_BYTES`.  Any loader of a new kind of data file calls these.
* :func:`load_yaml` -- a YAML loader (PyYAML's safe loader, plain scalars read by YAML 1.2's core
  schema: ``off`` and ``no`` are text, ``010`` is 10, ``1e-3`` a number) that rejects
  duplicate keys and keys that are not strings, limits nesting
  (:data:`MAX_DEPTH`), aliases (:data:`MAX_ALIASES`) and the size of the
  document with aliases expanded (:data:`MAX_NODES`), refuses recursive aliases,
  and turns every parser failure into one line ``file:line:column: reason``.
* :func:`read_points_file` -- ``(m, 3)`` float points from ``.npy`` (no pickles,
  real numbers only, the header's size checked against the file before any
  allocation) or ``.csv`` (``x,y,z`` rows).

Every failure raises :class:`InputError` (a ``ValueError``) with a message that
can be shown to a person as it is; callers add the file and field.
"""

from __future__ import annotations

import io
import os
import re
import stat
from pathlib import Path
from typing import Any

import numpy as np
import yaml

#: Largest scenario file read (bytes).
MAX_SCENARIO_BYTES = 1 << 20  # 1 MiB
#: Largest data file read (points, scans), bytes.
MAX_DATA_BYTES = 32 << 20  # 32 MiB
#: Largest mesh file read, bytes (a binary STL of 10^6 triangles is 48 MiB).
MAX_MESH_BYTES = 128 << 20  # 128 MiB
#: the largest control log `contarm replay` reads (~1 MB per 500 ticks of a 12-joint arm)
MAX_LOG_BYTES = 256 << 20  # 256 MiB
#: Deepest nesting of YAML collections (a scenario needs 5).
MAX_DEPTH = 32
#: Most YAML aliases (``*name``) in one file.
MAX_ALIASES = 100
#: Most YAML nodes in one document, counted with every alias expanded.
MAX_NODES = 250_000
#: Longest scalar (characters) in a YAML file.
MAX_SCALAR = 10_000
#: Most points read from one points file.
MAX_POINTS = 1_000_000
#: Largest coordinate (m) anywhere in a scenario (the schema's bound on lengths and positions).
MAX_COORDINATE = 1000.0


class InputError(ValueError):
    """Input that cannot be used; the message is one line for a person."""


_KIND = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
)


def _kind(mode: int) -> str:
    for test, name in _KIND:
        if test(mode):
            return name
    return "not a regular file"


def _size_text(n: int) -> str:
    return f"{n / (1 << 20):.1f} MiB" if n >= 1 << 20 else f"{n} bytes"


def _check_stat(st: os.stat_result, max_bytes: int) -> None:
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"expected a regular file, got {_kind(st.st_mode)}")
    if st.st_size > max_bytes:
        raise InputError(
            f"file too large: {st.st_size} bytes, the limit is {max_bytes} bytes ({_size_text(max_bytes)})"
        )


def check_input_file(path: str | Path, max_bytes: int = MAX_DATA_BYTES) -> Path:
    """The path of an existing regular file of at most ``max_bytes``; :class:`InputError` otherwise.

    For loaders that must hand a path to another library; prefer :func:`read_input_file`."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise InputError(f"no such file: {p}") from None
    except (OSError, ValueError) as e:  # ValueError: a NUL in the path
        raise InputError(f"cannot open {p}: {getattr(e, 'strerror', None) or e}") from None
    _check_stat(st, max_bytes)
    return p


def read_input_file(path: str | Path, max_bytes: int = MAX_DATA_BYTES) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (checked on the open file, so a
    file swapped or grown after a check is still caught)."""
    p = Path(path)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(p, flags)
    except FileNotFoundError:
        raise InputError(f"no such file: {p}") from None
    except (OSError, ValueError) as e:
        raise InputError(f"cannot open {p}: {getattr(e, 'strerror', None) or e}") from None
    try:
        _check_stat(os.fstat(fd), max_bytes)
        os.set_blocking(fd, True)
        chunks, total = [], 0
        while True:
            b = os.read(fd, min(1 << 20, max_bytes + 1 - total))
            if not b:
                break
            chunks.append(b)
            total += len(b)
            if total > max_bytes:
                raise InputError(f"file too large: more than the limit of {_size_text(max_bytes)}")
        return b"".join(chunks)
    except OSError as e:
        raise InputError(f"cannot read {p}: {e.strerror or e}") from None
    finally:
        os.close(fd)


# ---------------------------------------------------------------------- YAML
def _where(mark) -> str:
    return f"{mark.line + 1}:{mark.column + 1}" if mark is not None else ""


class _LimitedComposer(yaml.composer.Composer):
    """PyYAML's composer with the nesting depth and alias count limited while composing
    (it composes recursively: a deep document must be stopped before Python's stack is)."""

    def compose_node(self, parent, index):
        if not hasattr(self, "_depth"):
            self._depth = self._aliases = 0
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise InputError(f"{_where(self.peek_event().start_mark)}: more than {MAX_ALIASES} aliases")
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise InputError(f"{_where(self.peek_event().start_mark)}: nested deeper than {MAX_DEPTH} levels")
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


class _Limited(_LimitedComposer, yaml.SafeLoader):
    """The safe loader (pure Python) with the limited composer."""


if getattr(yaml, "__with_libyaml__", False):

    class _CLimited(_LimitedComposer, yaml.cyaml.CParser, yaml.constructor.SafeConstructor, yaml.resolver.Resolver):
        """LibYAML's scanner and parser (about 10 times faster) under the limited Python composer."""

        def __init__(self, stream) -> None:
            yaml.cyaml.CParser.__init__(self, stream)
            yaml.constructor.SafeConstructor.__init__(self)
            yaml.resolver.Resolver.__init__(self)
            yaml.composer.Composer.__init__(self)

    _LOADER = _CLimited
else:  # pragma: no cover - PyYAML built without LibYAML
    _LOADER = _Limited


# Plain scalars are resolved by YAML 1.2's core schema, as YAML 1.2 and most users read them,
# not by PyYAML's YAML 1.1 rules: there ``off``, ``no``, ``y`` are booleans (a scenario named
# ``off`` was "expected string, got False"), ``1:30`` is 90, ``010`` is 8, ``=`` a "value",
# ``2026-12-22`` a date, while ``1e1`` is a string (its floats need a dot).  Here booleans are
# ``true``/``false`` (also ``True``, ``TRUE``...), null is ``~``, ``null`` or nothing, integers are
# decimal, ``0o17`` or ``0x1f``, floats ``1.5``, ``1e-3``, ``.5``, ``.inf``, ``.nan``; anything else
# is a string (``1e400`` is inf, refused as such where a finite number is expected).
_CORE_RESOLVERS = (
    ("tag:yaml.org,2002:bool", r"^(?:true|True|TRUE|false|False|FALSE)$", "tTfF"),
    ("tag:yaml.org,2002:null", r"^(?:~|null|Null|NULL|)$", ["~", "n", "N", ""]),
    ("tag:yaml.org,2002:int", r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$", "-+0123456789"),
    (
        "tag:yaml.org,2002:float",
        r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$",
        "-+0123456789.",
    ),
    ("tag:yaml.org,2002:merge", r"^(?:<<)$", "<"),
)


def core_resolvers(cls, replace: bool = True) -> None:
    """Give a PyYAML loader (``replace``) or dumper (``replace=False``: added to YAML 1.1's, so a
    string either schema would read as something else is written quoted) the core schema."""
    if replace:
        cls.yaml_implicit_resolvers = {}
    for tag, pattern, first in _CORE_RESOLVERS:
        cls.add_implicit_resolver(tag, re.compile(pattern), list(first))


_CORE = {tag: re.compile(pattern) for tag, pattern, _ in _CORE_RESOLVERS}


def _core_scalar(loader, node, tag: str, what: str) -> str:
    """A scalar's text when it is a valid ``what`` of the core schema (an explicit ``!!int 1:30``
    or ``!!bool off`` too: YAML 1.1's constructors would read 90 and false)."""
    v = loader.construct_scalar(node)
    if not _CORE[tag].match(v):
        raise InputError(f"{_where(node.start_mark)}: expected {what}, got {v!r}")
    return v


def _core_int(loader, node) -> int:
    v = _core_scalar(loader, node, "tag:yaml.org,2002:int", "an integer (decimal, 0o17 or 0x1f)")
    if v.startswith(("0o", "0x")):
        return int(v[2:], 8 if v[1] == "o" else 16)
    return int(v)  # decimal, leading zeros too (YAML 1.1 read 010 as 8)


def _core_float(loader, node) -> float:
    v = _core_scalar(loader, node, "tag:yaml.org,2002:float", "a number (1.5, 1e-3, .inf)").lower()
    return float(v.replace(".inf", "inf").replace(".nan", "nan"))


def _core_bool(loader, node) -> bool:
    return _core_scalar(loader, node, "tag:yaml.org,2002:bool", "true or false").lower() == "true"


for _cls in {_Limited, _LOADER}:
    core_resolvers(_cls)
    _cls.add_constructor("tag:yaml.org,2002:int", _core_int)
    _cls.add_constructor("tag:yaml.org,2002:float", _core_float)
    _cls.add_constructor("tag:yaml.org,2002:bool", _core_bool)


def yaml_value(text: str):
    """One YAML value (a ``--set`` value) read as a scenario file's values are: the same limits,
    duplicate keys refused (:class:`InputError`)."""
    return load_yaml(text)


_STR = "tag:yaml.org,2002:str"
_MERGE = "tag:yaml.org,2002:merge"
_INT = "tag:yaml.org,2002:int"
_FLOAT = "tag:yaml.org,2002:float"


def _check_graph(root) -> None:
    """Duplicate and non-string keys, long scalars, recursive aliases, and the size and depth
    of the document with aliases expanded, all reported at ``line:column``."""
    memo: dict[int, tuple[int, int]] = {}  # id(node) -> (expanded size, height)
    on_stack: set[int] = set()

    def visit(node) -> tuple[int, int]:
        key = id(node)
        if key in memo:
            return memo[key]
        if key in on_stack:
            raise InputError(f"{_where(node.start_mark)}: recursive alias (a collection that contains itself)")
        if isinstance(node, yaml.ScalarNode):
            if len(node.value) > MAX_SCALAR:
                raise InputError(f"{_where(node.start_mark)}: a value longer than {MAX_SCALAR} characters")
            if node.tag in (_INT, _FLOAT) and len(node.value) > 40:
                raise InputError(f"{_where(node.start_mark)}: a number of {len(node.value)} characters")
            memo[key] = (1, 0)
            return memo[key]
        on_stack.add(key)
        size, height = 1, 0
        if isinstance(node, yaml.MappingNode):
            seen: dict[str, Any] = {}
            children = []
            merged = None
            for k, v in node.value:
                if k.tag == _MERGE:
                    if merged is not None:  # (PyYAML keeps the last of two, silently)
                        raise InputError(f"{_where(k.start_mark)}: duplicate key '<<' (first at {_where(merged)})")
                    merged = k.start_mark
                    children.append(v)
                    continue
                if not isinstance(k, yaml.ScalarNode) or k.tag != _STR:
                    shown = k.value if isinstance(k, yaml.ScalarNode) else "a collection"
                    raise InputError(f"{_where(k.start_mark)}: expected a text key, got {shown!r}")
                if k.value in seen:
                    raise InputError(
                        f"{_where(k.start_mark)}: duplicate key {k.value!r} (first at {_where(seen[k.value])})"
                    )
                seen[k.value] = k.start_mark
                children.append(v)
        else:
            children = list(node.value)
        for c in children:
            s, h = visit(c)
            size += s
            height = max(height, h + 1)
            if size > MAX_NODES:
                raise InputError(
                    f"{_where(node.start_mark)}: more than {MAX_NODES} values with aliases expanded "
                    "(large point sets belong in a points file)"
                )
            if height > MAX_DEPTH:
                raise InputError(f"{_where(node.start_mark)}: nested deeper than {MAX_DEPTH} levels (through aliases)")
        on_stack.discard(key)
        memo[key] = (size, height)
        return memo[key]

    visit(root)


def _check_version(text: str) -> None:
    """A ``%YAML 1.1`` directive is refused: its plain values would mean otherwise here."""
    for i, line in enumerate(text.splitlines()[:100]):
        if line.startswith("%YAML"):
            version = line.split()[1] if len(line.split()) > 1 else ""
            if version != "1.2":
                raise InputError(
                    f"{i + 1}:1: a %YAML {version} document: contarm reads YAML 1.2 (its core schema: off and no "
                    "are text, 010 is 10), expected %YAML 1.2 or no %YAML line"
                )
        elif line.strip() and not line.lstrip().startswith("#") and not line.startswith("%"):
            return


def load_yaml(data: bytes | str) -> Any:
    """Parse one YAML document safely (see the module docstring); ``None`` for an empty one.

    Raises :class:`InputError` ``"line:column: reason"`` (the caller prefixes the file)."""
    if isinstance(data, bytes):
        if data.startswith(b"\xef\xbb\xbf"):
            data = data[3:]
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as e:
            raise InputError(f"not UTF-8 text (byte {e.start})") from None
    else:
        text = data
    loader = None
    try:
        _check_version(text)
        loader = _LOADER(text)
        node = loader.get_single_node()
        if node is None:
            return None
        _check_graph(node)
        return loader.construct_document(node)
    except InputError:
        raise
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        reason = " ".join(x for x in (e.context, e.problem) if x) or "invalid"
        raise InputError(f"{_where(mark)}: not valid YAML: {reason}") from None
    except yaml.reader.ReaderError as e:  # a control character
        line = text.count("\n", 0, e.position) + 1
        col = e.position - (text.rfind("\n", 0, e.position) + 1) + 1
        raise InputError(
            f"{line}:{col}: not valid YAML: a control character (#x{e.character:04x}) is not allowed"
        ) from None
    except yaml.YAMLError as e:
        raise InputError(f"not valid YAML: {' '.join(str(e).split())[:200]}") from None
    except (ValueError, TypeError, OverflowError) as e:  # a constructor's conversion failure
        raise InputError(f"not valid YAML: {' '.join(str(e).split())[:200]}") from None
    finally:
        if loader is not None:
            loader.dispose()


# -------------------------------------------------------------- data files
def _npy_points(raw: bytes) -> np.ndarray:
    f = io.BytesIO(raw)
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
        else:
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
    except (ValueError, OSError, SyntaxError, TypeError) as e:
        raise InputError(f"not a .npy file: {' '.join(str(e).split())[:160]}") from None
    if dtype.hasobject:
        raise InputError("expected a numeric .npy array, got one of Python objects (pickles are refused)")
    if dtype.kind not in "fiu" or dtype.fields is not None or dtype.subdtype is not None:
        raise InputError(f"expected real numbers in the .npy array, got dtype {dtype}")
    count = int(np.prod(shape, dtype=object)) if shape else 1
    if count * dtype.itemsize != len(raw) - f.tell():
        raise InputError(
            f"the .npy header announces shape {shape} ({count * dtype.itemsize} bytes of data), "
            f"the file holds {len(raw) - f.tell()}"
        )
    f.seek(0)
    try:
        return np.load(f, allow_pickle=False)
    except (ValueError, OSError) as e:
        raise InputError(f"cannot read the .npy array: {' '.join(str(e).split())[:160]}") from None


def _csv_points(raw: bytes) -> np.ndarray:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"not UTF-8 text (byte {e.start})") from None
    if not text.strip():
        return np.zeros((0, 3))
    try:
        return np.loadtxt(io.StringIO(text), delimiter=",", ndmin=2, dtype=float)
    except ValueError as e:
        raise InputError(f"expected rows of x,y,z numbers: {' '.join(str(e).split())[:160]}") from None


def _scan_reader(suffix: str):
    """A reader of ``.ply``/``.pcd``/``.xyz`` scans (trimesh, pypcd4: the mesh extra)."""

    def read(raw: bytes) -> np.ndarray:
        from .world._files import points_from_bytes

        try:
            pts = points_from_bytes(raw, suffix, "the file")  # (the caller names the file)
        except ValueError as e:
            msg = " ".join(str(e).split())
            if not msg.startswith(("expected", "reading")):  # a reader's own wording (pydantic, numpy)
                msg = f"cannot read the {suffix} scan: {msg[:160]}"
            raise InputError(msg[:300]) from None
        except Exception as e:  # noqa: BLE001 - a reader's failure on a malformed file is bad input
            raise InputError(
                f"cannot read the {suffix} scan: {' '.join(str(e).split())[:160] or type(e).__name__}"
            ) from None
        return np.asarray(pts, dtype=float).reshape(-1, 3) if np.asarray(pts).size else np.zeros((0, 3))

    return read


POINT_READERS = {".npy": _npy_points, ".csv": _csv_points, **{s: _scan_reader(s) for s in (".ply", ".pcd", ".xyz")}}


def read_points_file(path: str | Path, max_bytes: int = MAX_DATA_BYTES) -> np.ndarray:
    """Finite points ``(m, 3)`` from a ``.npy`` or ``.csv`` file (see the module docstring).

    ``POINT_READERS`` maps a suffix to a function of the file's bytes; a new format adds one."""
    p = Path(path)
    reader = POINT_READERS.get(p.suffix.lower())
    if reader is None:
        raise InputError(f"expected a {' or '.join(sorted(POINT_READERS))} file, got {p.name}")
    pts = reader(read_input_file(p, max_bytes))
    if pts.size == 0:
        raise InputError("expected at least one point, got none")
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"expected points of shape (m, 3), got shape {pts.shape}")
    if len(pts) > MAX_POINTS:
        raise InputError(f"expected at most {MAX_POINTS} points, got {len(pts)}")
    pts = pts.astype(float)
    if not np.all(np.isfinite(pts)):
        raise InputError("expected finite coordinates, got NaN or inf")
    if np.max(np.abs(pts)) > MAX_COORDINATE:
        raise InputError(f"expected coordinates within +-{MAX_COORDINATE:g} m, got {np.max(np.abs(pts)):g}")
    return pts
