"""Reader of the Social-GAN text format: values and one-line errors naming file and line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gftd_core.data.sgan import parse_sgan_text, read_sgan_file
from gftd_core.host.errors import DataError, GftdError


def write(tmp_path: Path, text: str, name: str = "scene.txt") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_reads_floats_integers_and_any_whitespace(tmp_path: Path) -> None:
    path = write(tmp_path, "780\t1.0\t8.46\t3.59\n\n790.0  1   9.57 3.79\n800 2.0 -1e-1\t4\n")
    data = read_sgan_file(path)
    assert data.dtype == np.float64 and data.shape == (3, 4)
    np.testing.assert_array_equal(data[:, 0], [780, 790, 800])
    np.testing.assert_array_equal(data[:, 1], [1, 1, 2])
    np.testing.assert_allclose(data[2, 2:], [-0.1, 4.0])


def test_crlf_and_trailing_blank_lines(tmp_path: Path) -> None:
    data = read_sgan_file(write(tmp_path, "0 1 0.5 0.5\r\n10 1 0.6 0.5\r\n\r\n   \n"))
    assert data.shape == (2, 4)


@pytest.mark.parametrize(
    ("text", "line", "fragment"),
    [
        ("0 1 0 0\n10 1 0 0\n20 1 abc 0\n", 3, "x field 'abc' is not a number"),
        ("0 1 0 0\n10 1 0\n", 2, "expected 4 columns"),
        ("0 1 0 0 5\n", 1, "found 5"),
        ("0 1 0 0\n10 1 nan 0\n", 2, "x is nan, not finite"),
        ("0 1 0 inf\n", 1, "y is inf, not finite"),
        ("0 1 0 0\n10 1 0 0\n0 1 5 5\n", 3, "duplicate row for frame 0, ped 1 (first at line 1)"),
        ("0 1.5 0 0\n", 1, "ped id 1.5 is not integer-valued"),
        ("0.25 1 0 0\n", 1, "frame id 0.25 is not integer-valued"),
    ],
)
def test_bad_input_names_file_and_line(tmp_path: Path, text: str, line: int, fragment: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(DataError) as info:
        read_sgan_file(path)
    message = str(info.value)
    assert message.startswith(f"{path}:{line}: ")
    assert fragment in message
    assert "\n" not in message
    assert isinstance(info.value, GftdError)


@pytest.mark.parametrize("text", ["", "\n\n  \t\n"])
def test_empty_file(tmp_path: Path, text: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(DataError, match="empty file"):
        read_sgan_file(path)


def test_missing_file_and_folder(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no such file"):
        read_sgan_file(tmp_path / "nope.txt")
    with pytest.raises(DataError, match="is a folder"):
        read_sgan_file(tmp_path)


def test_binary_file(tmp_path: Path) -> None:
    path = tmp_path / "bin.txt"
    path.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(DataError, match="not a UTF-8 text file"):
        read_sgan_file(path)


def test_parse_text_source_name() -> None:
    with pytest.raises(DataError, match=r"^user\.txt:1: "):
        parse_sgan_text("1 2 3\n", source="user.txt")
