"""Reading and writing meshes in every supported format, and clear errors for bad files."""
import struct

import numpy as np
import pytest

from geometry.errors import InputError
from geometry.mesh_io import read_mesh, write_obj, write_ply
from tests.geometry.meshes import flat_annulus

TET_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
TET_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def _same_mesh(V, F, V2, F2):
    """Equal up to vertex order: compare the sets of triangles as coordinate triples."""
    def tris(V, F):
        T = np.round(V[F], 6)
        # rotate each triangle so its smallest corner comes first (keeps orientation)
        k = np.lexsort(T.transpose(2, 0, 1)[::-1].reshape(3, -1)).reshape(-1)
        del k
        key = [tuple(map(tuple, t)) for t in T]
        norm = []
        for t in key:
            r = min(range(3), key=lambda i: t[i])
            norm.append(t[r:] + t[:r])
        return sorted(norm)
    assert len(F) == len(F2)
    assert tris(V, F) == tris(V2, F2)


def test_ply_binary_roundtrip(tmp_path):
    V, F = flat_annulus(n_vertices=300)
    colors = np.random.default_rng(1).integers(0, 255, (len(V), 3)).astype(np.uint8)
    p = write_ply(tmp_path / "a.ply", V, F, vertex_colors=colors, normals=np.ones_like(V))
    V2, F2 = read_mesh(p)
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)
    assert V2.dtype == np.float64 and F2.dtype == np.int64


def test_ply_ascii_with_quad_and_big_endian(tmp_path):
    text = ("ply\nformat ascii 1.0\ncomment a unit square as one quad\nelement vertex 4\n"
            "property float x\nproperty float y\nproperty float z\nelement face 1\n"
            "property list uchar int vertex_indices\nend_header\n"
            "0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n")
    (tmp_path / "q.ply").write_text(text)
    V, F = read_mesh(tmp_path / "q.ply")
    assert V.shape == (4, 3) and F.tolist() == [[0, 1, 2], [0, 2, 3]]
    head = ("ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty double x\n"
            "property double y\nproperty double z\nelement face 4\n"
            "property list uchar int vertex_indices\nend_header\n").encode()
    body = b"".join(struct.pack(">ddd", *v) for v in TET_V)
    body += b"".join(struct.pack(">Biii", 3, *f) for f in TET_F)
    (tmp_path / "t.ply").write_bytes(head + body)
    V, F = read_mesh(tmp_path / "t.ply")
    np.testing.assert_array_equal(V, TET_V)
    np.testing.assert_array_equal(F, TET_F)


def test_ply_binary_mixed_polygons(tmp_path):
    head = ("ply\nformat binary_little_endian 1.0\nelement vertex 5\nproperty float x\n"
            "property float y\nproperty float z\nelement face 2\n"
            "property list uchar uint vertex_indices\nend_header\n").encode()
    P = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0]]
    body = b"".join(struct.pack("<fff", *v) for v in P)
    body += struct.pack("<BIIII", 4, 0, 1, 2, 3) + struct.pack("<BIII", 3, 1, 4, 2)
    (tmp_path / "m.ply").write_bytes(head + body)
    _, F = read_mesh(tmp_path / "m.ply")
    assert F.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 2]]


def test_obj_roundtrip_with_uv_and_slashes(tmp_path):
    uv = np.array([[0, 0], [1, 0], [0, 1], [1, 1], [.5, .5], [.2, .3]], float)
    uvf = np.array([[0, 1, 2], [0, 1, 3], [0, 3, 2], [1, 4, 5]])
    p = write_obj(tmp_path / "t.obj", TET_V, TET_F, uv=uv, uv_faces=uvf)
    text = p.read_text()
    assert text.count("\nvt ") == 6 and "f 1/1 3/2 2/3" in text
    V, F = read_mesh(p)
    np.testing.assert_allclose(V, TET_V)
    np.testing.assert_array_equal(F, TET_F)
    (tmp_path / "n.obj").write_text("v 0 0 0\nv 1 0 0 1\nv 0 1 0\nvn 0 0 1\nf -3//1 -2//1 -1//1\n")
    V, F = read_mesh(tmp_path / "n.obj")
    assert F.tolist() == [[0, 1, 2]]


def test_off(tmp_path):
    (tmp_path / "t.off").write_text("OFF\n# tetrahedron\n4 4 6\n" +
                                    "".join(f"{x} {y} {z}\n" for x, y, z in TET_V) +
                                    "".join(f"3 {a} {b} {c}\n" for a, b, c in TET_F))
    V, F = read_mesh(tmp_path / "t.off")
    np.testing.assert_allclose(V, TET_V)
    np.testing.assert_array_equal(F, TET_F)


def test_stl_binary_and_ascii_are_welded(tmp_path):
    V0, F0 = flat_annulus(n_vertices=200)
    tri = V0[F0].astype(np.float32)
    rec = np.zeros(len(F0), dtype=[("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = tri
    (tmp_path / "b.stl").write_bytes(b"\0" * 80 + struct.pack("<I", len(F0)) + rec.tobytes())
    V, F = read_mesh(tmp_path / "b.stl")
    assert len(V) == len(V0) and len(F) == len(F0)
    _same_mesh(V0.astype(np.float32).astype(float), F0, V, F)
    lines = ["solid x"]
    for t in tri[:50]:
        lines += ["facet normal 0 0 1", "outer loop"] + [f"vertex {a!r} {b!r} {c!r}" for a, b, c in t.tolist()]
        lines += ["endloop", "endfacet"]
    (tmp_path / "a.stl").write_text("\n".join(lines + ["endsolid x"]) + "\n")
    V, F = read_mesh(tmp_path / "a.stl")
    assert len(F) == 50 and len(V) < 150  # shared corners welded


@pytest.mark.parametrize("name, content, words", [
    ("missing.ply", None, "not found"),
    ("x.xyz", b"1 2 3\n", "unknown mesh format"),
    ("bad.ply", b"hello", "not a PLY"),
    ("trunc.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
                  b"property float y\nproperty float z\nelement face 1\n"
                  b"property list uchar int vertex_indices\nend_header\n\0\0\0\0", "truncated"),
    ("range.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "do not exist"),
    ("cloud.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                  b"property float z\nend_header\n0 0 0\n", "no vertex or no face"),
    ("garbage.off", b"OFF\n3 1 0\n0 0 zero\n1 0 0\n0 1 0\n3 0 1 2\n", "malformed"),
    ("empty.obj", b"v 0 0 0\n", "no triangles"),
])
def test_bad_files_raise_input_error(tmp_path, name, content, words):
    p = tmp_path / name
    if content is not None:
        p.write_bytes(content)
    with pytest.raises(InputError) as err:
        read_mesh(p)
    assert words in str(err.value)
    assert str(p) in str(err.value)


def test_write_ply_is_atomic_on_error(tmp_path):
    with pytest.raises(Exception):
        write_ply(tmp_path / "x.ply", TET_V, TET_F, vertex_colors=np.zeros((2, 3)))
    assert list(tmp_path.iterdir()) == []
