"""Reading obstacles from files: triangle meshes and scanned point clouds.

A small adapter in front of well-kept readers, each imported lazily: trimesh (the ``mesh`` extra)
for ``.stl``, ``.obj``, ``.ply``, ``.off`` meshes and ``.ply`` / ``.xyz`` point clouds, pypcd4 for
``.pcd`` clouds, numpy for ``.npy`` / ``.csv``.  Errors are :class:`ValueError` with a one-line
message; a missing extra says which one to install.  The readers take a file's bytes
(:func:`mesh_from_bytes`, :func:`points_from_bytes`), so an input boundary can cap and read the
file once and hand them over; :func:`read_mesh` and :func:`read_points` read a path.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off")
POINT_SUFFIXES = (".npy", ".csv", ".ply", ".pcd", ".xyz")


def _trimesh():
    try:
        import trimesh
    except ImportError:
        raise ValueError("reading meshes and .ply/.xyz scans needs trimesh: pip install 'contarm[mesh]'") from None
    return trimesh


def read_mesh(path: str | Path):
    """Vertices ``(nv, 3)`` and faces ``(nf, 3)`` of a mesh file, as stored (no scale): the
    file's bytes through :func:`mesh_from_bytes`."""
    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ValueError(f"expected a mesh file ({', '.join(MESH_SUFFIXES)}), got {path.name}")
    return mesh_from_bytes(path.read_bytes(), path.suffix, path.name)


class _StlError(ValueError):
    pass


def _check_binary_stl(raw: bytes, name: str) -> None:
    """A binary STL's length against its header's triangle count (84 + 50 n bytes); an ASCII one
    (``solid`` ... ``endsolid``) is left to the reader."""
    ascii_ = raw.removeprefix(b"\xef\xbb\xbf").lstrip()[:5].lower() == b"solid"  # (a BOM, spaces)
    if len(raw) >= 84:
        n = int.from_bytes(raw[80:84], "little")
        if len(raw) == 84 + 50 * n or ascii_:  # binary of the right length, or ASCII
            return
        whole, rest = divmod(len(raw) - 84, 50)
        raise _StlError(
            f"expected {n} triangle{'' if n == 1 else 's'} in {name} (its header's count: {84 + 50 * n} bytes), got "
            f"{len(raw)} bytes ({whole} triangle{'' if whole == 1 else 's'}{f' and {rest} bytes' if rest else ''}): "
            "the file is truncated or not an STL"
        )
    if not ascii_:
        raise _StlError(f"expected an STL file in {name} (84 bytes of header at least), got {len(raw)} bytes")


def mesh_from_bytes(raw: bytes, suffix: str, name: str = "mesh"):
    """Vertices and faces of a mesh file's bytes (``suffix`` one of :data:`MESH_SUFFIXES`).

    Duplicate vertices are merged (an STL stores each triangle's corners apart); faces are
    otherwise kept as they are, so that the checks of :class:`contarm.world.Mesh` see them.
    Taking bytes lets a caller cap and read the file once (an input boundary)."""
    suffix = suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise ValueError(f"expected a mesh file ({', '.join(MESH_SUFFIXES)}), got {name}")
    trimesh = _trimesh()
    try:
        if suffix == ".stl":  # trimesh's STL reader alone: no Trimesh object to cache
            from trimesh.exchange.stl import load_stl

            _check_binary_stl(raw, name)

            kw = load_stl(io.BytesIO(raw))
            v, f = kw["vertices"], kw["faces"]
        else:
            m = trimesh.load(io.BytesIO(raw), file_type=suffix[1:], force="mesh", process=False)
            v, f = m.vertices, m.faces
    except _StlError as e:
        raise ValueError(str(e)) from None
    except Exception as e:  # noqa: BLE001 - any unreadable file is bad input
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        if isinstance(e, KeyError):  # (a reader that found no vertices or faces at all)
            why = f"no {why.strip(chr(39))} found: not a valid {suffix[1:].upper()} file"
        elif not raw.strip():
            why = "the file is empty"
        elif isinstance(e, IndexError):  # (trimesh indexing the vertices with a face's numbers)
            m = re.search(r"index (-?\d+) is out of bounds for axis 0 with size (\d+)", why)
            if m:
                why = (
                    f"a face refers to vertex {int(m[1]) + _FIRST_VERTEX.get(suffix, 0)}, the file has {m[2]} vertices"
                )
        raise ValueError(f"cannot read mesh {name}: {why}") from None
    v = np.asarray(v, dtype=float).reshape(-1, 3)
    f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:  # trimesh drops vertices no face uses: count the file's own
        raise ValueError(f"expected a mesh with faces in {name}, got {_vertices_without_faces(raw, suffix)}")
    if f.min() < 0 or f.max() >= len(v):
        k = int(np.argmax((f < 0).any(axis=1) | (f >= len(v)).any(axis=1)))
        one = _FIRST_VERTEX.get(suffix, 0)  # the file's own numbering: OBJ counts from 1, PLY and OFF from 0
        raise ValueError(
            f"face {k + 1} of {name}: expected vertex numbers {one} to {len(v) - 1 + one}, got "
            f"{', '.join(str(int(x) + one) for x in f[k])}"
        )
    if np.all(np.isfinite(v)):
        v, f = merge_coincident(v, f)
    return v, f


#: the number a mesh format gives its first vertex in a face
_FIRST_VERTEX = {".obj": 1, ".ply": 0, ".off": 0}


def _vertices_without_faces(raw: bytes, suffix: str) -> str:
    """What a mesh file without faces holds, as the file states it ("2 vertices and no faces")."""
    n = None
    if suffix == ".obj":
        n = sum(1 for line in raw.splitlines() if line.split()[:1] == [b"v"])
    elif suffix == ".ply":
        m = re.search(rb"^element\s+vertex\s+(\d+)", raw[:4096], re.MULTILINE)
        n = int(m[1]) if m else None
    elif suffix == ".off":  # OFF, then the counts: vertices faces edges
        words = [w for line in raw[:4096].splitlines() if not line.lstrip().startswith(b"#") for w in line.split()]
        if words[:1] == [b"OFF"] and len(words) > 1 and words[1].isdigit():
            n = int(words[1])
    if n is None:
        return "no faces"
    return f"{n or 'no'} vert{'ex' if n == 1 else 'ices'} and no faces"


def merge_coincident(v: np.ndarray, f: np.ndarray):
    """Merge bit-identical vertices (an STL stores each triangle's corners apart): a hash of the
    coordinates' bits groups them, and the groups are checked, so that a hash collision falls
    back to an exact row sort."""
    bits = np.ascontiguousarray(v + 0.0).view(np.uint64)  # + 0.0: -0.0 and 0.0 alike

    def mix(z):  # splitmix64's finaliser
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))

    with np.errstate(over="ignore"):
        h = mix(mix(mix(bits[:, 0]) ^ bits[:, 1]) ^ bits[:, 2])
    o = np.argsort(h)  # groups of equal hashes, one representative each (no stable sort needed)
    hs = h[o]
    new = np.ones(len(h), dtype=bool)
    new[1:] = hs[1:] != hs[:-1]
    inv = np.empty(len(h), dtype=np.int64)
    inv[o] = np.cumsum(new) - 1
    first = o[new]
    if not np.array_equal(bits[first][inv], bits):
        _, first, inv = np.unique(bits, axis=0, return_index=True, return_inverse=True)
        inv = inv.ravel()
    return v[first], inv[f]


def read_points(path: str | Path) -> np.ndarray:
    """Points ``(k, 3)`` of a cloud file (.npy, .csv x,y,z rows, .ply, .pcd, .xyz)."""
    path = Path(path)
    suf = path.suffix.lower()
    if suf not in POINT_SUFFIXES:
        raise ValueError(f"expected a points file ({', '.join(POINT_SUFFIXES)}), got {path.name}")
    return points_from_bytes(path.read_bytes(), suf, path.name)


def points_from_bytes(raw: bytes, suffix: str, name: str = "points") -> np.ndarray:
    """Points ``(k, 3)`` of a cloud file's bytes (``suffix`` one of :data:`POINT_SUFFIXES`)."""
    suf = suffix.lower()
    if suf == ".npy":
        return np.load(io.BytesIO(raw), allow_pickle=False)
    if suf == ".csv":
        return np.loadtxt(io.StringIO(raw.decode("utf-8")), delimiter=",", ndmin=2)
    if suf == ".pcd":
        try:
            from pypcd4 import PointCloud
        except ImportError:
            raise ValueError("reading .pcd scans needs pypcd4: pip install 'contarm[mesh]'") from None
        _check_pcd_header(raw, name)
        pc = PointCloud.from_fileobj(io.BytesIO(raw))
        missing = [c for c in ("x", "y", "z") if c not in pc.fields]
        if missing:
            raise ValueError(f"expected x, y, z fields in {name}, got {list(pc.fields)}")
        xyz = np.asarray(pc.numpy(("x", "y", "z")), dtype=float)
        if len(xyz) != int(pc.metadata.points):
            raise ValueError(
                f"expected {pc.metadata.points} points in {name} (its header's POINTS), got {len(xyz)}: "
                "the file is truncated or its header is wrong"
            )
        return xyz
    if suf not in (".ply", ".xyz"):
        raise ValueError(f"expected a points file ({', '.join(POINT_SUFFIXES)}), got {name}")
    trimesh = _trimesh()
    if suf == ".xyz":
        from trimesh.exchange.xyz import load_xyz

        kw = load_xyz(io.BytesIO(raw))
        return np.asarray(kw["vertices"], dtype=float).reshape(-1, 3)
    obj = trimesh.load(io.BytesIO(raw), file_type="ply", process=False)
    return np.asarray(obj.vertices, dtype=float).reshape(-1, 3)


def _check_pcd_header(raw: bytes, name: str) -> None:
    """A ``.pcd`` header's counts against each other and against its data (uncompressed binary:
    the data's length must be ``POINTS`` whole points), with messages that name both numbers."""
    fields: dict[str, list[str]] = {}
    start = 0
    while "DATA" not in fields:  # the header's lines only (not the whole file's)
        if start >= len(raw) or len(fields) > 64:
            raise ValueError(f"expected a .pcd header ending in a DATA line in {name}, got none")
        end = raw.find(b"\n", start)
        end = len(raw) if end < 0 else end
        words = raw[start:end].decode("ascii", "replace").split()
        start = end + 1
        if words and not words[0].startswith("#"):
            fields[words[0].upper()] = words[1:]
    for key in ("SIZE", "COUNT", "POINTS"):
        if key not in fields and not (key == "COUNT" and "SIZE" in fields):
            raise ValueError(f"expected a {key} line in the header of {name}, got none")
    try:
        points = int(fields["POINTS"][0])
        sizes = [int(x) for x in fields["SIZE"]]
        counts = [int(x) for x in fields.get("COUNT", ["1"] * len(sizes))]
        width, height = int(fields.get("WIDTH", [points])[0]), int(fields.get("HEIGHT", [1])[0])
    except (ValueError, IndexError):
        raise ValueError(
            f"expected whole numbers in the POINTS, SIZE, COUNT, WIDTH and HEIGHT lines of {name}"
        ) from None
    if width * height != points:
        raise ValueError(f"expected WIDTH x HEIGHT = POINTS in {name}, got {width} x {height} against {points}")
    mode = (fields["DATA"] or ["?"])[0].lower()
    if mode == "binary" and len(sizes) == len(counts):
        step = sum(a * b for a, b in zip(sizes, counts, strict=True))
        have = max(0, len(raw) - start)
        if step > 0 and have != points * step:
            whole, rest = divmod(have, step)
            extra = f" and {rest} bytes" if rest else ""
            why = "the file is truncated" if have < points * step else "more data than its POINTS"
            raise ValueError(
                f"expected {points} points in {name} (its header's POINTS), got {whole}{extra} "
                f"({have} bytes of data, {step} per point): {why}, or its header is wrong"
            )
