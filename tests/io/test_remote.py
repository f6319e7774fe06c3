"""Strips given as URLs: read through GDAL's /vsicurl/ from a local HTTP server that answers
Range requests, with the records of the same file read from disk."""

import http.server
import json
import re
import shutil
import threading
from pathlib import Path
from urllib.parse import unquote, urlsplit

import numpy as np
import pytest
from click.testing import CliRunner

from melange_cli.cli import cli
from melange_cli.io.remote import file_checksum, gdal_path
from melange_cli.urls import is_url
from tests.cli.test_cli import profile_args, register_args, strip_path
from tests.conftest import ROOT, SAMPLE
from tests.pipeline.test_run import assert_same_profile

pytestmark = pytest.mark.skipif(not (SAMPLE / "truth.json").exists(), reason="no sample scene")

# keys that name a file (local path or URL) and so differ by design between the two reads
PATHS = {"provenance", "source", "strip", "registration", "corrected_dem", "bitmask", "records",
         "geoid_source", "tide_source"}


class RangeHandler(http.server.BaseHTTPRequestHandler):
    """Serves the files below ``server.root``; ``bytes=A-B`` / ``bytes=A-`` ranges get a 206
    (one range per request, as GDAL asks), anything else the whole file."""

    def do_HEAD(self):
        self._serve(body=False)

    def do_GET(self):
        self._serve(body=True)

    def _serve(self, body: bool) -> None:
        srv = self.server
        p = srv.root / unquote(urlsplit(self.path).path).lstrip("/")
        rng = self.headers.get("Range")
        srv.requests.append((self.command, Path(p).name, rng))
        if not p.is_file():
            self.send_error(404)
            return
        data = p.read_bytes()
        m = re.fullmatch(r"bytes=(\d+)-(\d*)", rng or "") if srv.honour_range else None
        if m and int(m[1]) >= len(data):
            self.send_error(416)
            return
        if m:
            start = int(m[1])
            end = min(int(m[2]) if m[2] else len(data) - 1, len(data) - 1)
            payload = data[start:end + 1]
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {start}-{end}/{len(data)}")
        else:
            payload = data
            self.send_response(200)
        if srv.honour_range:
            self.send_header("Accept-Ranges", "bytes")
        self.send_header("Content-Type", "application/octet-stream")
        self.send_header("Content-Length", str(len(payload)))
        self.end_headers()
        if body:
            self.wfile.write(payload)

    def log_message(self, *args):  # quiet
        pass


class Server:
    def __init__(self, root: Path, honour_range: bool = True):
        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), RangeHandler)
        self.httpd.daemon_threads = True
        self.httpd.root, self.httpd.requests = Path(root), []
        self.httpd.honour_range = honour_range
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"

    @property
    def requests(self) -> list:
        return self.httpd.requests

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join()


@pytest.fixture
def served(tmp_path, monkeypatch):
    """A folder with a copy of the sample strip (no meta.txt, so both reads take the time from
    the raster's tag) and a server for it."""
    for var in ("NO_PROXY", "no_proxy"):
        monkeypatch.setenv(var, "127.0.0.1,localhost")
    root = tmp_path / "bucket" / "strips"
    root.mkdir(parents=True)
    shutil.copy(strip_path(), root / strip_path().name)
    server = Server(tmp_path / "bucket")
    yield root, server
    server.close()


def invoke(*args):
    res = CliRunner().invoke(cli, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


def same_numbers(a: dict, b: dict, name: str) -> None:
    assert set(a) == set(b), (name, set(a) ^ set(b))
    for k in set(a) - PATHS:
        assert a[k] == b[k], (name, k, a[k], b[k])


def test_url_forms():
    assert is_url("https://h/a_dem.tif") and is_url("/vsicurl/http://h/a.tif") and is_url("s3://b/k")
    assert not is_url("strips/a_dem.tif") and not is_url(Path("/data/a.tif")) and not is_url(None)
    assert gdal_path("https://h/a.tif") == "/vsicurl/https://h/a.tif"
    assert gdal_path("s3://pgc-opendata-dems/a/x_dem.tif") == "/vsis3/pgc-opendata-dems/a/x_dem.tif"
    assert gdal_path("/vsicurl/https://h/a.tif") == "/vsicurl/https://h/a.tif"
    assert gdal_path("/data/a.tif") == "/data/a.tif"


def test_checksum_of_a_url_is_that_of_the_file_from_two_range_requests(served):
    root, server = served
    local = root / strip_path().name
    url = f"{server.url}/strips/{local.name}"
    assert file_checksum(url) == file_checksum(local)
    gets = [r for r in server.requests if r[0] == "GET"]
    assert len(gets) == 2 and all(r[2] for r in gets)  # first and last MiB, never the whole file
    assert file_checksum(f"/vsicurl/{url}") == file_checksum(local)


def test_no_checksum_when_the_server_ignores_range_or_for_object_stores(tmp_path, monkeypatch):
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    shutil.copy(strip_path(), tmp_path / "a_dem.tif")
    server = Server(tmp_path, honour_range=False)
    try:
        assert file_checksum(f"{server.url}/a_dem.tif") is None
    finally:
        server.close()
    assert file_checksum("/vsis3/some-bucket/a_dem.tif") is None


def test_register_and_profile_of_a_url_equal_those_of_the_file(served, tmp_path):
    root, server = served
    local = root / strip_path().name
    url = f"{server.url}/strips/{local.name}"
    records = {}
    for name, source in (("local", local), ("url", url)):
        d = tmp_path / name
        d.mkdir()
        invoke(*register_args(d / "reg.json", source))
        invoke(*profile_args(d / "profile.nc", d / "reg.json", source))
        records[name] = json.loads((d / "reg.json").read_text())
    same_numbers(records["local"], records["url"], "registration")
    assert records["url"]["strip"] == url and records["url"]["strip_checksum"].startswith("blake2b:")
    assert_same_profile(tmp_path / "local" / "profile.nc", tmp_path / "url" / "profile.nc")
    # the strip was read in windows: every GET of it asked for a byte range
    gets = [r for r in server.requests if r[0] == "GET" and r[1] == local.name]
    assert gets and all(r[2] for r in gets)


def test_run_on_a_url_applies_the_remote_bitmask(served, tmp_path):
    """A `*_bitmask.tif` beside the URL is found and applied as beside a local strip."""
    import rasterio

    root, server = served
    local = root / strip_path().name
    with rasterio.open(local) as src:
        profile = src.profile
    mask = np.zeros((profile["height"], profile["width"]), np.uint8)
    mask[:, : profile["width"] // 3] = 1  # the western third is bad
    profile.update(dtype="uint8", nodata=None)
    with rasterio.open(str(local).replace("_dem.tif", "_bitmask.tif"), "w", **profile) as dst:
        dst.write(mask, 1)
    cfg = ROOT / "config" / "termini" / "sample_helheim.toml"
    url = f"{server.url}/strips/{local.name}"
    invoke("run", local, "--terminus-config", cfg, "-o", tmp_path / "local")
    invoke("run", url, "--terminus-config", cfg, "-o", tmp_path / "url")
    for name in ("registration.json", "thickness.json", "force.json"):
        same_numbers(json.loads((tmp_path / "local" / name).read_text()),
                     json.loads((tmp_path / "url" / name).read_text()), name)
    assert_same_profile(tmp_path / "local" / "profile.nc", tmp_path / "url" / "profile.nc")
    reg = json.loads((tmp_path / "url" / "registration.json").read_text())
    assert reg["bitmask"] == url.replace("_dem.tif", "_bitmask.tif")
    unmasked = tmp_path / "unmasked"
    invoke("run", strip_path(), "--terminus-config", cfg, "-o", unmasked)
    assert (json.loads((unmasked / "registration.json").read_text())["n_samples"]
            != reg["n_samples"])  # the mask took rock samples away: it was applied


def test_catalog_of_a_strip_list_of_urls(served, tmp_path):
    root, server = served
    local = root / strip_path().name
    url = f"{server.url}/strips/{local.name}"
    listing = tmp_path / "strips.csv"
    listing.write_text(f"dem_id,acqdate,overlap,fileurl\n{local.stem},2019-06-15T14:10:11Z,1.0,{url}\n")
    cfg = ROOT / "config" / "termini" / "sample_helheim.toml"
    res = invoke("catalog", listing, "--terminus", cfg, "-o", tmp_path / "remote.csv", "--json")
    rows = json.loads(res.stdout)["rows"]
    invoke("catalog", local, "--terminus", cfg, "-o", tmp_path / "local.csv")
    import pandas as pd

    remote, here = pd.read_csv(tmp_path / "remote.csv"), pd.read_csv(tmp_path / "local.csv")
    assert len(rows) == 1 and rows[0]["status"] == "ok" and rows[0]["strip"] == url
    for col in ("strip_id", "acquisition_time", "offset_m", "z0_m", "h0_m", "fw_n_per_m", "n_points"):
        assert remote[col][0] == here[col][0], col


def test_a_missing_url_is_one_line(served, tmp_path):
    _, server = served
    res = CliRunner().invoke(cli, [*map(str, register_args(tmp_path / "r.json",
                                                           f"{server.url}/strips/missing_dem.tif"))])
    assert res.exit_code == 1
    line = res.output.strip()
    assert line.count("\n") == 0 and "missing_dem.tif" in line and "cannot read" in line
    assert not (tmp_path / "r.json").exists()


def test_url_env_sets_gdal_options_and_unsigned_s3_only_without_credentials(tmp_path, monkeypatch):
    from melange_cli.io.remote import AWS_CONFIGURED, url_env

    monkeypatch.setenv("HOME", str(tmp_path))
    for var in (*AWS_CONFIGURED, "GDAL_HTTP_MAX_RETRY"):
        monkeypatch.delenv(var, raising=False)
    env = url_env("s3://pgc-opendata-dems/arcticdem/x_dem.tif")
    assert env.options["AWS_NO_SIGN_REQUEST"] == "YES"
    assert env.options["GDAL_DISABLE_READDIR_ON_OPEN"] == "EMPTY_DIR"
    assert "AWS_NO_SIGN_REQUEST" not in url_env("https://h/x_dem.tif").options
    monkeypatch.setenv("AWS_PROFILE", "mine")
    monkeypatch.setenv("GDAL_HTTP_MAX_RETRY", "9")  # the user's setting wins
    env = url_env("s3://bucket/x_dem.tif")
    assert "AWS_NO_SIGN_REQUEST" not in env.options and "GDAL_HTTP_MAX_RETRY" not in env.options
