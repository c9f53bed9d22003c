"""Recorded signals: the base motion's columns t, z0 (and v0), or a force's
t, f, of a CSV or Parquet file named by a path key, and the file's sha256
(part of the config hash)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from mrsweep.errors import ConfigError

#: Per section: the required columns, then the optional ones.
RECORDED_COLUMNS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "disturbance": (("t", "z0"), ("v0",)),
    "force": (("t", "f"), ()),
}


def load_recorded(
    path: Path,
    key: str,
    columns: tuple[tuple[str, ...], tuple[str, ...]] = RECORDED_COLUMNS["disturbance"],
) -> tuple[dict[str, np.ndarray], str]:
    """The columns (required, optional) of a CSV/Parquet record, and the
    file's sha256."""
    required, optional = columns
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".parquet", ".pq"):
        raise ConfigError(key, f"must be a .csv or .parquet file, got {path.name!r}")
    if path.exists() and not path.is_file():  # a FIFO or device would block the read
        raise ConfigError(key, f"{str(path)!r} is not a regular file")
    try:
        data = path.read_bytes()
    except (OSError, ValueError) as e:
        reason = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
        raise ConfigError(key, f"cannot read {str(path)!r}: {reason}") from None
    import io

    import pandas as pd  # lazily: only recorded disturbances need it

    try:
        buf = io.BytesIO(data)
        frame = pd.read_csv(buf) if suffix == ".csv" else pd.read_parquet(buf)
    except Exception as e:  # noqa: BLE001 -- any parser failure is a malformed file, i.e. a config error
        raise ConfigError(key, f"cannot parse {path.name!r}: {type(e).__name__}: {e}") from None
    cols = [str(c).strip() for c in frame.columns]
    frame.columns = cols
    for c in required:
        if c not in cols:
            raise ConfigError(
                key, f"{path.name!r} has no column {c!r} (columns: {', '.join(cols)})"
            )
    if len(frame) < 2:
        raise ConfigError(key, f"{path.name!r} needs at least 2 rows, has {len(frame)}")
    arrays: dict[str, np.ndarray] = {}
    for c in (*required, *optional):
        if c not in cols:
            continue
        try:
            a = np.ascontiguousarray(pd.to_numeric(frame[c], errors="raise"), dtype=np.float64)
        except (ValueError, TypeError):
            raise ConfigError(key, f"{path.name!r}: column {c!r} must be numeric") from None
        bad = ~np.isfinite(a)
        if bad.any():
            raise ConfigError(
                key,
                f"{path.name!r}: column {c!r} has a NaN or non-finite value at row {int(np.argmax(bad))}",
            )
        a.flags.writeable = False
        arrays[c] = a
    dt = np.diff(arrays["t"])
    if (dt <= 0).any():
        row = int(np.argmax(dt <= 0)) + 1
        raise ConfigError(key, f"{path.name!r}: t must be strictly increasing (row {row})")
    return arrays, hashlib.sha256(data).hexdigest()
