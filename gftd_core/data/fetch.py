"""Checking and installing the ETH/UCY data root (paper §V-A data; README of the data root).

:func:`verify` checks files against a ``SHA256SUMS`` list (lines
``<hex>  <relative/path>``, as written by ``sha256sum``; a ``*`` binary marker
is accepted). :func:`fetch` downloads an archive (or takes a local one),
checks its SHA-256, unpacks it into the destination while refusing members
that would land outside it (absolute paths, ``..``, links, devices) and then
verifies the unpacked ``SHA256SUMS`` if the archive ships one.
"""

from __future__ import annotations

import hashlib
import shutil
import tarfile
import tempfile
import urllib.error
import urllib.request
import zipfile
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path, PurePosixPath

from gftd_core.host.errors import DataError

SUMS_FILE = "SHA256SUMS"
CHUNK = 1 << 20


def sha256_file(path: str | PathLike[str]) -> str:
    """Hex SHA-256 of a file, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(CHUNK), b""):
            digest.update(block)
    return digest.hexdigest()


def _safe_relative(name: str) -> PurePosixPath | None:
    """``name`` as a relative path that stays inside its root, or None."""
    path = PurePosixPath(name.replace("\\", "/"))
    if path.is_absolute() or ".." in path.parts or not path.parts or ":" in path.parts[0]:
        return None
    return path


def read_sums(path: str | PathLike[str]) -> list[tuple[str, str]]:
    """Parse a ``SHA256SUMS`` file into ``(hex, relative path)`` pairs (one-line errors)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: checksum file not found")
    entries: list[tuple[str, str]] = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        digest, sep, name = line.strip().partition(" ")
        name = name.strip().lstrip("*")
        if not sep or len(digest) != 64 or any(c not in "0123456789abcdefABCDEF" for c in digest) or not name:
            raise DataError(f"{path}:{number}: expected '<64 hex digits>  <relative path>'")
        if _safe_relative(name) is None:
            raise DataError(f"{path}:{number}: path {name!r} leaves the data root")
        entries.append((digest.lower(), name))
    if not entries:
        raise DataError(f"{path}: no checksums listed")
    return entries


@dataclass
class VerifyReport:
    """Outcome of :func:`verify`: files checked, missing and mismatched (relative paths)."""

    root: Path
    checked: int = 0
    missing: list[str] = field(default_factory=list)
    mismatched: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.missing and not self.mismatched

    def summary(self) -> str:
        if self.ok:
            return f"{self.root}: all {self.checked} files match"
        parts = []
        if self.missing:
            parts.append(f"{len(self.missing)} missing (first: {self.missing[0]})")
        if self.mismatched:
            parts.append(f"{len(self.mismatched)} with wrong checksum (first: {self.mismatched[0]})")
        return f"{self.root}: {self.checked} files checked, " + ", ".join(parts)


def verify(root: str | PathLike[str], sums: str | PathLike[str] | None = None, strict: bool = True) -> VerifyReport:
    """Check the files under ``root`` against ``sums`` (default ``root/SHA256SUMS``).

    With ``strict`` a failure raises :class:`DataError` (one line); otherwise the
    report is returned either way.
    """
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"data root {root} does not exist")
    report = VerifyReport(root)
    for digest, name in read_sums(sums if sums is not None else root / SUMS_FILE):
        target = root / name
        report.checked += 1
        if not target.is_file():
            report.missing.append(name)
        elif sha256_file(target) != digest:
            report.mismatched.append(name)
    if strict and not report.ok:
        raise DataError(report.summary())
    return report


def download(url: str, target: Path, timeout: float = 60.0) -> Path:
    """Download ``url`` to ``target`` with urllib (one-line errors)."""
    try:
        with urllib.request.urlopen(url, timeout=timeout) as response, target.open("wb") as out:
            shutil.copyfileobj(response, out, CHUNK)
    except (urllib.error.URLError, OSError, ValueError) as exc:
        reason = getattr(exc, "reason", None) or exc
        raise DataError(f"download of {url} failed: {reason}") from None
    return target


def _check_member(name: str, archive: Path) -> PurePosixPath:
    rel = _safe_relative(name)
    if rel is None:
        raise DataError(f"{archive}: member {name!r} would be written outside the destination; refusing")
    return rel


def _unpack_tar(archive: Path, dest: Path) -> None:
    with tarfile.open(archive) as tar:
        members = tar.getmembers()
        for member in members:
            _check_member(member.name, archive)
            if not (member.isfile() or member.isdir()):
                raise DataError(f"{archive}: member {member.name!r} is a link or special file; refusing")
        if hasattr(tarfile, "data_filter"):
            tar.extractall(dest, members=members, filter="data")
        else:  # Python without extraction filters: the checks above already apply
            tar.extractall(dest, members=members)


def _unpack_zip(archive: Path, dest: Path) -> None:
    with zipfile.ZipFile(archive) as zf:
        for info in zf.infolist():
            _check_member(info.filename, archive)
            if (info.external_attr >> 16) & 0o170000 == 0o120000:
                raise DataError(f"{archive}: member {info.filename!r} is a symbolic link; refusing")
        zf.extractall(dest)


def unpack(archive: str | PathLike[str], dest: str | PathLike[str]) -> Path:
    """Unpack a tar (any compression) or zip archive into ``dest`` safely."""
    archive, dest = Path(archive), Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    try:
        if zipfile.is_zipfile(archive):
            _unpack_zip(archive, dest)
        elif tarfile.is_tarfile(archive):
            _unpack_tar(archive, dest)
        else:
            raise DataError(f"{archive}: not a tar or zip archive")
    except (tarfile.TarError, zipfile.BadZipFile, OSError) as exc:
        raise DataError(f"{archive}: cannot unpack ({exc})") from None
    return dest


def _sums_root(dest: Path) -> Path | None:
    if (dest / SUMS_FILE).is_file():
        return dest
    inner = [p for p in dest.iterdir() if p.is_dir()]
    if len(inner) == 1 and (inner[0] / SUMS_FILE).is_file():
        return inner[0]
    return None


def is_url(source: str | PathLike[str]) -> bool:
    """True for ``http://``, ``https://``, ``ftp://`` and ``file://`` sources."""
    return isinstance(source, str) and source.split("://", 1)[0].lower() in ("http", "https", "ftp", "file")


def fetch(
    source: str | PathLike[str],
    sha256: str,
    dest: str | PathLike[str],
    timeout: float = 60.0,
) -> Path:
    """Get the data archive ``source`` (a URL, or a local archive path), check, unpack, verify.

    The archive's SHA-256 must equal ``sha256`` before anything is unpacked.
    Returns the folder holding ``SHA256SUMS`` after unpacking (``dest`` or its
    single top-level folder), or ``dest`` when the archive ships none.
    """
    expected = sha256.strip().lower()
    if len(expected) != 64 or any(c not in "0123456789abcdef" for c in expected):
        raise DataError(f"--sha256 must be 64 hex digits, got {sha256!r}")
    dest = Path(dest).expanduser()
    with tempfile.TemporaryDirectory(prefix="gftd-fetch-") as tmp:
        if is_url(source):
            archive = download(str(source), Path(tmp) / "archive", timeout)
        else:
            archive = Path(source).expanduser()
            if not archive.is_file():
                raise DataError(f"archive {archive} does not exist")
        actual = sha256_file(archive)
        if actual != expected:
            raise DataError(f"{source}: SHA-256 is {actual}, expected {expected}; not unpacked")
        unpack(archive, dest)
    root = _sums_root(dest)
    if root is None:
        return dest
    verify(root)
    return root
