"""Reader of the Social-GAN text format (paper §V-A, ETH/UCY leave-one-out data).

One observation per line: ``frame ped x y``, separated by any whitespace, all
four written as numbers (floats or integers); x, y in metres. Frame and
pedestrian ids must be integer-valued (``780.0`` and ``780`` both read as 780).
Blank lines are skipped. Bad input raises :class:`~gftd_core.host.errors.DataError`
with a one-line message ``<file>:<line>: <what is wrong>``.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np

from gftd_core.host.errors import DataError

COLUMNS = ("frame", "ped", "x", "y")


def read_sgan_file(path: str | PathLike[str]) -> np.ndarray:
    """Read one Social-GAN file into an ``(M, 4)`` float64 array ``frame, ped, x, y``.

    Rows keep the file's order. Raises :class:`DataError` for a missing or
    unreadable file, an empty file, a wrong column count, a non-numeric field,
    NaN/inf, non-integer ids and duplicate ``(frame, ped)`` rows.
    """
    path = Path(path)
    return parse_sgan_text(read_text(path, folder="expected a 'frame ped x y' text file"), source=str(path))


def read_text(path: Path, folder: str | None = None) -> str:
    """A UTF-8 text file's contents, or a one-line :class:`DataError` naming ``path`` (``folder``: what to
    say when it is a folder; None: the generic "cannot be read")."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(f"{path}: no such file") from None
    except IsADirectoryError as exc:
        if folder is None:
            raise DataError(f"{path}: cannot be read ({exc.strerror or exc})") from None
        raise DataError(f"{path}: is a folder, {folder}") from None
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not a UTF-8 text file (byte {exc.start})") from None
    except OSError as exc:
        raise DataError(f"{path}: cannot be read ({exc.strerror or exc})") from None


def parse_sgan_text(text: str, source: str = "<text>") -> np.ndarray:
    """Parse Social-GAN text (see :func:`read_sgan_file`); ``source`` names it in errors."""
    line_numbers, tokens = _split_lines(text, source)
    try:
        values = np.array(tokens, dtype=np.float64).reshape(-1, 4)
    except ValueError:
        _raise_first_non_numeric(tokens, line_numbers, source)
        raise  # unreachable: the helper always raises
    _check_values(values, line_numbers, source)
    return values


def _split_lines(text: str, source: str) -> tuple[np.ndarray, list[str]]:
    line_numbers: list[int] = []
    tokens: list[str] = []
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 4:
            raise DataError(f"{source}:{number}: expected 4 columns 'frame ped x y', found {len(fields)}")
        line_numbers.append(number)
        tokens.extend(fields)
    if not line_numbers:
        raise DataError(f"{source}: empty file, expected lines 'frame ped x y'")
    return np.asarray(line_numbers, dtype=np.int64), tokens


def _raise_first_non_numeric(tokens: list[str], line_numbers: np.ndarray, source: str) -> None:
    for index, token in enumerate(tokens):
        try:
            float(token)
        except ValueError:
            row, col = divmod(index, 4)
            raise DataError(f"{source}:{line_numbers[row]}: {COLUMNS[col]} field {token!r} is not a number") from None
    raise DataError(f"{source}: could not parse numbers")


def _check_values(values: np.ndarray, line_numbers: np.ndarray, source: str) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise DataError(f"{source}:{line_numbers[row]}: {COLUMNS[col]} is {float(values[row, col])!r}, not finite")
    ids = values[:, :2]
    fractional = ids != np.round(ids)
    if fractional.any():
        row, col = np.argwhere(fractional)[0]
        value = float(values[row, col])
        raise DataError(f"{source}:{line_numbers[row]}: {COLUMNS[col]} id {value!r} is not integer-valued")
    order = np.lexsort((np.arange(len(values)), values[:, 1], values[:, 0]))
    keys = ids[order]
    same = np.all(keys[1:] == keys[:-1], axis=1)
    if same.any():
        seconds, firsts = order[1:][same], order[:-1][same]
        pick = int(np.argmin(seconds))
        second, first = seconds[pick], firsts[pick]
        frame, ped = values[second, 0], values[second, 1]
        raise DataError(
            f"{source}:{line_numbers[second]}: duplicate row for frame {frame:g}, ped {ped:g} "
            f"(first at line {line_numbers[first]})"
        )
