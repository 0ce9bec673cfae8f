import hashlib
import http.server
import socket
import threading

import pytest

from gaitpredict.cli import main
from gaitpredict.data import registry
from gaitpredict.errors import GaitError

PAYLOAD = b"gait data " * 1000


@pytest.fixture()
def server(tmp_path):
    root = tmp_path / "www"
    (root / "d").mkdir(parents=True)
    (root / "d" / "file.bin").write_bytes(PAYLOAD)

    class Handler(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *a, **kw):
            super().__init__(*a, directory=str(root), **kw)

        def log_message(self, *a):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}/"
    httpd.shutdown()


def test_download_right_hash(server, tmp_path):
    dest = tmp_path / "cache" / "file.bin"
    registry.download(server + "d/file.bin", dest, hashlib.sha256(PAYLOAD).hexdigest(), progress=False)
    assert dest.read_bytes() == PAYLOAD


def test_download_wrong_hash_keeps_nothing(server, tmp_path):
    dest = tmp_path / "cache" / "file.bin"
    with pytest.raises(GaitError, match="sha256 mismatch"):
        registry.download(server + "d/file.bin", dest, "0" * 64, progress=False)
    assert not dest.exists() and not list(dest.parent.iterdir())


def test_download_404(server, tmp_path):
    with pytest.raises(GaitError, match="404"):
        registry.download(server + "d/missing.bin", tmp_path / "x", "0" * 64, progress=False)


def test_connection_refused(tmp_path):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(GaitError, match="cannot download"):
        registry.download(f"http://127.0.0.1:{port}/f", tmp_path / "x", "0" * 64, progress=False)


def test_fetch_offline_says_how_to_import(tmp_path):
    with pytest.raises(GaitError, match="gaitpredict data import falisse2019 PATH"):
        registry.fetch("falisse2019", "ExperimentalData_README.md", root=tmp_path, base_url="http://127.0.0.1:9/")


def test_import_and_list(falisse_cache, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("GAITPREDICT_DATA", str(tmp_path))
    assert main(["data", "import", "falisse2019", str(falisse_cache / "falisse2019")]) == 0
    assert all(registry.is_cached("falisse2019", f.name) for f in registry.dataset("falisse2019").files)
    assert main(["data", "list"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "/falisse2019/" in ln and "cached" in ln]
    assert len(lines) == len(registry.dataset("falisse2019").files)
    assert not any("not cached" in ln for ln in lines)


def test_import_rejects_wrong_file(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for f in registry.dataset("falisse2019").files:
        (src / f.name).write_text("not the data")
    with pytest.raises(GaitError, match="sha256 mismatch"):
        registry.import_local("falisse2019", src, root=tmp_path / "cache")


@pytest.fixture()
def opensim_cache():
    import os
    from pathlib import Path

    from tests.conftest import SHARED_DATA

    root = Path(os.environ["GAITPREDICT_DATA"]) if os.environ.get("GAITPREDICT_DATA") else SHARED_DATA
    ds = registry.dataset("opensim-gait2392")
    if not all(registry.is_cached(ds.name, f.name, root=root) for f in ds.files):
        pytest.skip(f"opensim-gait2392 not in the cache {root} (run: gaitpredict data fetch opensim-gait2392)")
    return root


def _serve(root):
    class Handler(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *a, **kw):
            super().__init__(*a, directory=str(root), **kw)

        def log_message(self, *a):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd, f"http://127.0.0.1:{httpd.server_address[1]}/"


def test_opensim_gait2392_fetched_from_its_source_layout(opensim_cache, tmp_path):
    # the server holds the files where opensim-models has them (copied from the cache into tmp only)
    ds = registry.dataset("opensim-gait2392")
    www = tmp_path / "www"
    for f in ds.files:
        dest = www / f.source_path
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_bytes((opensim_cache / ds.name / f.name).read_bytes())
    httpd, url = _serve(www)
    try:
        paths = registry.fetch(ds.name, root=tmp_path / "cache", base_url=url, progress=False)
        assert [p.name for p in paths] == [f.name for f in ds.files]
        assert all(registry.is_cached(ds.name, f.name, root=tmp_path / "cache") for f in ds.files)
        # a file changed at the source is refused and not kept
        (www / ds.files[1].source_path).write_text("edited")
        with pytest.raises(GaitError, match="sha256 mismatch"):
            registry.fetch(ds.name, ds.files[1].name, root=tmp_path / "other", base_url=url, progress=False)
        assert not (tmp_path / "other" / ds.name / ds.files[1].name).exists()
    finally:
        httpd.shutdown()


def test_opensim_gait2392_import_and_show(opensim_cache, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("GAITPREDICT_DATA", str(tmp_path))
    assert main(["data", "import", "opensim-gait2392", str(opensim_cache / "opensim-gait2392")]) == 0
    assert main(["data", "show", "opensim-gait2392"]) == 0
    out = capsys.readouterr().out
    assert "subject01_walk1_ik-1" in out
