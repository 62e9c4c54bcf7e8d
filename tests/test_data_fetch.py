"""`vrfighter data fetch`: downloads from a real local HTTP server (no internet, no user cache).

The server is http.server on 127.0.0.1 (port 0) serving either the real data folder
(``$VRFIGHTER_DATA`` or ``../shared/mocap``; the tests skip without it) or a tmp copy with
broken files; every fetch goes through ``--mirror`` / ``mirror=``.
"""

from __future__ import annotations

import filecmp
import functools
import hashlib
import http.server
import io
import json
import shutil
import threading
import urllib.request
from pathlib import Path

import pytest

from vrfighter.runtime.data import datasets
from vrfighter.runtime.data.datasets import FetchReport, load_manifest

# A fast but complete subset: a CMU skeleton + motion (and the BVH derived from them), the
# Bandai-Namco punch take with its label and licence, the Boxing_Toes take, one HDM05 pair.
SUBSET = [
    "cmu-mocap/asf_amc/135.asf",
    "cmu-mocap/asf_amc/135_08.amc",
    "cmu-mocap/bvh/135_08.bvh",
    "bandai-namco-research-motiondataset/LICENSE",
    "bandai-namco-research-motiondataset/dataset-1_punch_normal_001.bvh",
    "bandai-namco-research-motiondataset/dataset-1_punch_normal_001.json",
    "assimp-boxing-toes/Boxing_Toes.bvh",
    "hdm05/asf_amc/HDM_dg.asf",
    "hdm05/asf_amc/HDM_dg_kickLFront1Reps_017_120.amc",
]


# ------------------------------------------------------------------------------------------
# helpers

class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # noqa: A002 - the base class's name
        pass


@pytest.fixture
def serve():
    """Start a local HTTP server on a folder; returns its base URL. Stopped after the test."""
    servers = []

    def start(root: Path) -> str:
        handler = functools.partial(_QuietHandler, directory=str(root))
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        thread = threading.Thread(target=server.serve_forever, daemon=True)
        thread.start()
        servers.append((server, thread))
        return f"http://127.0.0.1:{server.server_address[1]}"

    yield start
    for server, thread in servers:
        server.shutdown()
        server.server_close()
        thread.join(5)


@pytest.fixture
def no_proxy(monkeypatch):
    """Keep urllib away from any configured proxy (the server is on localhost)."""
    for name in ("http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY", "all_proxy", "ALL_PROXY"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("no_proxy", "*")


@pytest.fixture
def private_env(tmp_path, monkeypatch, no_proxy):
    """HOME and XDG_CACHE_HOME in tmp, so nothing can reach the real user cache."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg-cache"))
    monkeypatch.delenv("VRFIGHTER_DATA", raising=False)
    return tmp_path


def direct_opener():
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    return opener


def subset_manifest():
    return load_manifest().select(paths=SUBSET)


def copy_subset(src: Path, dst: Path) -> Path:
    """Copy the downloadable files of SUBSET from the real data into a server folder."""
    for e in subset_manifest().files:
        if not e.is_derived:
            target = dst / e.path
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src / e.path, target)
    return dst


def by_path(report: FetchReport) -> dict:
    return {r.path: r for r in report.results}


def cli_main():
    """runtime.cli.main; skips while sibling command modules of other engineers are missing."""
    try:
        from vrfighter.runtime.cli import main
    except ImportError as exc:
        pytest.skip(f"runtime.cli not importable yet: {exc}")
    return main


# ------------------------------------------------------------------------------------------
# the manifest

def test_manifest_matches_the_reference_copies(mocap_dir):
    manifest = load_manifest()
    assert set(manifest.datasets) == {"cmu-mocap", "hdm05", "bandai-namco-research-motiondataset",
                                      "assimp-boxing-toes"}
    for e in manifest.files:
        assert e.path.startswith(e.dataset + "/")
        if e.is_derived:
            assert (mocap_dir / e.path).is_file(), e.path
            continue
        data = (mocap_dir / e.path).read_bytes()
        assert len(data) == e.size, e.path
        assert hashlib.sha256(data).hexdigest() == e.sha256, e.path
        if e.sha256_text:
            assert hashlib.sha256(datasets.normalized_text(data)).hexdigest() == e.sha256_text
        if e.dataset == "cmu-mocap":
            subject = Path(e.path).name.split("_")[0].split(".")[0]
            assert e.url == f"http://mocap.cs.cmu.edu/subjects/{subject}/{Path(e.path).name}"
            assert e.checksum == "advisory" and e.alt_url.startswith("https://raw.githubusercontent.com/")
        else:
            assert e.url.startswith("https://raw.githubusercontent.com/") and e.checksum == "strict"
    # every data file of the reference folder is listed (the project READMEs are not downloadable)
    listed = {e.path for e in manifest.files}
    on_disk = {str(p.relative_to(mocap_dir)) for p in mocap_dir.rglob("*")
               if p.is_file() and p.name != "README.md"}
    assert on_disk <= listed


def test_select_brings_dependencies_and_rejects_unknown_names():
    manifest = load_manifest()
    sel = manifest.select(paths=["cmu-mocap/bvh/13_17.bvh"])
    assert [e.path for e in sel.files] == ["cmu-mocap/asf_amc/13.asf", "cmu-mocap/asf_amc/13_17.amc",
                                           "cmu-mocap/bvh/13_17.bvh"]
    assert {e.dataset for e in manifest.select(datasets=["hdm05"]).files} == {"hdm05"}
    with pytest.raises(datasets.ManifestError, match="unknown dataset nope; choose from cmu-mocap"):
        manifest.select(datasets=["nope"])


def test_bad_manifest_is_rejected(tmp_path):
    bad = tmp_path / "m.toml"
    bad.write_text('schema = 1\n[datasets.x]\n[[file]]\ndataset = "x"\npath = "x/a.amc"\n'
                   'kind = "amc"\nurl = "http://h/a"\nsize = 1\nsha256 = "' + "0" * 64 + '"\n')
    with pytest.raises(datasets.ManifestError, match="needs 'skeleton'"):
        load_manifest(bad)
    bad.write_text('schema = 1\n[datasets.x]\n[[file]]\ndataset = "x"\npath = "../a.bvh"\n'
                   'kind = "bvh"\nurl = "http://h/a"\nsize = 1\nsha256 = "' + "0" * 64 + '"\n')
    with pytest.raises(datasets.ManifestError, match="must be relative"):
        load_manifest(bad)


# ------------------------------------------------------------------------------------------
# fetching from the real data

def test_fetch_subset_is_byte_identical_and_second_run_skips(mocap_dir, tmp_path, serve, capsys):
    url = serve(mocap_dir)
    dest = tmp_path / "dest"
    manifest = subset_manifest()
    assert sorted(e.path for e in manifest.files) == sorted(SUBSET)

    report = datasets.fetch(manifest, dest, mirror=url, progress=True, opener=direct_opener())
    assert report.ok, [r.describe() for r in report.failures()]
    assert (report.downloaded, report.skipped, report.derived, report.failed) == (8, 0, 1, 0)
    assert report.warnings == 0, [r.describe() for r in report.results]
    for e in manifest.files:
        if not e.is_derived:
            assert filecmp.cmp(mocap_dir / e.path, dest / e.path, shallow=False), e.path
            assert by_path(report)[e.path].url == f"{url}/{e.path}"
    assert not list(dest.rglob("*.part"))
    assert "data fetch" in capsys.readouterr().err  # the tqdm bar went to stderr

    # the derived BVH has the cgspeed layout of the reference copy and the same motion
    from vrfighter.motion.bvh import read_bvh
    ours = read_bvh(dest / "cmu-mocap/bvh/135_08.bvh")
    reference = read_bvh(mocap_dir / "cmu-mocap/bvh/135_08.bvh")
    assert ours.skeleton.names == reference.skeleton.names
    assert ours.skeleton.channels == reference.skeleton.channels
    assert ours.n_frames == reference.n_frames == 291
    assert abs(ours.rotations - reference.rotations).max() < 1e-3

    again = datasets.fetch(manifest, dest, mirror=url, progress=False, opener=direct_opener())
    assert (again.downloaded, again.skipped, again.derived, again.failed) == (0, 9, 0, 0)


def test_incomplete_local_copy_is_downloaded_again(mocap_dir, tmp_path, serve):
    url = serve(mocap_dir)
    dest = tmp_path / "dest"
    manifest = load_manifest().select(paths=["hdm05/asf_amc/HDM_dg_kickLFront1Reps_017_120.amc"])
    target = dest / "hdm05/asf_amc/HDM_dg_kickLFront1Reps_017_120.amc"
    target.parent.mkdir(parents=True)
    target.write_bytes((mocap_dir / target.relative_to(dest)).read_bytes()[:5000])
    report = datasets.fetch(manifest, dest, mirror=url, progress=False, opener=direct_opener())
    assert (report.downloaded, report.skipped, report.failed) == (2, 0, 0)
    assert filecmp.cmp(mocap_dir / target.relative_to(dest), target, shallow=False)


def test_local_folder_as_mirror(mocap_dir, tmp_path):
    manifest = load_manifest().select(paths=["bandai-namco-research-motiondataset/LICENSE"])
    report = datasets.fetch(manifest, tmp_path / "d", mirror=str(mocap_dir), progress=False)
    assert report.downloaded == 1 and report.ok


# ------------------------------------------------------------------------------------------
# broken server content

@pytest.fixture
def broken_server(mocap_dir, tmp_path, serve):
    """A server copy of SUBSET with: a garbled CMU AMC, a truncated Bandai BVH, a flipped byte
    in the HDM05 AMC, 135.asf re-encoded with CRLF line ends, and Boxing_Toes.bvh missing."""
    root = copy_subset(mocap_dir, tmp_path / "server")
    amc = root / "cmu-mocap/asf_amc/135_08.amc"
    lines = amc.read_bytes().split(b"\n")
    lines[500] = b"lfemur 1.0 garbage 2.0"
    amc.write_bytes(b"\n".join(lines))
    bvh = root / "bandai-namco-research-motiondataset/dataset-1_punch_normal_001.bvh"
    bvh.write_bytes(bvh.read_bytes()[:100_000])
    hdm = root / "hdm05/asf_amc/HDM_dg_kickLFront1Reps_017_120.amc"
    data = bytearray(hdm.read_bytes())
    data[50_000] ^= 0x01
    hdm.write_bytes(bytes(data))
    asf = root / "cmu-mocap/asf_amc/135.asf"
    asf.write_bytes(asf.read_bytes().replace(b"\n", b"\r\n"))
    (root / "assimp-boxing-toes/Boxing_Toes.bvh").unlink()
    return serve(root)


@pytest.fixture
def broken_report(broken_server, tmp_path, private_env):
    return datasets.fetch(subset_manifest(), tmp_path / "dest", mirror=broken_server,
                          progress=False, opener=direct_opener())


def test_broken_files_fail_with_file_named_and_others_succeed(broken_report, tmp_path, broken_server):
    r = by_path(broken_report)
    dest = tmp_path / "dest"
    failed = {x.path for x in broken_report.failures()}
    assert failed == {"cmu-mocap/asf_amc/135_08.amc", "cmu-mocap/bvh/135_08.bvh",
                      "bandai-namco-research-motiondataset/dataset-1_punch_normal_001.bvh",
                      "hdm05/asf_amc/HDM_dg_kickLFront1Reps_017_120.amc",
                      "assimp-boxing-toes/Boxing_Toes.bvh"}
    assert (broken_report.downloaded, broken_report.failed, broken_report.derived) == (4, 5, 0)
    assert not broken_report.ok

    amc = r["cmu-mocap/asf_amc/135_08.amc"]
    assert amc.url == f"{broken_server}/cmu-mocap/asf_amc/135_08.amc"
    assert "cmu-mocap/asf_amc/135_08.amc:501" in amc.reason and "garbage" in amc.reason
    assert amc.describe().startswith(f"FAILED cmu-mocap/asf_amc/135_08.amc from {broken_server}/")
    assert "checksum mismatch" in r["bandai-namco-research-motiondataset/dataset-1_punch_normal_001.bvh"].reason
    assert "checksum mismatch" in r["hdm05/asf_amc/HDM_dg_kickLFront1Reps_017_120.amc"].reason
    assert "cannot derive: cmu-mocap/asf_amc/135_08.amc failed" in r["cmu-mocap/bvh/135_08.bvh"].reason
    for path in failed:  # nothing broken is left in the data directory
        assert not (dest / path).exists(), path
    assert not list(dest.rglob("*.part"))

    # an advisory (CMU) file that differs only in line ends is kept, with a warning
    asf = r["cmu-mocap/asf_amc/135.asf"]
    assert asf.status == "downloaded" and "only in line ends" in asf.warnings[0]
    for ok in ("hdm05/asf_amc/HDM_dg.asf", "bandai-namco-research-motiondataset/LICENSE",
               "bandai-namco-research-motiondataset/dataset-1_punch_normal_001.json"):
        assert r[ok].status == "downloaded" and not r[ok].warnings, ok


def test_missing_file_is_reported_as_404(broken_report, broken_server):
    boxing = by_path(broken_report)["assimp-boxing-toes/Boxing_Toes.bvh"]
    assert boxing.status == "failed"
    assert boxing.reason == "HTTP 404 File not found"
    assert boxing.url == f"{broken_server}/assimp-boxing-toes/Boxing_Toes.bvh"


def test_advisory_file_with_other_content_is_kept_only_if_it_parses(mocap_dir, tmp_path, serve):
    root = copy_subset(mocap_dir, tmp_path / "server")
    amc = root / "cmu-mocap/asf_amc/135_08.amc"
    # a shorter take that still parses: keep the first 100 whole frames
    lines = amc.read_bytes().split(b"\n")
    frame_starts = [i for i, line in enumerate(lines) if line.strip().isdigit()]
    amc.write_bytes(b"\n".join(lines[:frame_starts[100]]) + b"\n")
    url = serve(root)
    manifest = load_manifest().select(paths=["cmu-mocap/asf_amc/135_08.amc"])
    report = datasets.fetch(manifest, tmp_path / "dest", mirror=url, progress=False,
                            opener=direct_opener())
    result = by_path(report)["cmu-mocap/asf_amc/135_08.amc"]
    assert result.status == "downloaded"
    assert "content differs from the reference copy" in result.warnings[0]
    assert report.warnings == 1 and report.ok
    # the accepted copy is remembered: the next run skips it
    again = datasets.fetch(manifest, tmp_path / "dest", mirror=url, progress=False,
                           opener=direct_opener())
    assert again.skipped == 2 and again.downloaded == 0


# ------------------------------------------------------------------------------------------
# URLs, alt_url, truncated transfers (injected manifest / opener)

def _one_file_manifest(url: str, alt_url: str | None, src: Path, rel: str) -> datasets.Manifest:
    data = src.read_bytes()
    entry = {"dataset": "assimp-boxing-toes", "path": rel, "kind": "text", "url": url,
             "size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    if alt_url:
        entry["alt_url"] = alt_url
    return datasets.parse_manifest({"schema": 1, "datasets": {"assimp-boxing-toes": {}},
                                    "file": [entry]})


def test_alt_url_is_tried_when_the_main_url_fails(mocap_dir, tmp_path, serve):
    url = serve(mocap_dir)
    rel = "assimp-boxing-toes/LICENSE_assimp.txt"
    manifest = _one_file_manifest(f"{url}/no/such/file", f"{url}/{rel}", mocap_dir / rel, rel)
    report = datasets.fetch(manifest, tmp_path / "d", progress=False, opener=direct_opener())
    result = report.results[0]
    assert result.status == "downloaded" and result.url == f"{url}/{rel}"
    assert "HTTP 404" in result.warnings[0]


def test_both_urls_failing_names_both(tmp_path, serve, mocap_dir):
    url = serve(tmp_path)
    rel = "assimp-boxing-toes/LICENSE_assimp.txt"
    manifest = _one_file_manifest(f"{url}/a", "http://127.0.0.1:9/b", mocap_dir / rel, rel)
    report = datasets.fetch(manifest, tmp_path / "d", progress=False, opener=direct_opener(),
                            timeout=5)
    reason = report.results[0].reason
    assert f"{url}/a: HTTP 404" in reason and "http://127.0.0.1:9/b: cannot fetch" in reason


class _ShortResponse(io.BytesIO):
    """A response whose Content-Length promises more than it sends."""

    def __init__(self, body: bytes, length: int):
        super().__init__(body)
        self.headers = {"Content-Length": str(length)}


class _ShortOpener:
    def __init__(self, body: bytes):
        self.body = body
        self.urls = []

    def open(self, url, timeout=None):
        self.urls.append(url)
        return _ShortResponse(self.body[:100], len(self.body))


def test_truncated_transfer_is_reported(tmp_path, mocap_dir):
    rel = "assimp-boxing-toes/LICENSE_assimp.txt"
    body = (mocap_dir / rel).read_bytes()
    manifest = _one_file_manifest("http://example.invalid/x", None, mocap_dir / rel, rel)
    opener = _ShortOpener(body)
    report = datasets.fetch(manifest, tmp_path / "d", progress=False, opener=opener)
    assert opener.urls == ["http://example.invalid/x"]
    assert report.results[0].reason == f"incomplete download: 100 of {len(body)} bytes"


def test_mirror_url_forms(tmp_path):
    assert datasets.mirror_url("http://m.example/data/", "cmu-mocap/asf_amc/13.asf") == \
        "http://m.example/data/cmu-mocap/asf_amc/13.asf"
    assert datasets.mirror_url(str(tmp_path), "a b/c.bvh") == tmp_path.resolve().as_uri() + "/a%20b/c.bvh"


def test_missing_readers_are_warnings_not_crashes(mocap_dir, tmp_path, serve):
    url = serve(mocap_dir)
    manifest = load_manifest().select(paths=["cmu-mocap/bvh/135_08.bvh"])
    readers = datasets.Readers(missing={n: "motion.x not importable" for n in
                                        ("read_bvh", "read_asf", "read_amc", "write_bvh")})
    report = datasets.fetch(manifest, tmp_path / "d", mirror=url, progress=False,
                            opener=direct_opener(), readers=readers)
    r = by_path(report)
    assert r["cmu-mocap/asf_amc/135.asf"].status == "downloaded"
    assert "not parsed" in r["cmu-mocap/asf_amc/135.asf"].warnings[0]
    assert r["cmu-mocap/bvh/135_08.bvh"].status == "failed"
    assert "cannot derive: motion.x not importable" in r["cmu-mocap/bvh/135_08.bvh"].reason


# ------------------------------------------------------------------------------------------
# the command line

def test_cli_fetch_json_and_where(mocap_dir, tmp_path, serve, private_env, capsys):
    main = cli_main()
    url = serve(mocap_dir)
    dest = tmp_path / "dest"
    code = main(["data", "fetch", "--dest", str(dest), "--mirror", url,
                 "--only", "assimp-boxing-toes", "bandai-namco-research-motiondataset", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["ok"]
    assert out["counts"] == {"downloaded": 12, "skipped": 0, "derived": 0, "failed": 0, "warnings": 0}
    assert filecmp.cmp(mocap_dir / "assimp-boxing-toes/Boxing_Toes.bvh",
                       dest / "assimp-boxing-toes/Boxing_Toes.bvh", shallow=False)

    code = main(["data", "fetch", "--dest", str(dest), "--mirror", url, "--only", "assimp-boxing-toes"])
    text = capsys.readouterr().out
    assert code == 0 and "0 downloaded, 3 skipped" in text

    code = main(["--data", str(dest), "data", "where"])
    text = capsys.readouterr().out
    assert code == 0
    assert text.startswith(f"data: {dest.resolve()} (from --data)")
    assert "assimp-boxing-toes" in text and "3/3 files" in text

    code = main(["--data", str(dest), "data", "where", "--json"])
    info = json.loads(capsys.readouterr().out)
    assert info["rule"] == "--data" and info["exists"]
    rows = {row["name"]: row for row in info["datasets"]}
    assert rows["assimp-boxing-toes"]["complete"] and not rows["hdm05"]["complete"]


def test_cli_fetch_default_dest_is_the_private_cache(mocap_dir, tmp_path, serve, private_env, capsys):
    main = cli_main()
    url = serve(mocap_dir)
    code = main(["data", "fetch", "--mirror", url, "--only", "assimp-boxing-toes"])
    assert code == 0
    cache = tmp_path / "xdg-cache" / "vrfighter" / "mocap"
    assert (cache / "assimp-boxing-toes/Boxing_Toes.bvh").is_file()
    assert str(cache) in capsys.readouterr().out


def test_cli_fetch_failure_exit_code_and_message(broken_server, tmp_path, private_env, capsys):
    main = cli_main()
    code = main(["data", "fetch", "--dest", str(tmp_path / "d"), "--mirror", broken_server,
                 "--only", "bandai-namco-research-motiondataset", "assimp-boxing-toes"])
    out = capsys.readouterr().out
    assert code == 1
    assert (f"FAILED assimp-boxing-toes/Boxing_Toes.bvh from {broken_server}/assimp-boxing-toes/"
            f"Boxing_Toes.bvh: HTTP 404") in out
    assert "FAILED bandai-namco-research-motiondataset/dataset-1_punch_normal_001.bvh" in out
    # the server holds only SUBSET: of these 12 files, LICENSE and the json arrive; the
    # truncated BVH fails its checksum; the other 9 are 404s
    assert "2 downloaded, 0 skipped, 0 derived, 10 failed" in out


def test_cli_usage_errors(tmp_path, private_env, capsys):
    main = cli_main()
    assert main(["data", "fetch", "--dest", str(tmp_path), "--only", "nope"]) == 2
    assert "unknown dataset nope" in capsys.readouterr().err
    assert main(["--data", str(tmp_path / "missing"), "data", "where"]) == 2
    assert "does not exist" in capsys.readouterr().err
