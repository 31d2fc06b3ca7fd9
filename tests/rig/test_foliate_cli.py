"""``rig foliate`` end to end: files, report keys, the OBJ's conformality, and clear errors."""
import json
import sys
import types

import numpy as np
import pytest

from geometry.mesh_io import write_ply
from geometry.quality import quasi_conformal_ratio
from rig.cli import main
from tests.geometry import meshes


def _read_obj_uv(path):
    """Independent little OBJ reader: vertices, faces and per-corner vt."""
    V, T, F, FT = [], [], [], []
    for line in path.read_text().splitlines():
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "v":
            V.append([float(x) for x in tok[1:4]])
        elif tok[0] == "vt":
            T.append([float(x) for x in tok[1:3]])
        elif tok[0] == "f":
            pairs = [t.split("/") for t in tok[1:]]
            F.append([int(p[0]) - 1 for p in pairs])
            FT.append([int(p[1]) - 1 for p in pairs])
    V, T, F, FT = map(np.array, (V, T, F, FT))
    uv = T[FT, 0] + 1j * T[FT, 1]
    return V, F, uv


def _run(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_bent_rectangle_through_the_files(tmp_path, capsys):
    V, F, corners = meshes.bent_rectangle(2.5, 1.0, n_vertices=20000, rng=np.random.default_rng(7))
    write_ply(tmp_path / "bent.ply", V, F)
    code, out, err = _run(["foliate", str(tmp_path / "bent.ply"), "--out", str(tmp_path / "o"),
                           "--corners", ",".join(map(str, corners)), "--json"], capsys)
    assert code == 0, err
    report = json.loads(out)
    assert report == json.loads((tmp_path / "o" / "report.json").read_text())
    for key in ("topology", "case", "corners", "modulus", "zeros", "residuals", "timings_s"):
        assert key in report
    assert report["topology"] == {"vertices": len(V), "faces": len(F), "components": 1,
                                  "boundaries": 1, "euler": 1, "genus": 0}
    assert report["case"] == "quad" and report["corners"] == corners.tolist()
    assert report["modulus"] == pytest.approx(2.5, rel=5e-3)
    assert report["timings_s"]["holomorphic"] > 0
    Vo, Fo, uv = _read_obj_uv(tmp_path / "o" / "conformal.obj")
    assert len(Fo) >= len(F)  # chords at the corners may be split
    assert report["conformal_obj"]["vt"] == len(Vo)  # a disk has no seam: one vt per vertex
    # the image is the 2.5 x 1 rectangle: shorter side 1
    assert uv.real.min() == pytest.approx(0, abs=1e-6) and uv.real.max() == pytest.approx(2.5, rel=5e-3)
    assert uv.imag.min() == pytest.approx(0, abs=1e-6) and uv.imag.max() == pytest.approx(1.0, abs=1e-6)
    q = quasi_conformal_ratio(Vo, Fo, uv)
    P = Vo[Fo]
    area = 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    assert np.sum(q * area) / area.sum() <= 1.02
    png = (tmp_path / "o" / "conformal.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_torus_and_human_summary(tmp_path, capsys):
    V, F = meshes.torus(3.0, 1.0, n_vertices=3000)
    write_ply(tmp_path / "t.ply", V, F)
    code, out, err = _run(["foliate", str(tmp_path / "t.ply"), "--out", str(tmp_path / "o")], capsys)
    assert code == 0, err
    assert "case torus" in out and "tau" in out
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    assert report["case"] == "torus"
    assert complex(*report["tau"]) == pytest.approx(meshes.torus_tau(3.0, 1.0), rel=1e-2)
    Vo, Fo, uv = _read_obj_uv(tmp_path / "o" / "conformal.obj")
    assert np.isfinite(uv).all()
    # the seams (two loops) duplicate only their own vertices
    assert len(Vo) < report["conformal_obj"]["vt"] < 1.2 * len(Vo)



def test_human_summary_of_the_strips(tmp_path, capsys):
    V, F = meshes.torus(3.0, 1.0, n_vertices=3000)
    write_ply(tmp_path / "t.ply", V, F)
    code, out, err = _run(["foliate", str(tmp_path / "t.ply"), "--out", str(tmp_path / "o"),
                           "--strips", "8", "--strips-v", "6", "--size", "100"], capsys)
    assert code == 0, err
    s = json.loads((tmp_path / "o" / "report.json").read_text())["strips"]
    lines = out.splitlines()
    head = next(line for line in lines if line.startswith("strips: "))
    # a torus of revolution: both families close into loops
    assert head.startswith("strips: 8 h + 6 v") and "h loops, v loops" in head
    assert f"{s['crossings']} crossings" in head and s["crossings"] == 48
    assert any(line.strip().startswith("width ") and f"mean {s['width_mm']['mean']:.3g} mm" in line
               for line in lines)
    assert any(f"coverage h {100 * s['coverage']['h']:.1f}%" in line for line in lines)
    assert any("off the surface" in line and "of the diagonal" in line for line in lines)
    assert "strips.json" in lines[-1] and "assembly.md" in lines[-1]

def test_genus_two_reports_its_zeros(tmp_path, capsys):
    V, F = meshes.double_plate()
    write_ply(tmp_path / "g2.ply", V, F)
    code, out, err = _run(["foliate", str(tmp_path / "g2.ply"), "--out", str(tmp_path / "o"), "--json"], capsys)
    assert code == 0, err
    report = json.loads(out)
    assert report["case"] == "higher_genus" and report["zeros"] == 2
    assert sum(report["zero_multiplicities"]) == 2 and len(report["zero_vertices"]) >= 1
    # The default on genus 2 is the form with the most even widths, reported against the most
    # uniform one; `--form uniform` keeps that one. Both have 2g - 2 = 2 zeros.
    choice = report["form_choice"]
    assert choice["log_spread"]["after"] <= choice["log_spread"]["before"]
    code, out, err = _run(["foliate", str(tmp_path / "g2.ply"), "--out", str(tmp_path / "u"), "--form", "uniform",
                           "--json"], capsys)
    assert code == 0, err
    uniform = json.loads(out)
    assert "form_choice" not in uniform and uniform["zeros"] == 2
    # each is the best by its own measure: the uniform one has the most uniform |omega|^2
    assert uniform["uniformity"] <= report["uniformity"] + 1e-9


def test_keep_largest_and_several_components(tmp_path, capsys):
    V1, F1 = meshes.flat_annulus(n_vertices=800)
    V2, F2 = meshes.icosphere(1)
    V = np.concatenate([V1, V2 * 0.1 + 10])
    F = np.concatenate([F1, F2 + len(V1)])
    write_ply(tmp_path / "two.ply", V, F)
    code, out, err = _run(["foliate", str(tmp_path / "two.ply"), "--out", str(tmp_path / "o")], capsys)
    assert code == 3 and "2 separate components" in err and "--keep-largest" in err
    assert "Traceback" not in err
    assert not (tmp_path / "o" / "report.json").exists()
    code, out, err = _run(["foliate", str(tmp_path / "two.ply"), "--out", str(tmp_path / "o"),
                           "--keep-largest", "--json"], capsys)
    assert code == 0, err
    report = json.loads(out)
    assert report["case"] == "annulus" and report["dropped"]["components"] == 1


@pytest.mark.parametrize("content, args, code, words", [
    (None, [], 3, "file not found"),
    (b"ply\nformat ascii 1.0\nelement vertex 3\n", [], 3, "not a PLY"),
    ("nonmanifold", [], 3, "non-manifold edges"),
    ("rect", ["--corners", "0,1,2,12"], 3, "not on the boundary"),
    ("rect", ["--corners", "1,2"], 2, "4 comma-separated"),
    ("rect", ["--strips", "-3"], 2, "must be positive"),
    ("rect", ["--strips", "4", "--even-widths", "-1"], 2, "--even-widths: must be a ratio of at least 1"),
    ("rect", ["--strips", "4", "--even-widths", "0.5"], 2, "--even-widths: must be a ratio of at least 1"),
    ("rect", ["--strips", "4", "--even-widths", "abc"], 2, "--even-widths: not a number: 'abc'"),
    ("rect", ["--strips", "4", "--quasi-conformal", "-5"], 2, "--quasi-conformal: must be degrees from 0"),
    ("rect", ["--strips", "4", "--quasi-conformal", "60"], 2, "--quasi-conformal: must be degrees from 0"),
])
def test_errors(tmp_path, capsys, content, args, code, words):
    path = tmp_path / "m.ply"
    if content == "nonmanifold":
        V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1.]])
        write_ply(path, V, np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]]))
    elif content == "rect":
        V, F, _ = meshes.flat_rectangle(n_vertices=200)
        write_ply(path, V, F)
    elif content is not None:
        path.write_bytes(content)
    if code == 2:
        with pytest.raises(SystemExit) as exc:
            main(["foliate", str(path), "--out", str(tmp_path / "o")] + args)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err
        return
    got, out, err = _run(["foliate", str(path), "--out", str(tmp_path / "o")] + args, capsys)
    assert got == code and words in err and "Traceback" not in err
    assert str(path) in err


def test_strip_options_call_the_strips_stage(tmp_path, capsys, monkeypatch):
    calls = {}

    def write_strips(cmap, out_dir, *, strips=None, strips_v=None, width=None, size=None, progress=None,
                     min_width=None, quasi_conformal=None, even_widths=None):
        calls.update(case=cmap.case, out_dir=out_dir, strips=strips, strips_v=strips_v, width=width, size=size,
                     min_width=min_width, even_widths=even_widths)
        if quasi_conformal is not None:
            calls["quasi_conformal"] = quasi_conformal
        return {"count": 7}

    fake = types.ModuleType("rig.strips_stage")
    fake.write_strips = write_strips
    fake.strip_options = lambda strips, strips_v, width, size, min_width, even_widths: {}
    monkeypatch.setitem(sys.modules, "rig.strips_stage", fake)
    V, F, _ = meshes.flat_rectangle(n_vertices=300)
    write_ply(tmp_path / "r.ply", V, F)
    code, out, err = _run(["foliate", str(tmp_path / "r.ply"), "--out", str(tmp_path / "o"), "--strips", "5",
                           "--strips-v", "4", "--width", "12.5", "--size", "200", "--json"], capsys)
    assert code == 0, err
    # The minimum width defaults to paper's 3 mm, the even widths to the spread target 3.
    assert calls == {"case": "quad", "out_dir": tmp_path / "o", "strips": 5, "strips_v": 4,
                     "width": 12.5, "size": 200.0, "min_width": 3.0, "even_widths": 3.0}
    assert json.loads(out)["strips"] == {"count": 7}
    code, out, err = _run(["foliate", str(tmp_path / "r.ply"), "--out", str(tmp_path / "o1"), "--strips", "5",
                           "--min-width", "0", "--json"], capsys)
    assert code == 0 and calls["min_width"] == 0.0
    for given, handed in (("2.5", 2.5), ("0", 0.0)):   # 0: off (rig.strips_stage makes it None)
        code, out, err = _run(["foliate", str(tmp_path / "r.ply"), "--out", str(tmp_path / f"e{given}"),
                               "--strips", "5", "--even-widths", given, "--json"], capsys)
        assert code == 0 and calls["even_widths"] == handed
    # The quasi-conformal map: not given, build_strips chooses (15 degrees for paper); 0 is conformal.
    for given, handed in (("15", 15.0), ("0", 0.0)):
        code, out, err = _run(["foliate", str(tmp_path / "r.ply"), "--out", str(tmp_path / f"q{given}"),
                               "--strips", "5", "--quasi-conformal", given, "--json"], capsys)
        assert code == 0 and calls["quasi_conformal"] == handed
    calls.clear()
    code, out, err = _run(["foliate", str(tmp_path / "r.ply"), "--out", str(tmp_path / "o2"), "--json"], capsys)
    assert code == 0 and calls == {} and "strips" not in json.loads(out)


def _strips_summary(min_width):
    """The strips part of a report, as little of it as the console's summary reads."""
    return {"h": 24, "v": 24, "length_mm": 5200.0, "crossings": 576,
            "width_mm": {"min": 3.0, "mean": 8.3, "max": 19.0},
            "distance_to_mesh_mm": {"mean": 0.4, "max": 2.1, "max_rel_diagonal": 0.008},
            "coverage": {"h": 0.99, "v": 0.98}, "min_width": min_width}


def test_the_summary_says_how_even_the_widths_came_out():
    from rig.commands.foliate import _strips_lines

    mw = {"min_width_mm": 3.0, "narrow_rungs": {"h": 0, "v": 0}, "rungs": {"h": 900, "v": 880},
          "h": {"junctions": 6, "spread": 3.17, "refined": "placed"},
          "v": {"junctions": 2, "spread": 2.92, "refined": False}}
    lines = _strips_lines(_strips_summary(mw))
    spread = [line for line in lines if "spread" in line]
    assert spread == ["  width spread p95/p5: h 3.2 (lines placed for twice the strips), v 2.9"]
    mw["h"]["refined"], mw["even_widths"] = "halfway", 3.0   # a report that names its target
    assert "h 3.2 (a line halfway between each two), v 2.9 (target 3)" in "\n".join(_strips_lines(_strips_summary(mw)))
    # traced leaves (genus 2 and more) do not regroup: no spread in the report, no line
    traced = {"min_width_mm": 3.0, "narrow_rungs": {"h": 4, "v": 0}, "rungs": {"h": 500, "v": 500},
              "h": {"junctions": 0}, "v": {"junctions": 0}}
    assert not any("spread" in line for line in _strips_lines(_strips_summary(traced)))


def test_indices_refer_to_the_input_file(tmp_path, capsys):
    # Unused vertices in front shift every index; the report speaks the file's numbering.
    V, F, corners = meshes.flat_rectangle(2.0, 1.0, n_vertices=600)
    pad = np.full((5, 3), 7.0)
    Vp = np.concatenate([pad, V])
    write_ply(tmp_path / "r.ply", Vp, F + 5)
    code, out, err = _run(["foliate", str(tmp_path / "r.ply"), "--out", str(tmp_path / "o"),
                           "--corners", ",".join(str(c + 5) for c in corners), "--json"], capsys)
    assert code == 0, err
    report = json.loads(out)
    assert report["corners"] == (corners + 5).tolist()
    assert report["modulus"] == pytest.approx(2.0, rel=1e-3)
    Vg, Fg = meshes.double_plate()
    write_ply(tmp_path / "g.ply", np.concatenate([pad, Vg]), Fg + 5)
    code, out, err = _run(["foliate", str(tmp_path / "g.ply"), "--out", str(tmp_path / "g"), "--json"], capsys)
    assert code == 0, err
    report = json.loads(out)
    zv = np.array(report["zero_vertices"])
    assert (zv >= 5).all()
    np.testing.assert_allclose(np.concatenate([pad, Vg])[zv], report["zero_points"])


def test_sphere_with_and_without_punctures(tmp_path, capsys):
    V, F = meshes.icosphere(3)
    write_ply(tmp_path / "s.ply", V, F)
    code, out, err = _run(["foliate", str(tmp_path / "s.ply"), "--out", str(tmp_path / "a"), "--json"], capsys)
    assert code == 0, err
    report = json.loads(out)
    assert report["case"] == "sphere" and report["punctures_auto"]
    p, q = report["punctures"]
    assert V[p] @ V[q] < -0.9 and report["modulus"] > 0
    code, out, err = _run(["foliate", str(tmp_path / "s.ply"), "--out", str(tmp_path / "b"),
                           "--punctures", "0,3", "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["punctures"] == [0, 3]


def test_bad_strip_options_are_refused_before_any_work(tmp_path):
    import pytest

    from geometry.errors import InputError
    from rig.foliating import foliate

    out = tmp_path / "out"
    # the mesh does not even exist: the strip option is checked first, so that is the error
    with pytest.raises(InputError, match="--width must be a positive number"):
        foliate(tmp_path / "missing.ply", out, width=-3.0)
    assert not out.exists()


def test_a_sphere_with_holes_is_closed_for_its_strips_unless_kept(tmp_path, capsys):
    """Three holes alike in a sphere (a bust a scanner missed in three places): closed, it maps as
    a sphere and its strips regroup; kept, it is a bordered surface of traced leaves."""
    V, F = meshes.icosphere(4, jitter=0.1, rng=np.random.default_rng(2))
    for c in ([1.0, 0, 0], [-0.5, 0.8, 0.2], [0, -0.6, -0.8]):
        V, F = meshes.cut_hole(V, F, np.array(c) / np.linalg.norm(c), 0.25)
    write_ply(tmp_path / "holes.ply", V, F)
    args = ["foliate", str(tmp_path / "holes.ply"), "--strips", "16", "--strips-v", "16", "--size", "150", "--json"]
    code, out, err = _run(args + ["--out", str(tmp_path / "a")], capsys)
    assert code == 0, err
    report = json.loads(out)
    assert report["case"] == "sphere" and report["topology"]["boundaries"] == 0
    filled = report["holes_filled"]
    assert filled["filled"] == 3 and filled["boundaries_before"] == 3 and "--keep-holes" in filled["note"]
    strips = report["strips"]
    assert all(0.97 <= strips["coverage"][f] <= 1.03 for f in "hv")
    assert all(strips["rung_widths_mm"][f]["spread"] <= 3.0 for f in "hv")
    code, out, err = _run(args + ["--out", str(tmp_path / "b"), "--keep-holes"], capsys)
    assert code == 0, err
    report = json.loads(out)
    assert report["case"] == "bordered" and "holes_filled" not in report
    # The summary says what was done.
    code, out, err = _run(args[:-1] + ["--out", str(tmp_path / "c")], capsys)
    assert code == 0 and "the surface's 3 holes were closed" in out


def test_a_non_manifold_vertex_is_refused_with_its_place(tmp_path, capsys):
    """Two spheres touching at one vertex: a clear error (the file, what, where, what to do), exit 3,
    no traceback and no output; never the map's RuntimeError."""
    V1, F1 = meshes.icosphere(2, jitter=0.0)
    V2 = 2 * V1[0] - V1  # point reflection through V1[0]: its vertex 0 lands on V1[0]
    F2 = F1[:, ::-1] + len(V1)
    F2 = np.where(F2 == len(V1), 0, F2)  # share that vertex
    V = np.concatenate([V1, V2])
    F = np.concatenate([F1, F2])
    write_ply(tmp_path / "touching.ply", V, F)
    code, out, err = _run(["foliate", str(tmp_path / "touching.ply"), "--out", str(tmp_path / "o")], capsys)
    assert code == 3, err
    assert "non-manifold vert" in err and "touching.ply" in err and "pymeshlab" in err
    assert str(np.round(V1[0], 3).tolist()) in err  # where
    assert "Traceback" not in err and not (tmp_path / "o" / "report.json").exists()


def test_duplicate_vertices_are_refused(tmp_path, capsys):
    """A sphere torn at one vertex (half its fan on a copy at the same place): a slit the map would
    take for a hole. Refused with the two vertices and how to weld them."""
    V, F = meshes.icosphere(2, jitter=0.0)
    fan = np.flatnonzero((F == 0).any(1))
    half = fan[: len(fan) // 2]
    F = F.copy()
    F[half] = np.where(F[half] == 0, len(V), F[half])
    V = np.concatenate([V, V[:1]])
    write_ply(tmp_path / "torn.ply", V, F)
    code, out, err = _run(["foliate", str(tmp_path / "torn.ply"), "--out", str(tmp_path / "o"), "--strips", "8"],
                          capsys)
    assert code == 3, err
    assert "duplicate vertices" in err and "torn.ply" in err and "weld" in err
    assert "Traceback" not in err and not (tmp_path / "o" / "report.json").exists()
