"""The web console's guard (rig.web.auth): a token beyond loopback, same-origin POSTs, the token
file readable by its owner only; errors as HTTP status codes; the API's status document is
`rig status --json`'s."""
from __future__ import annotations

import json
import stat

import pytest
from starlette.testclient import TestClient

from rig.config import load_config
from rig.jobstore import JobStore
from rig.web.app import create_app
from rig.web.auth import load_or_create_token
from rig.web.console import Console


@pytest.fixture
def store(tmp_path):
    return JobStore(tmp_path / "jobs")


def _client(store, *, token=None, local=True, host="127.0.0.1:8000"):
    console = Console(load_config(None, sim=True), store, sim=True)
    # not entered as a context manager: no lifespan, so no emulators and no interlock watcher
    return TestClient(create_app(console, token=token, local=local), base_url=f"http://{host}")


def test_without_the_token_a_non_local_console_answers_401(store):
    client = _client(store, token="s3cret", local=False, host="192.168.1.20:8000")
    assert client.get("/api/jobs").status_code == 401
    assert client.get("/api/jobs", headers={"Authorization": "Bearer wrong"}).status_code == 401
    assert client.post("/api/jobs", json={"object": "sample:ring"}).status_code == 401
    assert client.get("/", follow_redirects=False).status_code == 303  # to the login page
    assert client.get("/login").status_code == 200  # the one page without the token
    assert client.get("/api/jobs", headers={"Authorization": "Bearer s3cret"}).json() == {"jobs": []}
    refused = client.post("/login", data={"token": "nope", "next": "/"}, follow_redirects=False)
    assert refused.status_code == 401
    logged = client.post("/login", data={"token": "s3cret", "next": "/"}, follow_redirects=False)
    assert logged.status_code == 303 and "leafweave_token" in logged.headers["set-cookie"]
    assert client.get("/api/jobs").status_code == 200  # the cookie now carries it


def test_a_cross_origin_post_is_refused(store):
    client = _client(store)
    for headers in ({"Origin": "http://evil.example"}, {"Origin": "null"}, {"Sec-Fetch-Site": "cross-site"}):
        r = client.post("/api/jobs", json={"object": "sample:ring"}, headers=headers)
        assert r.status_code == 403, headers
        r = client.post("/api/jobs/x/abort", headers=headers)
        assert r.status_code == 403, headers
    assert not store.jobs()


def test_a_local_console_answers_only_to_a_loopback_host_name(store):
    # a page elsewhere reaching 127.0.0.1 through a name it controls (DNS rebinding) is refused
    assert _client(store, host="attacker.example:8000").get("/api/jobs").status_code == 403
    assert _client(store, host="localhost:8000").get("/api/jobs").status_code == 200


def test_the_token_file_is_created_once_with_mode_0600(tmp_path):
    token, created = load_or_create_token(tmp_path / "station")
    path = tmp_path / "station" / "web-token"
    assert created and len(token) >= 32
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert load_or_create_token(tmp_path / "station") == (token, False)


def test_rig_serve_on_another_address_makes_the_token_in_the_configuration_folder(tmp_path, capsys):
    from rig.cli import build_parser
    from rig.commands.serve import serve_settings
    from rig.config import DEFAULT_PATH

    config = tmp_path / "station.toml"
    config.write_text(DEFAULT_PATH.read_text())
    args = build_parser().parse_args(["serve", "--host", "0.0.0.0", "--config", str(config), "--jobs",
                                      str(tmp_path / "jobs"), "--sim"])
    _, token, local = serve_settings(args)
    assert not local and (tmp_path / "web-token").read_text().strip() == token
    assert stat.S_IMODE((tmp_path / "web-token").stat().st_mode) == 0o600
    assert token in capsys.readouterr().err  # shown on the first start
    _, again, _ = serve_settings(args)
    assert again == token and token not in capsys.readouterr().err  # and only then


def test_errors_become_http_status_codes(store):
    client = _client(store)
    assert client.get("/api/jobs/nosuch").status_code == 404
    assert client.post("/api/jobs/nosuch/pause").status_code == 404
    r = client.post("/api/jobs", json={"object": "/no/such/mesh.ply"})
    assert r.status_code == 400 and "not found" in r.json()["error"]
    assert client.post("/api/jobs", content=b"{not json").status_code == 400
    assert client.post("/api/jobs", json={"object": "sample:ring", "params": {"port": "x"}}).status_code == 400


def test_the_api_and_rig_status_give_the_same_document(store, tmp_path, capsys):
    from rig.cli import main
    from rig.commands.demo import sample_mesh
    from rig.station import job_params

    mesh = sample_mesh("ring", tmp_path)
    job = store.create("same", params=job_params(load_config(None, sim=True), object_path=mesh, sim=True))
    job.move("calibrating", "calibrate: run")
    client = _client(store)
    assert main(["status", "same", "--json", "--jobs", str(store.root)]) == 0
    from_cli = json.loads(capsys.readouterr().out)
    from_web = client.get("/api/jobs/same").json()
    assert from_web == from_cli and from_web["schema"] == "leafweave.job-status/1"
    assert client.post("/api/jobs/same/pause").status_code == 409  # calibrating: nothing to pause


def test_pictures_being_written_are_not_listed(store, tmp_path):
    from rig.web.live import pictures

    job = store.create("pics", params={})
    (job.dir / "pictures").mkdir()
    (job.dir / "pictures" / "mesh.png").write_bytes(b"png")
    (job.dir / "pictures" / ".mesh.png.tmp-x1").write_bytes(b"half")
    (job.dir / "views" / "00").mkdir(parents=True)
    (job.dir / "views" / "00" / "quality.png").write_bytes(b"png")
    assert pictures(job) == [{"stage": "scan", "path": "views/00/quality.png"},
                             {"stage": "mesh", "path": "pictures/mesh.png"}]
    client = _client(store)
    assert client.get("/api/jobs/pics/files/pictures/mesh.png").content == b"png"
    assert client.get("/api/jobs/pics/files/pictures/.mesh.png.tmp-x1").status_code == 404
    assert client.get("/api/jobs/pics/files/../jobs.sqlite").status_code == 404
