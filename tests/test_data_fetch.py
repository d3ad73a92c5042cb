"""verify() against SHA256SUMS; fetch() from a local HTTP server and from archives; unsafe archives."""

from __future__ import annotations

import functools
import hashlib
import http.server
import io
import tarfile
import threading
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from gftd_core.cli.data import data_app
from gftd_core.data.fetch import fetch, read_sums, verify
from gftd_core.host.errors import DataError, ParameterError

FILES = {"eth/test/a.txt": "0 1 0 0\n", "eth/train/b.txt": "10 2 1 1\n"}


def make_tree(root: Path, with_sums: bool = True) -> Path:
    for rel, text in FILES.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    if with_sums:
        lines = [f"{hashlib.sha256(t.encode()).hexdigest()}  {rel}" for rel, t in FILES.items()]
        (root / "SHA256SUMS").write_text("\n".join(lines) + "\n")
    return root


def make_tar(tmp_path: Path, top: str = "eth_ucy") -> Path:
    tree = make_tree(tmp_path / "src" / top)
    archive = tmp_path / "data.tar.gz"
    with tarfile.open(archive, "w:gz") as tar:
        tar.add(tree, arcname=top)
    return archive


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def server(tmp_path: Path) -> Iterator[str]:
    """Serve ``tmp_path`` on 127.0.0.1 in a daemon thread; stopped after the test."""
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(tmp_path))
    handler.log_message = lambda *args, **kwargs: None  # type: ignore[attr-defined]
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}"
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=5)


def test_verify_ok_missing_and_mismatch(tmp_path: Path) -> None:
    root = make_tree(tmp_path / "root")
    assert verify(root).ok and verify(root).checked == 2
    (root / "eth/test/a.txt").write_text("changed\n")
    (root / "eth/train/b.txt").unlink()
    report = verify(root, strict=False)
    assert report.mismatched == ["eth/test/a.txt"] and report.missing == ["eth/train/b.txt"]
    with pytest.raises(DataError, match="1 missing .* 1 with wrong checksum"):
        verify(root)


def test_read_sums_rejects_bad_lines(tmp_path: Path) -> None:
    bad = tmp_path / "SUMS"
    bad.write_text("nothex  a.txt\n")
    with pytest.raises(DataError, match=r"SUMS:1: expected"):
        read_sums(bad)
    bad.write_text(f"{'0' * 64}  ../escape.txt\n")
    with pytest.raises(DataError, match="leaves the data root"):
        read_sums(bad)
    bad.write_text(f"{'a' * 64} *binary.txt\n")
    assert read_sums(bad) == [("a" * 64, "binary.txt")]


def test_fetch_over_http(tmp_path: Path, server: str) -> None:
    archive = make_tar(tmp_path)
    dest = tmp_path / "dest"
    root = fetch(f"{server}/{archive.name}", sha(archive), dest, timeout=10)
    assert root == dest / "eth_ucy"
    assert (root / "eth/test/a.txt").read_text() == FILES["eth/test/a.txt"]
    url = f"{server}/{archive.name}"
    args = ["fetch", "--url", url, "--sha256", sha(archive), "--dest", str(tmp_path / "c")]
    out = CliRunner().invoke(data_app, args)
    assert out.exit_code == 0, out.output
    assert f"data ready in {tmp_path / 'c' / 'eth_ucy'}" in out.output
    out = CliRunner().invoke(data_app, ["fetch", "--sha256", sha(archive)])
    assert isinstance(out.exception, ParameterError)


def test_fetch_wrong_hash_unpacks_nothing(tmp_path: Path, server: str) -> None:
    archive = make_tar(tmp_path)
    dest = tmp_path / "dest"
    with pytest.raises(DataError, match="SHA-256 is"):
        fetch(f"{server}/{archive.name}", "0" * 64, dest, timeout=10)
    assert not dest.exists()
    with pytest.raises(DataError, match="download of .* failed"):
        fetch(f"{server}/missing.tar.gz", "0" * 64, dest, timeout=10)
    with pytest.raises(DataError, match="64 hex digits"):
        fetch(archive, "abc", dest)


def test_fetch_local_zip_and_cli(tmp_path: Path) -> None:
    tree = make_tree(tmp_path / "src")
    archive = tmp_path / "data.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        for path in tree.rglob("*"):
            if path.is_file():
                zf.write(path, path.relative_to(tree).as_posix())
    out = CliRunner().invoke(
        data_app,
        ["fetch", "--archive", str(archive), "--sha256", sha(archive), "--dest", str(tmp_path / "d")],
    )
    assert out.exit_code == 0, out.output
    assert "data ready in" in out.output and (tmp_path / "d" / "SHA256SUMS").is_file()


def test_fetch_detects_corrupt_contents(tmp_path: Path) -> None:
    tree = make_tree(tmp_path / "src" / "eth_ucy")
    (tree / "eth/test/a.txt").write_text("tampered\n")
    archive = tmp_path / "bad.tar"
    with tarfile.open(archive, "w") as tar:
        tar.add(tree, arcname="eth_ucy")
    with pytest.raises(DataError, match="wrong checksum"):
        fetch(archive, sha(archive), tmp_path / "dest")


def tar_with(tmp_path: Path, member: tarfile.TarInfo, data: bytes = b"x") -> Path:
    archive = tmp_path / "evil.tar"
    with tarfile.open(archive, "w") as tar:
        member.size = len(data) if member.isfile() else 0
        tar.addfile(member, io.BytesIO(data) if member.isfile() else None)
    return archive


@pytest.mark.parametrize("name", ["../escape.txt", "/abs/escape.txt", "ok/../../escape.txt"])
def test_refuses_members_outside_dest(tmp_path: Path, name: str) -> None:
    archive = tar_with(tmp_path, tarfile.TarInfo(name))
    with pytest.raises(DataError, match="outside the destination"):
        fetch(archive, sha(archive), tmp_path / "dest")
    assert not (tmp_path / "escape.txt").exists()


def test_refuses_links_and_zip_slip(tmp_path: Path) -> None:
    link = tarfile.TarInfo("link")
    link.type = tarfile.SYMTYPE
    link.linkname = "/etc/passwd"
    archive = tar_with(tmp_path, link)
    with pytest.raises(DataError, match="link or special file"):
        fetch(archive, sha(archive), tmp_path / "dest")
    zpath = tmp_path / "evil.zip"
    with zipfile.ZipFile(zpath, "w") as zf:
        zf.writestr("../slip.txt", "x")
    with pytest.raises(DataError, match="outside the destination"):
        fetch(zpath, sha(zpath), tmp_path / "dz")
    assert not (tmp_path / "slip.txt").exists()
