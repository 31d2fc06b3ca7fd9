"""The shared data beside the repository (``../shared/data``: real meshes, real captures).

It is not part of the repository: every test that needs it goes through here, so that without it
they all skip, with the same message, instead of some failing.

    from tests.shared_data import needs_shared_meshes, shared_mesh

    @needs_shared_meshes
    def test_on_the_kitten():
        V, F, entry = shared_mesh("kitten")
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
MESHES = SHARED / "meshes"
ABSENT = "the shared data (../shared/data) is not present"

CAPTURES = SHARED / "captures"

needs_shared_meshes = pytest.mark.skipif(not (MESHES / "index.json").is_file(), reason=ABSENT)
#: SLMaster's plaque recording (a real camera and projector): its images and caliInfo.yml.
PLAQUE = CAPTURES / "slmaster_plaque"
needs_plaque = pytest.mark.skipif(not (PLAQUE / "caliInfo.yml").is_file(), reason=ABSENT)


def shared_path(*parts) -> Path:
    """A path inside ``../shared/data``; skips the calling test when it is not there."""
    path = SHARED.joinpath(*parts)
    if not path.exists():
        pytest.skip(ABSENT)
    return path


def mesh_index() -> dict:
    """``meshes/index.json`` (name -> file, topology, corners...), or ``{}`` without the shared data,
    for parametrizing at import time (mark those tests :data:`needs_shared_meshes`)."""
    index = MESHES / "index.json"
    return json.loads(index.read_text()) if index.is_file() else {}


def shared_mesh(name: str):
    """The shared mesh ``name`` of the index: ``(V, F, entry)``; skips without the shared data."""
    from geometry.mesh_io import read_mesh

    entry = json.loads(shared_path("meshes", "index.json").read_text())[name]
    V, F = read_mesh(shared_path("meshes", entry["file"]))
    return V, F, entry
