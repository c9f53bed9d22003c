"""The output directory of a sweep (README.md, "Output").

Layout::

    DIR/manifest.json                    what ran, how far it got, how fast
    DIR/scenarios/part-NNNNN.parquet     one file per finished chunk (chunk index NNNNN)
    DIR/traces/scenario-KKKKKKK.parquet  recorded traces (long format), if asked

Every file is written under a temporary name in its own directory (a leading
``.`` and a ``.tmp`` suffix, which pyarrow's dataset reader skips) and then
renamed with :func:`os.replace`, so a reader — or ``--resume`` after a crash —
only ever sees complete files.

The scenario table's columns: ``scenario_id`` (int64), ``case`` (dictionary of
all the run's case names, in case order), ``point_id``, ``replicate`` (int64),
``seed`` (uint64), one float64 column per swept key (its dotted path), the
metrics of the README's metric table in ``METRIC_NAMES`` order — those of
``metrics.columns`` only, when the config gives it (``Config.metric_columns``;
the manifest's ``"metrics"`` lists them) — ``status`` (dictionary "ok" /
"diverged") and ``diverged_at`` (s; NaN when ok). Units are in each Arrow
field's metadata under ``b"unit"``, definitions under ``b"definition"``.
"""

from __future__ import annotations

import datetime as _dt
import errno
import hashlib
import itertools
import json
import math
import os
import re
import shutil
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from mrsweep import _core
from mrsweep.config import schema
from mrsweep.errors import ConfigError, MrsweepWarning, OutputError, OutputPathError
from mrsweep.lock import LOCK_NAME

if TYPE_CHECKING:
    import pandas as pd

MANIFEST = "manifest.json"
SCENARIOS = "scenarios"
TRACES = "traces"
#: What mrsweep writes into an output directory (all that --overwrite removes).
OWNED = (SCENARIOS, TRACES, MANIFEST)
MANIFEST_FORMAT = 1

METRIC_NAMES: tuple[str, ...] = tuple(_core.METRIC_NAMES)
METRIC_UNITS: dict[str, str] = dict(zip(_core.METRIC_NAMES, _core.METRIC_UNITS))
#: One-line definition of each metric (the core's; Arrow field metadata).
METRIC_DEFINITIONS: dict[str, str] = dict(zip(_core.METRIC_NAMES, _core.METRIC_DEFINITIONS))
#: The metric a summary, report or tuner minimises unless told otherwise.
DEFAULT_OBJECTIVE = "z2_abs_integral"
STATUS_NAMES: tuple[str, ...] = ("ok", "diverged")
ID_COLUMNS: tuple[str, ...] = ("scenario_id", "case", "point_id", "replicate", "seed")

_PART_RE = re.compile(r"^part-(\d+)\.parquet$")
_TRACE_RE = re.compile(r"^scenario-(\d+)\.parquet$")


# ---------------------------------------------------------------- units


def command_unit(options: Mapping[str, str]) -> str:
    """The damper's command unit (the core's, for the case's model)."""
    return schema.command_unit(options) or "command"


def _agreed(values: set[str]) -> str:
    return values.pop() if len(values) == 1 else ""


def key_unit(key: str, cases: Iterable[Any] = ()) -> str:
    """Unit of a dotted parameter key ("" when unknown).

    Controller gains depend on the damper's command unit and the measured
    signal; the cases that have the key decide (\"\" if they disagree).
    """
    cases = list(cases)
    found = {schema.key_unit_in(key, c.options) for c in cases if key in c.params}
    return _agreed(found or {schema.key_unit_in(key, {})})


def metric_units(cases: Iterable[Any] = ()) -> dict[str, str]:
    """Units of the metric columns; ``cmd_mean`` in the damper's command unit when
    every case uses the same damper model."""
    units = dict(METRIC_UNITS)
    cmd = {command_unit(c.options) for c in cases}
    if len(cmd) == 1:
        units["cmd_mean"] = cmd.pop()
    return units


# ---------------------------------------------------------------- schema


def _field(
    name: str, typ: pa.DataType, unit: str | None = None, definition: str | None = None
) -> pa.Field:
    meta = {b"unit": unit.encode()} if unit is not None else None
    if meta is not None and definition is not None:
        meta[b"definition"] = definition.encode()
    return pa.field(name, typ, nullable=False, metadata=meta)


def scenario_schema(cfg: Any) -> pa.Schema:
    """The Arrow schema of every ``scenarios/part-*.parquet`` of ``cfg``."""
    dict_type = pa.dictionary(pa.int32(), pa.string())
    fields = [
        _field("scenario_id", pa.int64(), ""),
        _field("case", dict_type, ""),
        _field("point_id", pa.int64(), ""),
        _field("replicate", pa.int64(), ""),
        _field("seed", pa.uint64(), ""),
    ]
    fields += [_field(k, pa.float64(), key_unit(k, cfg.cases)) for k in cfg.swept_keys]
    units = metric_units(cfg.cases)
    fields += [
        _field(m, pa.float64(), units[m], METRIC_DEFINITIONS[m]) for m in metric_columns(cfg)
    ]
    fields += [_field("status", dict_type, ""), _field("diverged_at", pa.float64(), "s")]
    meta = {
        b"mrsweep.config_hash": cfg.hash.encode(),
        b"mrsweep.name": cfg.name.encode(),
    }
    return pa.schema(fields, metadata=meta)


def _numeric(values: Any, dtype: Any, arrow_type: pa.DataType) -> pa.Array:
    """A numpy column as an Arrow array, zero-copy from its buffer.

    pa.array() would do the same but imports pandas on its first call (to
    check for pandas objects): ~0.25 s of every `mrsweep run`.
    """
    arr = np.ascontiguousarray(values, dtype=dtype)
    return pa.Array.from_buffers(arrow_type, len(arr), [None, pa.py_buffer(arr)])


def _column_numpy(col: pa.Array | pa.ChunkedArray) -> np.ndarray:
    """A null-free primitive Arrow column as numpy, from its buffer (Arrow's
    own to_numpy imports pandas: ~0.25 s of a short `mrsweep run`)."""
    arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    if arr.null_count:
        return np.asarray(arr.to_pylist(), dtype=np.float64)
    dtype = _NUMPY_OF[arr.type]
    return np.frombuffer(
        arr.buffers()[1], dtype=dtype, count=len(arr), offset=arr.offset * dtype.itemsize
    )


_NUMPY_OF = {
    pa.int32(): np.dtype(np.int32),
    pa.int64(): np.dtype(np.int64),
    pa.uint64(): np.dtype(np.uint64),
    pa.float64(): np.dtype(np.float64),
}


def _strings(names: list[str]) -> pa.Array:
    """A small list of names as an Arrow string array, without pandas."""
    data = [n.encode() for n in names]
    offsets = np.zeros(len(data) + 1, dtype=np.int32)
    offsets[1:] = np.cumsum([len(d) for d in data])
    return pa.Array.from_buffers(
        pa.string(), len(data), [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(data))]
    )


def metric_columns(cfg: Any) -> tuple[str, ...]:
    """The metric columns ``cfg`` writes (``metrics.columns``; every metric by default)."""
    return tuple(getattr(cfg, "metric_columns", METRIC_NAMES))


def written_metrics(manifest: Mapping[str, Any]) -> tuple[str, ...]:
    """The metric columns a run's tables hold (its manifest's ``"metrics"``)."""
    return tuple(manifest.get("metrics", METRIC_NAMES))


def pick_objective(objective: str | None, present: Iterable[str], key: str = "--objective") -> str:
    """The metric a summary, report or tuner minimises: ``objective`` when
    given (a ConfigError naming ``key`` unless the run writes it), else
    DEFAULT_OBJECTIVE, or the first column written when the run has not it."""
    present = tuple(present)
    if objective is None:
        return DEFAULT_OBJECTIVE if DEFAULT_OBJECTIVE in present or not present else present[0]
    if objective not in METRIC_NAMES:
        raise ConfigError(key, f"must be one of {', '.join(METRIC_NAMES)}, got {objective!r}")
    if objective not in present:
        raise ConfigError(
            key,
            f"{objective!r} is not among the metric columns computed (metrics.columns = "
            f"[{', '.join(present)}]): add it there or pick one of those",
        )
    return objective


class TableBuilder:
    """Builds a chunk's Arrow table from its ids and the core's output columns."""

    def __init__(self, cfg: Any) -> None:
        self.cfg = cfg
        self.schema = scenario_schema(cfg)
        self.keys = list(cfg.swept_keys)
        self.case_names = _strings([c.name for c in cfg.cases])
        self.case_pos = {id(c): i for i, c in enumerate(cfg.cases)}
        self.status_names = _strings(list(STATUS_NAMES))
        self.metrics = metric_columns(cfg)

    def table(self, chunk: Any, out: Mapping[str, Any]) -> pa.Table:
        n = len(chunk)
        pos = self.case_pos[id(chunk.case)]
        case = pa.DictionaryArray.from_arrays(
            _numeric(np.full(n, pos), np.int32, pa.int32()), self.case_names
        )
        status = np.asarray(out["status"], dtype=np.uint8)
        if status.size and status.max() >= len(STATUS_NAMES):
            raise RuntimeError(f"the core returned an unknown status code {int(status.max())}")
        status_arr = pa.DictionaryArray.from_arrays(
            _numeric(status, np.int32, pa.int32()), self.status_names
        )
        swept = chunk.swept(self.keys)
        cols: list[pa.Array] = [
            _numeric(chunk.ids, np.int64, pa.int64()),
            case,
            _numeric(chunk.point_id, np.int64, pa.int64()),
            _numeric(chunk.replicate, np.int64, pa.int64()),
            _numeric(chunk.seed, np.uint64, pa.uint64()),
        ]
        cols += [_numeric(swept[k], np.float64, pa.float64()) for k in self.keys]
        for m in self.metrics:
            col = np.asarray(out[m], dtype=np.float64)
            if col.shape != (n,):
                raise RuntimeError(f"the core returned {col.shape} values of {m} for {n} scenarios")
            cols.append(_numeric(col, np.float64, pa.float64()))
        cols += [status_arr, _numeric(out["diverged_at"], np.float64, pa.float64())]
        return pa.Table.from_arrays(cols, schema=self.schema)


# ---------------------------------------------------------------- atomic writes


def tmp_name(path: Path) -> Path:
    """The temporary sibling ``.NAME.tmp`` a file is written to before its rename."""
    return path.with_name(f".{path.name}.tmp")


def is_tmp(name: str) -> bool:
    return name.startswith(".") and name.endswith(".tmp")


def content_digest(data: bytes | memoryview | pa.Buffer) -> str:
    """The content hash a part is recorded under in the manifest."""
    return "blake2b-128:" + hashlib.blake2b(memoryview(data), digest_size=16).hexdigest()


def file_digest(path: Path) -> str:
    h = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            h.update(block)
    return "blake2b-128:" + h.hexdigest()


def write_parquet_atomic(table: pa.Table, path: Path) -> str:
    """Write ``table`` to ``path`` (Parquet with CRC32 page checksums) through a
    temporary file and a rename; returns the file's content digest."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, write_page_checksum=True)
    data = sink.getvalue()
    tmp = tmp_name(path)
    try:
        with open(tmp, "wb") as fh:
            fh.write(memoryview(data))
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return content_digest(data)


#: A manifest file is padded with trailing spaces (valid JSON) to a whole number
#: of these blocks, one spare: on a full disk its status and error still fit in
#: place (Manifest.write).
MANIFEST_SLACK = 4096


def _json_text(obj: Any, pad_to: int = 0, compact: bool = False) -> str:
    # Strict JSON (readable by jq, JavaScript, ...): see _jsonable for ±inf and NaN.
    if compact:
        text = json.dumps(_jsonable(obj), separators=(",", ":"), allow_nan=False) + "\n"
    else:
        text = json.dumps(_jsonable(obj), indent=2, allow_nan=False) + "\n"
    if pad_to:
        n = len(text.encode("utf-8"))
        text += " " * (pad_to - n % pad_to + pad_to)
    return text


def write_json_atomic(obj: Any, path: Path, pad_to: int = 0) -> None:
    tmp = tmp_name(path)
    text = _json_text(obj, pad_to)
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _jsonable(obj: Any) -> Any:
    """Strict JSON types: numpy scalars and arrays unwrapped, paths as strings, and
    non-finite floats (an idealised damper's ``beta_min = -inf``) as the strings
    "inf", "-inf", "nan" — no config option takes those strings, so a reader turns
    them back into floats before ``load_config(manifest["config"])``."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return "nan" if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    if isinstance(obj, Path):
        return str(obj)
    return obj


def now_iso() -> str:
    return _dt.datetime.now(_dt.UTC).astimezone().isoformat(timespec="seconds")


# ---------------------------------------------------------------- names


def part_width(n_chunks: int) -> int:
    """Digits of the part index: at least 5, more for runs of more chunks, so the
    files of one run sort in chunk order."""
    return max(5, len(str(max(n_chunks - 1, 0))))


def part_path(root: Path, index: int, n_chunks: int) -> Path:
    return root / SCENARIOS / f"part-{index:0{part_width(n_chunks)}d}.parquet"


def trace_path(root: Path, scenario: int) -> Path:
    return root / TRACES / f"scenario-{scenario:07d}.parquet"


# ---------------------------------------------------------------- manifest


def read_manifest(root: Path) -> dict[str, Any]:
    path = Path(root) / MANIFEST
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(
            "run.output", f"{str(root)!r} has no {MANIFEST}: not an mrsweep output"
        ) from None
    except (OSError, ValueError) as e:
        raise ConfigError("run.output", f"cannot read {str(path)!r}: {e}") from None


@dataclass
class Manifest:
    """The ``manifest.json`` of a run, rewritten atomically as the run goes."""

    root: Path
    data: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def new(
        cls,
        root: Path,
        cfg: Any,
        *,
        chunk_size: int,
        n_chunks: int,
        backend: str,
        jobs: int,
        scheduler: str | None,
        warnings_: list[str],
    ) -> Manifest:
        import mrsweep

        data = {
            "format": MANIFEST_FORMAT,
            "mrsweep_version": mrsweep.__version__,
            "name": cfg.name,
            "config_hash": cfg.hash,
            "source": str(cfg.source) if cfg.source is not None else None,
            "config": cfg.resolved,
            "scenarios": cfg.n_scenarios,
            "cases": [
                {"name": c.name, "first_id": c.first_id, "n_scenarios": c.n_scenarios}
                for c in cfg.cases
            ],
            "swept_keys": list(cfg.swept_keys),
            "metrics": list(metric_columns(cfg)),
            "units": {
                **{k: key_unit(k, cfg.cases) for k in cfg.swept_keys},
                **{m: u for m, u in metric_units(cfg.cases).items() if m in metric_columns(cfg)},
                "diverged_at": "s",
            },
            "chunk_size": chunk_size,
            "chunks": {"total": n_chunks, "done": 0},
            "parts": {},
            "scenarios_done": 0,
            "record": {"scenarios": list(cfg.record_scenarios), "every": cfg.record_every},
            "backend": backend,
            "jobs": jobs,
            "scheduler": scheduler,
            "status": "running",
            "sessions": 0,
            "timings": {},
            "warnings": list(warnings_),
            "error": None,
        }
        return cls(Path(root), data)

    def write(self) -> None:
        path = self.root / MANIFEST
        try:
            write_json_atomic(self.data, path, pad_to=MANIFEST_SLACK)
        except OSError as e:
            if e.errno not in (errno.ENOSPC, errno.EDQUOT) or not path.is_file():
                raise
            # A full disk: the temporary copy found no room, but the manifest's
            # own blocks are there, with a spare one; rewriting it in place,
            # within its size, is what lets a failed run say so (and why).
            size = path.stat().st_size
            for compact in (False, True):
                data = _json_text(self.data, compact=compact).encode("utf-8")
                if len(data) <= size:
                    break
            else:
                raise  # it would not fit: keep the last complete manifest
            data += b" " * (size - len(data))
            fd = os.open(path, os.O_WRONLY)
            try:
                view = memoryview(data)
                while view:
                    view = view[os.pwrite(fd, view, len(data) - len(view)) :]
                os.fsync(fd)
            finally:
                os.close(fd)


# ---------------------------------------------------------------- directory states


def is_mrsweep_output(root: Path) -> bool:
    return (Path(root) / MANIFEST).is_file()


def check_output(root: Path, *, resume: bool, overwrite: bool) -> str:
    """What a run may do with ``root``, decided without writing anything.

    Returns "new" (absent or empty), "overwrite" or "resume"; raises
    ConfigError("run.output", ...) when the directory may not be used.
    """
    root = Path(root)
    if resume and overwrite:
        raise ConfigError("run.output", "--resume and --overwrite exclude each other")
    if root.exists() and not root.is_dir():
        raise OutputPathError("run.output", f"{str(root)!r} exists and is not a directory")
    exists = root.is_dir()
    empty = exists and all(p.name == LOCK_NAME for p in root.iterdir())
    if resume:
        if not exists or not is_mrsweep_output(root):
            raise ConfigError(
                "run.output",
                f"nothing to resume: {str(root)!r} holds no mrsweep run ({MANIFEST} missing)",
            )
        return "resume"
    if not exists or empty:
        return "new"
    if overwrite:
        return "overwrite"
    what = "an mrsweep run" if is_mrsweep_output(root) else "files"
    raise ConfigError(
        "run.output",
        f"{str(root)!r} already exists and holds {what}; use --resume to continue it, "
        "--overwrite to replace it, or -o for another directory",
    )


def _nearest_existing(path: Path) -> Path:
    p = Path(os.path.abspath(path))
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def check_dir_target(root: Path, key: str) -> None:
    """A directory mrsweep is about to create or write: refused up front (an
    OutputPathError naming ``key``) when a part of its path is a file, or when the
    first existing directory on the path is not writable."""
    root = Path(root)
    anc = _nearest_existing(root)
    if not anc.is_dir():
        what = (
            "is not a directory"
            if anc != Path(os.path.abspath(root))
            else "exists and is not a directory"
        )
        raise OutputPathError(key, f"cannot write {str(root)!r}: {str(anc)!r} {what}")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise OutputPathError(key, f"cannot write {str(root)!r}: {str(anc)!r} is not writable")


def check_file_target(path: Path, key: str, *, overwrite: bool = True) -> None:
    """A file mrsweep is about to write, checked before any simulation: its
    directory exists and is writable, and it is not a directory (nor, unless
    ``overwrite``, an existing file)."""
    path = Path(path)
    parent = Path(os.path.abspath(path)).parent
    if path.is_dir():
        raise OutputPathError(key, f"{str(path)!r} is a directory")
    if not parent.is_dir():
        anc = _nearest_existing(parent)
        why = "does not exist" if anc.is_dir() else f"is not a directory ({str(anc)!r} is a file)"
        raise OutputPathError(
            key, f"cannot write {str(path)!r}: the directory {str(parent)!r} {why}"
        )
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputPathError(key, f"cannot write {str(path)!r}: {str(parent)!r} is not writable")
    if not overwrite and os.path.lexists(path):
        raise ConfigError(key, f"{str(path)!r} already exists; use --overwrite to replace it")


def clear_output(root: Path) -> None:
    """Remove what mrsweep wrote in ``root`` (scenarios/, traces/, manifest.json and
    their temporary files); anything else the user put there stays."""
    root = Path(root)
    for name in OWNED:
        p = root / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        elif p.exists() or p.is_symlink():
            p.unlink()
        tmp_name(p).unlink(missing_ok=True)


def remove_stray(directory: Path, keep: set[str]) -> list[str]:
    """Delete temporary files and part/trace files not in ``keep`` from ``directory``."""
    removed = []
    if not directory.is_dir():
        return removed
    for p in directory.iterdir():
        name = p.name
        ours = _PART_RE.match(name) or _TRACE_RE.match(name)
        stray = is_tmp(name) or (ours and name not in keep)
        if stray and (p.is_file() or p.is_symlink()):
            p.unlink(missing_ok=True)
            removed.append(name)
    return removed


def part_ok(path: Path, start: int, stop: int, schema: pa.Schema) -> bool:
    """A finished part of scenarios ``start <= id < stop``: readable Parquet with
    the expected columns, row count and scenario ids (from the column statistics
    when present, else read)."""
    try:
        meta = pq.read_metadata(path)
        if meta.num_rows != stop - start:
            return False
        got = meta.schema.to_arrow_schema()
        if got.names != schema.names or any(a.type != b.type for a, b in zip(got, schema)):
            return False
        lo, hi = _id_range(path, meta)
    except (OSError, ValueError, pa.ArrowException):  # unreadable, truncated, not Parquet
        return False
    return (lo, hi) == (start, stop - 1)


def _id_range(path: Path, meta: pq.FileMetaData) -> tuple[int, int]:
    col = meta.schema.names.index("scenario_id")
    lo, hi = [], []
    for g in range(meta.num_row_groups):
        st = meta.row_group(g).column(col).statistics
        if st is None or not st.has_min_max:
            ids = pq.ParquetFile(path).read(columns=["scenario_id"]).column(0).to_numpy()
            return int(ids.min()), int(ids.max())
        lo.append(st.min)
        hi.append(st.max)
    return int(min(lo)), int(max(hi))


def trace_ok(path: Path) -> bool:
    try:
        return pq.read_metadata(path).num_rows >= 0
    except (OSError, ValueError, pa.ArrowException):
        return False


# ---------------------------------------------------------------- reading


def _scenarios_dir(root: Path) -> Path:
    root = Path(root)
    if (root / SCENARIOS).is_dir():
        return root / SCENARIOS
    if root.is_dir() and root.name == SCENARIOS:
        return root
    raise FileNotFoundError(f"{str(root)!r} holds no {SCENARIOS}/ directory: not an mrsweep output")


def part_files(root: Path) -> list[Path]:
    d = _scenarios_dir(root)
    return sorted(
        (p for p in d.iterdir() if _PART_RE.match(p.name)),
        key=lambda p: int(_PART_RE.match(p.name)[1]),
    )


def manifest_plan(manifest: Mapping[str, Any]) -> Any:
    """The run's chunk plan, from its manifest alone (cases and chunk size)."""
    from mrsweep.grid import ChunkPlan

    try:
        spans = [(int(c["first_id"]), int(c["n_scenarios"])) for c in manifest["cases"]]
        return ChunkPlan(spans, int(manifest["chunk_size"]))
    except (KeyError, TypeError, ValueError) as e:
        raise ConfigError(
            "run.output", f"manifest.json has no valid cases/chunk_size: {e}"
        ) from None


@dataclass
class PartCheck:
    """What :func:`check_parts` found in ``scenarios/``."""

    total: int  # chunks of the run
    good: dict[int, Path]  # chunk index -> part that passed
    bad: dict[Path, str]  # part -> why it fails
    scenarios: int  # rows of the good parts

    @property
    def missing(self) -> int:
        return self.total - len(self.good)


def part_problem(
    path: Path,
    start: int,
    stop: int,
    config_hash: str | None,
    *,
    digest: str | None = None,
    deep: bool = False,
    names: list[str] | None = None,
) -> str | None:
    """Why the part of scenarios ``start <= id < stop`` is not this run's (None: it
    is). Always: readable footer, row count, the config hash in its schema and its
    id range. ``deep``: also the content digest (when recorded) and a full read
    that verifies every page checksum and every scenario id."""
    try:
        meta = pq.read_metadata(path)
        kv = meta.metadata or {}
        got_hash = kv.get(b"mrsweep.config_hash", b"").decode()
        if config_hash is not None and got_hash != config_hash:
            return f"it belongs to another config (hash {got_hash[:12] or 'none'})"
        if meta.num_rows != stop - start:
            return f"it has {meta.num_rows} rows, its chunk {stop - start}"
        if names is not None and meta.schema.to_arrow_schema().names != names:
            return "its columns differ from the run's"
        if _id_range(path, meta) != (start, stop - 1):
            return f"its scenario ids are not {start}..{stop - 1}"
        if deep and digest is not None and file_digest(path) != digest:
            return "its content hash differs from the manifest's (the file was changed)"
        if deep:
            t = pq.ParquetFile(path, page_checksum_verification=True).read()
            ids = _column_numpy(t.column("scenario_id"))
            if not np.array_equal(ids, np.arange(start, stop, dtype=np.int64)):
                return f"its scenario ids are not {start}..{stop - 1}"
    except (OSError, ValueError, pa.ArrowException) as e:  # truncated, not Parquet, bad CRC
        return f"it is unreadable ({_reason(e)})"
    return None


def _reason(e: BaseException) -> str:
    text = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
    return text.strip().splitlines()[0] if text.strip() else type(e).__name__


def check_parts(root: Path, manifest: Mapping[str, Any], *, deep: bool = False) -> PartCheck:
    """Check every ``scenarios/part-*.parquet`` against the manifest: its index
    names a chunk of the run, and :func:`part_problem` finds nothing."""
    plan = manifest_plan(manifest)
    digests = manifest.get("parts") or {}
    config_hash = manifest.get("config_hash")
    good: dict[int, Path] = {}
    bad: dict[Path, str] = {}
    rows = 0
    d = Path(root) / SCENARIOS
    if d.is_dir():
        for p in part_files(root):
            i = int(_PART_RE.match(p.name)[1])
            if i >= len(plan) or p.name != part_path(root, i, len(plan)).name:
                bad[p] = f"the run has no chunk {i}"
                continue
            a, b = plan[i]
            why = part_problem(p, a, b, config_hash, digest=digests.get(p.name), deep=deep)
            if why is None:
                good[i] = p
                rows += b - a
            else:
                bad[p] = why
    return PartCheck(len(plan), good, bad, rows)


def _table_columns(manifest: Mapping[str, Any]) -> list[str]:
    return [
        *ID_COLUMNS,
        *manifest.get("swept_keys", []),
        *written_metrics(manifest),
        "status",
        "diverged_at",
    ]


def read_results(
    root: str | os.PathLike[str],
    columns: str | Iterable[str] | None = None,
    allow_partial: bool = False,
) -> pd.DataFrame:
    """The scenario table of a run as a pandas DataFrame sorted by scenario_id.

    ``columns`` reads only those columns (one name or several; scenario_id is
    always included). Every part is checked against the manifest (config hash,
    row count, scenario ids; page checksums while reading): a directory that
    mixes parts of another config, or holds a damaged part, raises
    :class:`~mrsweep.errors.OutputError`. So does a run that is not complete,
    unless ``allow_partial=True``: then the table holds the finished chunks,
    with a MrsweepWarning saying how many.
    """
    root = Path(root)
    base = root.parent if root.name == SCENARIOS and not (root / MANIFEST).exists() else root
    where = str(base)
    manifest = read_manifest(base)
    if isinstance(columns, str):
        columns = [columns]
    known = _table_columns(manifest)
    if columns is not None:
        columns = list(columns)
        unknown = [c for c in columns if c not in known]
        if unknown:
            raise ConfigError(
                "columns",
                f"no column {unknown[0]!r} in the table; it has: {', '.join(known)}",
            )
        if "scenario_id" not in columns:
            columns = ["scenario_id", *columns]
    found = check_parts(base, manifest)
    if found.bad:
        p, why = next(iter(found.bad.items()))
        more = f" (and {len(found.bad) - 1} more)" if len(found.bad) > 1 else ""
        raise OutputError(
            where,
            f"{p.name} does not belong to this run: {why}{more}; run `mrsweep verify {where}`, "
            "then `mrsweep run CONFIG -o DIR --resume` to recompute it",
        )
    status = manifest.get("status")
    partial = status != "complete" or found.missing > 0
    if partial:
        text = (
            f"the run is {status!r}: {len(found.good)} of {found.total} chunks "
            f"({found.scenarios} of {manifest.get('scenarios')} scenarios) are written"
        )
        if not allow_partial:
            raise OutputError(
                where,
                f"{text}; finish it with `mrsweep run CONFIG -o DIR --resume`, or read the "
                "finished chunks with read_results(..., allow_partial=True)",
            )
        warnings.warn(f"{where!r}: {text}", MrsweepWarning, stacklevel=2)
    files = [found.good[i] for i in sorted(found.good)]
    if not files:
        raise OutputError(where, "holds no finished scenario parts yet")
    try:
        frame = pq.read_table(
            [str(p) for p in files], columns=columns, page_checksum_verification=True
        ).to_pandas()
    except (OSError, pa.ArrowException) as e:
        raise OutputError(
            where, f"a part is damaged ({_reason(e)}); run `mrsweep verify {where}`"
        ) from None
    frame = frame.sort_values("scenario_id", kind="stable", ignore_index=True)
    return frame


def verify_output(root: Path) -> tuple[list[str], PartCheck, dict[str, Any]]:
    """Check a finished output directory in full (``mrsweep verify``): every
    part's content hash, page checksums, config hash and scenario ids, every
    chunk present, every recorded trace readable. Returns the problems found."""
    root = Path(root)
    manifest = read_manifest(root)
    found = check_parts(root, manifest, deep=True)
    problems = [f"{p.name}: {why}" for p, why in found.bad.items()]
    if found.missing:
        plan = manifest_plan(manifest)
        absent = (
            part_path(root, i, len(plan)).name for i in range(len(plan)) if i not in found.good
        )
        first = list(itertools.islice(absent, 5))
        shown = ", ".join(first) + (", ..." if found.missing > 5 else "")
        problems.append(f"{found.missing} of {found.total} parts missing or bad: {shown}")
    if manifest.get("status") != "complete":
        problems.append(f"the manifest says the run is {manifest.get('status')!r}")
    for k in (manifest.get("record") or {}).get("scenarios", []):
        tp = trace_path(root, int(k))
        try:
            pq.ParquetFile(tp, page_checksum_verification=True).read()
        except (OSError, ValueError, pa.ArrowException) as e:
            problems.append(f"{TRACES}/{tp.name}: {_reason(e)}")
    return problems, found, manifest


# ---------------------------------------------------------------- summary


@dataclass
class Summary:
    scenarios: int
    diverged: int
    objective: str
    best: dict[str, Any] | None  # scenario_id, case, value, swept values
    manifest: dict[str, Any]


def summarize(root: Path, objective: str | None = DEFAULT_OBJECTIVE) -> Summary:
    """Counts and the best scenario (lowest ``objective`` among "ok" ones), read
    part by part so memory stays flat. ``objective`` must be a column the run
    wrote; None: DEFAULT_OBJECTIVE, or the run's first metric column without it."""
    if objective is not None and objective not in METRIC_NAMES:
        raise ConfigError(
            "objective", f"must be one of {', '.join(METRIC_NAMES)}, got {objective!r}"
        )
    root = Path(root)
    manifest = read_manifest(root)
    objective = pick_objective(objective, written_metrics(manifest), "objective")
    swept = list(manifest.get("swept_keys", []))
    n = diverged = 0
    best: dict[str, Any] | None = None
    for p in part_files(root):
        t = pq.ParquetFile(p).read(columns=["scenario_id", "status", objective])
        n += t.num_rows
        status = t.column("status").combine_chunks()
        codes = _column_numpy(status.indices)
        names = status.dictionary.to_pylist()
        ok_code = names.index("ok") if "ok" in names else -1
        diverged += int(np.count_nonzero(codes != ok_code))
        vals = _column_numpy(t.column(objective))
        ids = _column_numpy(t.column("scenario_id"))
        mask = (codes == ok_code) & np.isfinite(vals)
        if not mask.any():
            continue
        cand = np.flatnonzero(mask)
        # lowest value; ties go to the lowest scenario id (independent of chunking)
        order = np.lexsort((ids[cand], vals[cand]))
        i = int(cand[order[0]])
        v, k = float(vals[i]), int(ids[i])
        if best is None or (v, k) < (best["value"], best["scenario_id"]):
            row = pq.ParquetFile(p).read(columns=["case", *swept]).slice(i, 1).to_pylist()[0]
            best = {
                "scenario_id": k,
                "value": v,
                "case": row["case"],
                "swept": {s: row[s] for s in swept},
            }
    return Summary(n, diverged, objective, best, manifest)


def format_summary(s: Summary) -> str:
    """The few lines ``mrsweep run`` prints when it is done."""
    m = s.manifest
    t = m.get("timings", {})
    wall = t.get("wall_seconds")
    rate = t.get("scenario_steps_per_second")
    computed = t.get("scenarios_computed")
    timing = ""
    if isinstance(wall, int | float):
        timing = f" in {wall:.2f} s"
        if isinstance(rate, int | float) and rate > 0:
            timing += f" ({rate / 1e6:.3g} M scenario-steps/s)"
    head = f"{s.scenarios} scenarios ({m.get('status', '?')})"
    if isinstance(computed, int) and computed != s.scenarios:
        head += f"; {computed} computed in this session{timing}"
    else:
        head += timing
    lines = [head + f"; {s.diverged} diverged"]
    unit = m.get("units", {}).get(s.objective, METRIC_UNITS.get(s.objective, ""))
    if s.best is None:
        lines.append(f"best by {s.objective}: none (no scenario finished ok)")
    else:
        b = s.best
        vals = ", ".join(
            f"{k} = {v:.6g}"
            for k, v in b["swept"].items()
            if v is not None and not (isinstance(v, float) and math.isnan(v))
        )
        lines.append(
            f"best by {s.objective}: {b['value']:.6g} {unit}".rstrip()
            + f" — scenario {b['scenario_id']}, case {b['case']!r}"
            + (f", {vals}" if vals else "")
        )
    return "\n".join(lines)
