"""Reading and writing triangle meshes: PLY (ascii and binary), OBJ, OFF and STL (ascii and binary).

Meshes are plain arrays: ``V : (n, 3) float64`` and ``F : (m, 3) int64``. Polygons are split into
triangle fans on reading; STL's triangle soup is welded into shared vertices (exact coordinate
equality, which is what STL writers produce for shared corners). Every way a file can be wrong
becomes a :class:`geometry.errors.InputError` naming the file and the problem.
"""
from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

from .errors import InputError
from .files import atomic_path

__all__ = ["read_mesh", "write_ply", "write_obj", "SUFFIXES"]

SUFFIXES = (".ply", ".obj", ".off", ".stl")

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def read_mesh(path):
    """Read a triangle mesh from a PLY, OBJ, OFF or STL file.

    Parameters
    ----------
    path : str or os.PathLike
        The file. The format is chosen by the suffix (``.ply``, ``.obj``, ``.off``, ``.stl``).

    Returns
    -------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles as 0-based vertex indices (polygons are fan-triangulated).

    Raises
    ------
    InputError
        If the file is missing, of an unknown format, malformed, or holds no triangles.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise InputError(f"unknown mesh format {path.suffix or '(no suffix)'!r}", path=path,
                         hint="give a .ply, .obj, .off or .stl file")
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError("file not found", path=path) from None
    except IsADirectoryError:
        raise InputError("is a folder, not a mesh file", path=path) from None
    except OSError as exc:
        raise InputError(f"cannot read the file ({exc.strerror})", path=path) from None
    reader = {".ply": _read_ply, ".obj": _read_obj, ".off": _read_off, ".stl": _read_stl}[suffix]
    try:
        V, F = reader(data)
    except InputError as exc:
        raise InputError(exc.message, path=path, hint=exc.hint) from None
    except (ValueError, IndexError, UnicodeDecodeError, OverflowError) as exc:
        raise InputError(f"malformed {suffix[1:].upper()} file ({exc})", path=path,
                         hint="re-export the mesh from your modelling program") from None
    return _validated(V, F, path)


def _validated(V, F, path):
    V = np.ascontiguousarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.ascontiguousarray(F, dtype=np.int64).reshape(-1, 3)
    if len(F) == 0:
        raise InputError("the file holds no triangles", path=path,
                         hint="a point cloud is not a mesh: run `rig mesh` to reconstruct a surface")
    if F.min() < 0 or F.max() >= len(V):
        bad = int(np.count_nonzero((F < 0) | (F >= len(V))))
        raise InputError(f"{bad} face corners refer to vertices that do not exist "
                         f"(the file has {len(V)} vertices)", path=path,
                         hint="the file is corrupt or truncated; re-export it")
    if not np.isfinite(V).all():
        raise InputError(f"{int(np.count_nonzero(~np.isfinite(V).all(axis=1)))} vertices have "
                         "non-finite coordinates (NaN or infinity)", path=path,
                         hint="re-export the mesh, or clean it in a mesh editor")
    return V, F


def _fan(polys, counts):
    """Fan-triangulate polygons given as a flat index array and per-polygon corner counts."""
    counts = np.asarray(counts, dtype=np.int64)
    if counts.size and counts.min() < 3:
        raise InputError(f"{int(np.count_nonzero(counts < 3))} faces have fewer than three corners")
    polys = np.asarray(polys, dtype=np.int64)
    if counts.size and (counts == 3).all():
        return polys.reshape(-1, 3)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    ntri = counts - 2
    first = np.repeat(starts, ntri)
    # k-th triangle of a polygon: (p0, p_{k+1}, p_{k+2})
    k = np.arange(ntri.sum()) - np.repeat(np.cumsum(ntri) - ntri, ntri)
    return np.stack([polys[first], polys[first + k + 1], polys[first + k + 2]], axis=1)


# ----------------------------------------------------------------------------------------- PLY

def _read_ply(data: bytes):
    end = re.search(rb"end_header[ \t]*\r?\n", data)
    if not data.startswith(b"ply") or end is None:
        raise InputError("not a PLY file (no 'ply' magic or no 'end_header')")
    header = data[:end.start()].decode("ascii", errors="replace").splitlines()
    body = data[end.end():]
    fmt = None
    elements = []  # [name, count, [(name, dtype) or (name, (count_dtype, item_dtype))]]
    for line in header[1:]:
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            fmt = tok[1]
        elif tok[0] == "element":
            elements.append([tok[1], int(tok[2]), []])
        elif tok[0] == "property":
            if not elements:
                raise InputError("PLY header has a property before any element")
            if tok[1] == "list":
                elements[-1][2].append((tok[4], (_ply_type(tok[2]), _ply_type(tok[3]))))
            else:
                elements[-1][2].append((tok[2], _ply_type(tok[1])))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(f"unknown PLY format {fmt!r}")
    names = [e[0] for e in elements]
    if "vertex" not in names or "face" not in names:
        raise InputError("PLY file has no vertex or no face element",
                         hint="a point cloud is not a mesh: run `rig mesh` to reconstruct a surface")
    if fmt == "ascii":
        values = _ply_ascii(body, elements)
    else:
        values = _ply_binary(body, elements, "<" if fmt == "binary_little_endian" else ">")
    vert = values["vertex"]
    try:
        V = np.stack([vert["x"], vert["y"], vert["z"]], axis=1).astype(np.float64)
    except KeyError:
        raise InputError("PLY vertices have no x, y, z properties") from None
    face = values["face"]
    key = "vertex_indices" if "vertex_indices" in face else ("vertex_index" if "vertex_index" in face else None)
    if key is None:
        raise InputError("PLY faces have no vertex_indices list")
    flat, counts = face[key]
    return V, _fan(flat, counts)


def _ply_type(name):
    try:
        return _PLY_TYPES[name]
    except KeyError:
        raise InputError(f"unknown PLY property type {name!r}") from None


def _ply_binary(body, elements, order):
    values = {}
    offset = 0
    for name, count, props in elements:
        has_list = any(isinstance(t, tuple) for _, t in props)
        if not has_list:
            dtype = np.dtype([(p, order + t) for p, t in props])
            need = dtype.itemsize * count
            if len(body) < offset + need:
                raise InputError(f"PLY file is truncated in its {name} element")
            arr = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
            values[name] = {p: arr[p] for p, _ in props}
            offset += need
            continue
        # Lists: try the common case of one fixed list length (all triangles), checked afterwards.
        result = _ply_binary_fixed(body, offset, count, props, order)
        if result is None:
            result = _ply_binary_general(body, offset, count, props, order)
        values[name], offset = result
    return values


def _ply_binary_fixed(body, offset, count, props, order):
    # Read the first record to learn the list lengths.
    fields = []
    pos = offset
    for p, t in props:
        if isinstance(t, tuple):
            ct, it = (np.dtype(order + x) for x in t)
            if len(body) < pos + ct.itemsize:
                raise InputError("PLY file is truncated in its face element")
            n = int(np.frombuffer(body, dtype=ct, count=1, offset=pos)[0]) if count else 3
            fields += [(p + "@n", ct), (p, it, (n,))]
            pos += ct.itemsize + n * it.itemsize
        else:
            dt = np.dtype(order + t)
            fields.append((p, dt))
            pos += dt.itemsize
    dtype = np.dtype(fields)
    if len(body) < offset + dtype.itemsize * count:
        return None
    arr = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
    out = {}
    for p, t in props:
        if isinstance(t, tuple):
            n = arr[p].shape[1] if arr[p].ndim == 2 else 1
            if count and not (arr[p + "@n"] == n).all():
                return None
            out[p] = (arr[p].reshape(-1), np.full(count, n, dtype=np.int64))
        else:
            out[p] = arr[p]
    return out, offset + dtype.itemsize * count


def _ply_binary_general(body, offset, count, props, order):
    # Mixed polygon sizes: the record layout changes per record, so walk them one by one.
    cols = {p: [] for p, _ in props}
    lens = {p: [] for p, t in props if isinstance(t, tuple)}
    pos = offset
    for _ in range(count):
        for p, t in props:
            if isinstance(t, tuple):
                ct, it = (np.dtype(order + x) for x in t)
                n = int(np.frombuffer(body, dtype=ct, count=1, offset=pos)[0])
                pos += ct.itemsize
                cols[p].append(np.frombuffer(body, dtype=it, count=n, offset=pos))
                lens[p].append(n)
                pos += n * it.itemsize
            else:
                dt = np.dtype(order + t)
                cols[p].append(np.frombuffer(body, dtype=dt, count=1, offset=pos)[0])
                pos += dt.itemsize
    out = {}
    for p, t in props:
        if isinstance(t, tuple):
            flat = np.concatenate(cols[p]) if cols[p] else np.zeros(0, np.int64)
            out[p] = (flat, np.asarray(lens[p], dtype=np.int64))
        else:
            out[p] = np.asarray(cols[p])
    return out, pos


def _ply_ascii(body, elements):
    lines = body.decode("ascii").splitlines()
    lines = [ln for ln in lines if ln.strip() and not ln.startswith("comment")]
    values = {}
    start = 0
    for name, count, props in elements:
        chunk = lines[start:start + count]
        if len(chunk) < count:
            raise InputError(f"PLY file is truncated in its {name} element "
                             f"({len(chunk)} of {count} lines)")
        start += count
        has_list = any(isinstance(t, tuple) for _, t in props)
        if not has_list:
            arr = np.array(" ".join(chunk).split(), dtype=np.float64).reshape(count, len(props))
            values[name] = {p: arr[:, k] for k, (p, _) in enumerate(props)}
            continue
        rows = [ln.split() for ln in chunk]
        widths = {len(r) for r in rows}
        out = {}
        if len(widths) == 1 and len(props) == 1:
            arr = np.array(rows, dtype=np.float64) if rows else np.zeros((0, 4))
            n = arr[:, 0].astype(np.int64)
            if (n != arr.shape[1] - 1).any():
                raise InputError(f"PLY {name} list lengths do not match their lines")
            out[props[0][0]] = (arr[:, 1:].astype(np.int64).reshape(-1), n)
        else:
            cols = {p: [] for p, _ in props}
            for r in rows:
                k = 0
                for p, t in props:
                    if isinstance(t, tuple):
                        n = int(r[k])
                        cols[p].append((r[k + 1:k + 1 + n], n))
                        k += 1 + n
                    else:
                        cols[p].append(float(r[k]))
                        k += 1
            for p, t in props:
                if isinstance(t, tuple):
                    flat = [x for items, _ in cols[p] for x in items]
                    out[p] = (np.array(flat, dtype=np.int64), np.array([n for _, n in cols[p]], dtype=np.int64))
                else:
                    out[p] = np.array(cols[p])
        values[name] = out
    return values


# ----------------------------------------------------------------------------------------- OBJ

def _read_obj(data: bytes):
    text = data.decode("utf-8", errors="replace")
    vlines, flines = [], []
    for line in text.splitlines():
        if line.startswith("v "):
            vlines.append(line[2:])
        elif line.startswith("f "):
            flines.append(line[2:])
    if not vlines:
        raise InputError("OBJ file has no vertices ('v' lines)")
    vrows = [ln.split() for ln in vlines]
    if {len(r) for r in vrows} == {3}:
        V = np.array(vrows, dtype=np.float64)
    else:
        V = np.array([r[:3] for r in vrows], dtype=np.float64)
    if V.shape[1] != 3:
        raise InputError("OBJ vertex lines need three coordinates")
    if not flines:
        return V, np.zeros((0, 3), np.int64)
    frows = [[tok.split("/", 1)[0] for tok in ln.split()] for ln in flines]
    counts = np.array([len(r) for r in frows], dtype=np.int64)
    flat = np.array([t for r in frows for t in r], dtype=np.int64)
    # OBJ indices are 1-based; negative ones count back from the end of the vertex list.
    flat = np.where(flat < 0, len(V) + flat, flat - 1)
    return V, _fan(flat, counts)


# ----------------------------------------------------------------------------------------- OFF

def _read_off(data: bytes):
    text = data.decode("utf-8", errors="replace")
    lines = [ln.split("#", 1)[0].strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    first = lines[0].split() if lines else []
    if not first or not first[0].endswith("OFF"):
        raise InputError("not an OFF file (no 'OFF' header)")
    rest = lines[1:]
    if len(first) > 1:  # counts on the header line
        rest = [" ".join(first[1:])] + rest
    counts_line = rest[0].split()
    nv, nf = int(counts_line[0]), int(counts_line[1])
    vl = rest[1:1 + nv]
    fl = rest[1 + nv:1 + nv + nf]
    if len(vl) < nv or len(fl) < nf:
        raise InputError(f"OFF file is truncated ({len(vl)} of {nv} vertices, {len(fl)} of {nf} faces)")
    vrows = [ln.split() for ln in vl]
    V = np.array([r[:3] for r in vrows], dtype=np.float64)
    frows = [ln.split() for ln in fl]
    counts = np.array([int(r[0]) for r in frows], dtype=np.int64)
    flat = np.array([t for r, n in zip(frows, counts) for t in r[1:1 + n]], dtype=np.int64)
    if flat.size != counts.sum():
        raise InputError("OFF face lines are shorter than their corner counts")
    return V, _fan(flat, counts)


# ----------------------------------------------------------------------------------------- STL

def _read_stl(data: bytes):
    binary = len(data) >= 84 and len(data) == 84 + 50 * int(np.frombuffer(data, "<u4", 1, 80)[0])
    if binary:
        n = int(np.frombuffer(data, "<u4", 1, 80)[0])
        rec = np.dtype([("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])
        tri = np.frombuffer(data, dtype=rec, count=n, offset=84)["v"].reshape(-1, 3)
    else:
        text = data.decode("ascii", errors="replace")
        if not text.lstrip().lower().startswith("solid"):
            raise InputError("not an STL file (neither binary of the right length nor ascii 'solid')")
        nums = re.findall(r"vertex\s+(\S+)\s+(\S+)\s+(\S+)", text)
        if len(nums) % 3:
            raise InputError("ascii STL has a facet without three vertices")
        tri = np.array(nums, dtype=np.float64).reshape(-1, 3)
    if len(tri) == 0:
        raise InputError("the STL file holds no triangles")
    # Weld corners with identical coordinates into shared vertices.
    V, inverse = np.unique(tri, axis=0, return_inverse=True)
    return V.astype(np.float64), inverse.reshape(-1, 3)


# ----------------------------------------------------------------------------------------- writing

def write_ply(path, V, F, vertex_colors=None, normals=None):
    """Write a binary little-endian PLY file atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination.
    V : (n, 3) float
        Vertex positions (written as double).
    F : (m, 3) int
        Triangles.
    vertex_colors : (n, 3) uint8 or float in [0, 1], optional
        Per-vertex RGB.
    normals : (n, 3) float, optional
        Per-vertex normals.

    Returns
    -------
    path : pathlib.Path
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    header = ["ply", "format binary_little_endian 1.0", "comment written by Leafweave",
              f"element vertex {len(V)}", "property double x", "property double y", "property double z"]
    if normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
        header += ["property float nx", "property float ny", "property float nz"]
    if vertex_colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header += [f"element face {len(F)}", "property list uchar int vertex_indices", "end_header"]
    vert = np.empty(len(V), dtype=np.dtype(fields))
    vert["x"], vert["y"], vert["z"] = V.T
    if normals is not None:
        N = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        vert["nx"], vert["ny"], vert["nz"] = N.T
    if vertex_colors is not None:
        C = np.asarray(vertex_colors)
        if C.dtype.kind == "f":
            C = np.clip(np.rint(C * 255.0), 0, 255)
        C = C.astype(np.uint8).reshape(-1, C.shape[-1])[:, :3]
        vert["red"], vert["green"], vert["blue"] = C.T
    face = np.empty(len(F), dtype=np.dtype([("n", "u1"), ("v", "<i4", (3,))]))
    face["n"] = 3
    face["v"] = F
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(("\n".join(header) + "\n").encode("ascii"))
            fh.write(vert.tobytes())
            fh.write(face.tobytes())
    return path


def write_obj(path, V, F, uv=None, uv_faces=None):
    """Write a Wavefront OBJ file atomically, optionally with texture coordinates.

    Parameters
    ----------
    path : str or os.PathLike
        Destination.
    V : (n, 3) float
        Vertex positions.
    F : (m, 3) int
        Triangles.
    uv : (k, 2) float, optional
        Texture coordinates, written as ``vt`` lines.
    uv_faces : (m, 3) int, optional
        For each face corner, its row of ``uv`` (``f v/vt``). Without it, ``uv`` is per vertex
        (``k == n``) and a corner uses its vertex's row.

    Returns
    -------
    path : pathlib.Path
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    buf = io.StringIO()
    buf.write("# written by Leafweave\n")
    np.savetxt(buf, V, fmt="v %.9g %.9g %.9g")
    if uv is not None:
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        if uv_faces is None:
            if len(uv) != len(V):
                raise ValueError("per-vertex uv needs one row per vertex")
            uv_faces = F
        uv_faces = np.asarray(uv_faces, dtype=np.int64).reshape(-1, 3)
        if uv_faces.shape != F.shape:
            raise ValueError("uv_faces must have the shape of F")
        np.savetxt(buf, uv, fmt="vt %.9g %.9g")
        both = np.empty((len(F), 6), dtype=np.int64)
        both[:, 0::2] = F + 1
        both[:, 1::2] = uv_faces + 1
        np.savetxt(buf, both, fmt="f %d/%d %d/%d %d/%d")
    else:
        np.savetxt(buf, F + 1, fmt="f %d %d %d")
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(buf.getvalue(), encoding="ascii")
    return path
