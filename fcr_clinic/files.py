"""The one place for reading and writing tables and JSON: UTF-8, atomic writes, clear errors."""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterable, Sequence

from fcr_clinic.errors import InputError, Problem


def read_table(path: str | Path, required: Sequence[str] = ()) -> tuple[list[str], list[tuple[int, dict[str, str]]]]:
    """Read a CSV (or, by suffix, TSV) file with a header row.

    Returns the normalised header (stripped, lower case) and ``(line_number, row)`` pairs, line 1
    being the header.  Raises InputError naming the file when it cannot be read, is not UTF-8,
    is empty, or lacks a ``required`` column.  Blank lines are skipped.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise InputError(Problem(str(path), f"is not UTF-8 text (byte {exc.start}); save it as UTF-8", line=line)) from None
    except FileNotFoundError:
        raise InputError(Problem(str(path), "file not found")) from None
    except IsADirectoryError:
        raise InputError(Problem(str(path), "is a folder, expected a table file")) from None
    except OSError as exc:
        raise InputError(Problem(str(path), f"cannot be read: {exc.strerror}")) from None
    delimiter = "\t" if path.suffix.lower() in (".tsv", ".tab") else ","
    reader = csv.reader(text.splitlines(), delimiter=delimiter)
    try:
        header = next(reader)
    except StopIteration:
        raise InputError(Problem(str(path), "is empty (expected a header row)", line=1)) from None
    header = [h.strip().lower() for h in header]
    repeated = sorted({h for h in header if h and header.count(h) > 1})
    if repeated:
        raise InputError(Problem(str(path), f"column(s) {', '.join(repeated)} appear more than once in the header",
                                 line=1, field=repeated[0]))
    missing = [c for c in required if c not in header]
    if missing:
        raise InputError(Problem(
            str(path), f"header lacks column(s) {', '.join(missing)}; found: {', '.join(header) or 'nothing'}",
            line=1, field=missing[0]))
    rows, problems = [], []
    for line_number, values in enumerate(reader, start=2):
        if not any(v.strip() for v in values):
            continue
        extra = values[len(header):]
        if any(v.strip() for v in extra):
            hint = " (a comma used as decimal separator?)" if delimiter == "," else ""
            problems.append(Problem(str(path), f"{len(values)} fields but the header has {len(header)}{hint}",
                                    line=line_number))
            continue
        row = {name: (values[i].strip() if i < len(values) else "") for i, name in enumerate(header)}
        rows.append((line_number, row))
    if problems:
        raise InputError(problems)
    return header, rows


def parse_float(text: str, file: str | Path, line: int | None, field: str, max_abs: float = 1e9) -> float | None:
    """Parse a coordinate-like number; '' gives None; non-numeric, NaN, inf or beyond ``max_abs`` raise InputError."""
    text = text.strip()
    if text == "":
        return None
    try:
        if "_" in text:  # Python's float() accepts 1_000; a CSV number never has one
            raise ValueError(text)
        value = float(text)
    except ValueError:
        raise InputError(Problem(str(file), f"'{text}' is not a number", line=line, field=field)) from None
    if not math.isfinite(value):
        raise InputError(Problem(str(file), f"'{text}' is not a finite number", line=line, field=field))
    if abs(value) > max_abs:
        raise InputError(Problem(str(file), f"{text} is out of range (|value| above {max_abs:g})", line=line,
                                 field=field))
    return value


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs are ordinary shared files
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write bytes atomically (a reader never sees half a file)."""
    path = Path(path)
    _atomic_write_bytes(path, data)
    return path


def format_cell(value: Any) -> str:
    """CSV cell text: None and NaN are empty (never 'nan'), floats with 10 significant digits."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if not math.isfinite(value):
            return ""
        return f"{value:.10g}"
    if isinstance(value, (list, tuple)):
        return ";".join(format_cell(v) for v in value)
    return str(value)


def write_table(path: str | Path, rows: Iterable[dict[str, Any]], columns: Sequence[str]) -> Path:
    """Write dict rows as UTF-8 CSV with the given column order, atomically."""
    import io

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([format_cell(row.get(c)) for c in columns])
    return write_bytes(path, buffer.getvalue().encode("utf-8"))


def _json_default(value: Any) -> Any:
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _finite_or_none(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    return value


def to_jsonable(value: Any) -> Any:
    """Plain JSON types with NaN/inf as null (JSON has no NaN)."""
    return _finite_or_none(json.loads(json.dumps(value, default=_json_default)))


def write_json(path: str | Path, data: Any) -> Path:
    """Write JSON (sorted keys, NaN as null) atomically."""
    text = json.dumps(to_jsonable(data), indent=2, sort_keys=True, allow_nan=False)
    return write_bytes(path, (text + "\n").encode("utf-8"))


def read_json(path: str | Path) -> dict[str, Any]:
    """Read a JSON object; InputError naming the file and the line of a syntax error."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8-sig"))
    except FileNotFoundError:
        raise InputError(Problem(str(path), "file not found")) from None
    except UnicodeDecodeError:
        raise InputError(Problem(str(path), "is not UTF-8 text")) from None
    except json.JSONDecodeError as exc:
        raise InputError(Problem(str(path), f"is not valid JSON: {exc.msg}", line=exc.lineno)) from None
    except OSError as exc:
        raise InputError(Problem(str(path), f"cannot be read: {exc.strerror}")) from None
    if not isinstance(data, dict):
        raise InputError(Problem(str(path), "must hold a JSON object ({...})"))
    return data


def sha256_of(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (for provenance in result.json)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()
