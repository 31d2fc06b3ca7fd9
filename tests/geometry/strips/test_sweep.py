"""The fast subset of the sweep of issue 23 (the whole grid is ``bench/sweep.py``): a few shapes and
strip parameters through the foliate stage's strips and the layout stage, each judged on the files
written by ``tests/geometry/strip_file_checks.py`` (shapely's validity, its own rung widths, the
crossings on both partners, the sheets on disk), never by the build's report.

Each combination must end in valid sheets, or be refused with an InputError before any file is
written.
"""
from __future__ import annotations

import pytest

from geometry.conformal import conformal_map
from geometry.errors import InputError
from tests.geometry.strip_file_checks import check_sheets, check_strips_file, read_doc

def _station_defaults(params) -> dict:
    """A stage's declared parameters at their defaults (what a job that sets none of them gets)."""
    return {p.name: p.default for p in params}


def _station_layout() -> dict:
    """The layout stage's sheet, margin, spacing and material at the station's defaults."""
    from rig.stages.layout import PARAMS

    d = _station_defaults(PARAMS)
    return {"sheet": d["sheet"], "margin": d["margin"], "spacing": d["spacing"], "material": d["material"]}


def _sheets(cmap, out, count, size, min_width):
    """Strips as the foliate stage writes them, then the layout stage on the file, as the station
    runs them (same sheet, margin, spacing, material); the independent figures of both."""
    from fabricate.layout import layout_job
    from rig.strips_stage import write_strips

    write_strips(cmap, out / "foliate", strips=count, strips_v=count, size=size, min_width=min_width)
    strips = check_strips_file(out / "foliate" / "strips.json", min_width)
    assert not strips["problems"], strips["problems"][:8]
    layout_job(out / "foliate" / "strips.json", out / "sheets", **_station_layout())
    ids = [s["id"] for s in read_doc(out / "foliate" / "strips.json")["strips"]]
    sheets = check_sheets(out / "sheets", strip_ids=ids)
    assert not sheets["problems"], sheets["problems"]
    assert sheets["sheets"] >= 1
    return strips, sheets


@pytest.fixture(scope="module")
def ring_map():
    from sim.samples import sample_object

    return conformal_map(*sample_object("ring"))


@pytest.fixture(scope="module")
def torus_map():
    from tests.geometry.meshes import torus

    return conformal_map(*torus(3.0, 1.0, n_vertices=3000))


def test_the_ring_sample_at_the_station_defaults(ring_map, tmp_path):
    """The web console's first Start, on the sample's own mesh: 12 + 12 strips, 150 mm, 3 mm."""
    from rig.stages.foliate import STAGE

    p = _station_defaults(STAGE.params)
    strips, _ = _sheets(ring_map, tmp_path, p["strips"], p["size_mm"], p["min_width_mm"])
    assert strips["narrowest_mm"] >= p["min_width_mm"]
    assert max(v["spread"] for v in strips["spread"].values()) <= 3.0


@pytest.mark.parametrize("count", [8, 24])
def test_a_torus(torus_map, tmp_path, count):
    strips, _ = _sheets(torus_map, tmp_path, count, 200.0, 3.0)
    assert strips["narrowest_mm"] >= 3.0


def test_a_rectangle(tmp_path):
    """A flat rectangle 150 x 75 mm in 12 + 12 strips: straight strips of even width (no minimum
    needed), 150 / 12 and 75 / 12 mm wide as measured on the file."""
    from tests.geometry.meshes import flat_rectangle

    V, F, corners = flat_rectangle(2.0, 1.0, n_vertices=600)
    strips, _ = _sheets(conformal_map(V, F, corners=corners), tmp_path, 12, 150.0, 0.0)
    assert strips["spread"]["h"]["spread"] == pytest.approx(1.0, abs=0.02)
    assert strips["spread"]["v"]["spread"] == pytest.approx(1.0, abs=0.02)
    widths = sorted([strips["spread"]["h"]["p5"], strips["spread"]["v"]["p5"]])
    assert widths == pytest.approx([75.0 / 12, 150.0 / 12], rel=0.02)


@pytest.fixture(scope="module")
def scanned_ring(tmp_path_factory):
    """The ring sample as a job scans and meshes it (the simulated rig, 8 views, the station's 8000
    vertices; a camera at half size for speed): an open scan whose unseen underside foliate closes."""
    from rig.cli import main

    job = tmp_path_factory.mktemp("scanned_ring") / "job"
    assert main(["scan", "--sim", "--object", "sample:ring", "--camera-scale", "0.5", "--out", str(job)]) == 0
    assert main(["mesh", str(job), "--target-vertices", "8000"]) == 0
    return job / "mesh.ply"


@pytest.mark.slow
def test_the_scanned_ring_at_the_station_defaults(scanned_ring, tmp_path, capsys):
    """What the web console's first Start does: foliate as the station's stage calls it, at its
    defaults (12 + 12, 150 mm, 3 mm), then layout. Before the strips' contract a strip pinched to
    nothing beyond its tips (at full camera size: three outlines crossed themselves, and layout
    refused the file)."""
    from fabricate.layout import layout_job
    from rig.foliating import foliate
    from rig.stages.foliate import STAGE

    p = _station_defaults(STAGE.params)
    foliate(scanned_ring, tmp_path / "foliate", strips=p["strips"], strips_v=p["strips_v"], size=p["size_mm"],
            min_width=p["min_width_mm"], keep_largest=True)
    strips = check_strips_file(tmp_path / "foliate" / "strips.json", p["min_width_mm"])
    assert not strips["problems"], strips["problems"][:8]
    layout_job(tmp_path / "foliate" / "strips.json", tmp_path / "sheets", **_station_layout())
    assert not check_sheets(tmp_path / "sheets")["problems"]


def test_a_bad_count_is_refused_before_any_file(tmp_path):
    from rig.foliating import foliate
    from tests.geometry.meshes import torus
    from geometry.mesh_io import write_ply

    write_ply(tmp_path / "torus.ply", *torus(3.0, 1.0, n_vertices=500))
    with pytest.raises(InputError, match="--strips must be a whole number") as err:
        foliate(tmp_path / "torus.ply", tmp_path / "out", strips=0, strips_v=0, size=150.0, min_width=3.0)
    assert err.value.hint and "--strips" in err.value.hint
    assert not (tmp_path / "out").exists()


def test_the_dome_sample_at_the_station_defaults(tmp_path):
    """The dome sample's own mesh through the foliate stage and layout at 12 + 12, 150 mm, 3 mm. Its
    map raised "the cut graph does not leave a connected disk" at every strip count: punctured at
    two rim vertices, the surface of revolution tied two paths into each hole."""
    from fabricate.layout import layout_job
    from geometry.mesh_io import write_ply
    from rig.foliating import foliate
    from rig.stages.foliate import STAGE
    from sim.samples import sample_object

    write_ply(tmp_path / "dome.ply", *sample_object("dome"))
    p = _station_defaults(STAGE.params)
    foliate(tmp_path / "dome.ply", tmp_path / "foliate", strips=p["strips"], strips_v=p["strips_v"],
            size=p["size_mm"], min_width=p["min_width_mm"])
    strips = check_strips_file(tmp_path / "foliate" / "strips.json", p["min_width_mm"])
    assert not strips["problems"], strips["problems"][:8]
    assert strips["narrowest_mm"] >= p["min_width_mm"]
    layout_job(tmp_path / "foliate" / "strips.json", tmp_path / "sheets", **_station_layout())
    ids = [s["id"] for s in read_doc(tmp_path / "foliate" / "strips.json")["strips"]]
    sheets = check_sheets(tmp_path / "sheets", strip_ids=ids)
    assert not sheets["problems"], sheets["problems"]
    assert sheets["sheets"] >= 1
