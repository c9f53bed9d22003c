"""Sweep expansion: scenario ids, seeds and per-scenario parameter columns (the README's Config).

Scenario ids
    ``0..N-1``, enumerated case by case (in file order), then grid point, then
    replicate (fastest)::

        id = case.first_id + point_id * replications + replicate

    ``point_id`` is row-major over the case's grid axes in declaration order:
    the LAST declared grid axis varies fastest. Random-draw axes (``uniform``,
    ``normal``) do not multiply the grid; they take one value per replicate.

Disturbance seed (uint64), a function of ``(run.seed, replicate)`` only
    The r-th output of SplitMix64 started from a keyed state::

        base    = mix64(run_seed XOR SEED_TAG)
        seed(r) = mix64(base + (r + 1) * GAMMA)          (mod 2**64)

    ``mix64`` is the SplitMix64 finaliser (Steele, Lea & Flood 2014) and
    ``GAMMA = 0x9E3779B97F4A7C15``. It is counter-based: any replicate's seed is
    computed directly, so nothing depends on chunking, worker count or order, and
    distinct replicates get distinct seeds (mix64 is a bijection).

Random parameter draws, a function of ``(run.seed, replicate, key)`` only
    With ``h(key)`` the first 8 bytes (little-endian) of BLAKE2b(key, 8 bytes)::

        kbase  = mix64(mix64(run_seed XOR DRAW_TAG) XOR h(key))
        u1(r)  = unit(mix64(kbase + (2r + 1) * GAMMA))
        u2(r)  = unit(mix64(kbase + (2r + 2) * GAMMA))
        unit(x) = ((x >> 11) + 0.5) * 2**-53              in (0, 1)

        uniform = [a, b]     ->  a + (b - a) * u1(r)
        normal  = [mean, sd] ->  mean + sd * sqrt(-2 ln u1(r)) * cos(2 pi u2(r))   (Box-Muller)
        lognormal, truncnormal, triangular -> their inverse CDF at u1(r)
                                (mrsweep.design.ppf)

    Every case sees the same underlying numbers for a key at replicate r (common
    random numbers), and a replicate's value does not depend on ``replications``.

Joint designs (``[design]``, see :mod:`mrsweep.design`)
    The random-draw axes then take their values from the design's rows instead
    of per replicate, and the design multiplies the grid::

        point_id = grid_point * n_design + design_row

    (``n_design`` = 1 without a design, so the ids above are unchanged).
"""

from __future__ import annotations

import bisect
import hashlib
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

AxisKind = Literal[
    "list", "linspace", "geomspace", "uniform", "normal", "lognormal", "truncnormal", "triangular"
]
GRID_KINDS: tuple[str, ...] = ("list", "linspace", "geomspace")
RANDOM_KINDS: tuple[str, ...] = ("uniform", "normal", "lognormal", "truncnormal", "triangular")

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
GAMMA = 0x9E3779B97F4A7C15
#: Tags keep the disturbance stream and the parameter-draw stream apart.
SEED_TAG = 0x6D72737765657044  # "mrsweepD"
DRAW_TAG = 0x6D72737765657050  # "mrsweepP"

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
SeedArray = npt.NDArray[np.uint64]


def mix64(x: npt.ArrayLike) -> SeedArray:
    """SplitMix64 finaliser, vectorised (uint64 arithmetic wraps mod 2**64)."""
    z = np.array(x, dtype=np.uint64, copy=True, ndmin=1)
    z ^= z >> np.uint64(30)
    z *= _M1
    z ^= z >> np.uint64(27)
    z *= _M2
    z ^= z >> np.uint64(31)
    return z


def _counter(base: np.uint64, k: SeedArray) -> SeedArray:
    # base + k * GAMMA with wrapping arithmetic; arrays only, so numpy never warns.
    return np.full(k.shape, base, dtype=np.uint64) + k * np.uint64(GAMMA)


def disturbance_seeds(run_seed: int, replicates: npt.ArrayLike) -> SeedArray:
    """Disturbance seed of each replicate (see the module docstring)."""
    r = np.array(replicates, dtype=np.uint64, ndmin=1)
    base = mix64(np.uint64(run_seed) ^ np.uint64(SEED_TAG))[0]
    return mix64(_counter(base, r + np.uint64(1)))


def key_hash(key: str) -> int:
    """64-bit hash of a dotted key: BLAKE2b with an 8-byte digest, little-endian."""
    return int.from_bytes(hashlib.blake2b(key.encode(), digest_size=8).digest(), "little")


def _unit(x: SeedArray) -> FloatArray:
    return ((x >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53


def draw(
    run_seed: int, key: str, kind: str, dist: tuple[float, ...], replicates: npt.ArrayLike
) -> FloatArray:
    """Values of a random-draw axis at the given replicates (see the module docstring)."""
    r = np.array(replicates, dtype=np.uint64, ndmin=1)
    top = mix64(np.uint64(run_seed) ^ np.uint64(DRAW_TAG))[0]
    kbase = mix64(top ^ np.uint64(key_hash(key)))[0]
    two_r = r * np.uint64(2)
    u1 = _unit(mix64(_counter(kbase, two_r + np.uint64(1))))
    if kind == "uniform":
        a, b = dist
        return a + (b - a) * u1
    if kind == "normal":
        a, b = dist
        u2 = _unit(mix64(_counter(kbase, two_r + np.uint64(2))))
        return a + b * (np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2))
    if kind in RANDOM_KINDS:
        from mrsweep.design import ppf

        return ppf(kind, dist, u1)
    raise ValueError(f"not a random-draw axis kind: {kind!r}")


@dataclass(frozen=True, eq=False)
class Axis:
    """One swept key of a case.

    Grid axes (``list``, ``linspace``, ``geomspace``) carry their ``values``;
    random-draw axes carry ``dist``, the distribution's parameters as written
    ((a, b) for uniform, (mean, sd) for normal, ...), and, under ``[design]``,
    ``design``: their value at every design row.
    ``declared`` is the form the config wrote (kept in ``Config.resolved``).
    """

    key: str
    kind: AxisKind
    values: FloatArray | None = None
    dist: tuple[float, ...] | None = None
    declared: object = field(default=None, repr=False)
    design: FloatArray | None = field(default=None, repr=False)

    @property
    def is_random(self) -> bool:
        return self.kind in RANDOM_KINDS

    def __len__(self) -> int:
        return 0 if self.values is None else len(self.values)

    def describe(self) -> str:
        if self.values is not None:
            v = self.values
            if self.kind == "list":
                shown = ", ".join(f"{x:g}" for x in v[:6]) + (", ..." if len(v) > 6 else "")
                return f"list       n={len(v)}  [{shown}]"
            return f"{self.kind:<10} n={len(v)}  {v[0]:g} .. {v[-1]:g}"
        assert self.dist is not None
        where = "per design row" if self.design is not None else "per replicate"
        if self.kind == "uniform":
            a, b = self.dist
            return f"uniform    U({a:g}, {b:g}) {where}"
        if self.kind == "normal":
            a, b = self.dist
            return f"normal     N(mean={a:g}, sd={b:g}) {where}"
        from mrsweep.design import describe_distribution

        return f"{describe_distribution(self.kind, self.dist)} {where}"


@dataclass(eq=False)
class Case:
    """One ``[[case]]`` (or the implicit case "base") after validation.

    ``options``: every string-valued key (dotted path). ``params``: every numeric
    key at its base value (an axis key at its first value; a random-draw key at
    its replicate-0 draw). ``arrays``: sampled data (a recorded disturbance).
    ``axes``: swept keys in declaration order.
    """

    name: str
    index: int
    options: dict[str, str]
    params: dict[str, float]
    arrays: dict[str, FloatArray]
    axes: list[Axis]
    first_id: int
    replications: int
    run_seed: int
    n_design: int = 1  # rows of the run's [design] (1: none)
    grid_axes: list[Axis] = field(init=False, repr=False)
    random_axes: list[Axis] = field(init=False, repr=False)
    strides: list[int] = field(init=False, repr=False)
    n_points: int = field(init=False)
    n_scenarios: int = field(init=False)

    def __post_init__(self) -> None:
        self.grid_axes = [a for a in self.axes if not a.is_random]
        self.random_axes = [a for a in self.axes if a.is_random]
        strides: list[int] = []
        n = 1
        for ax in reversed(self.grid_axes):  # last declared axis varies fastest
            strides.append(n)
            n *= len(ax)
        self.strides = strides[::-1]
        self.n_points = n * self.n_design
        self.n_scenarios = self.n_points * self.replications

    def __repr__(self) -> str:
        return (
            f"Case(name={self.name!r}, index={self.index}, axes={self.axis_keys}, "
            f"n_points={self.n_points}, n_scenarios={self.n_scenarios}, first_id={self.first_id})"
        )

    @property
    def stop_id(self) -> int:
        return self.first_id + self.n_scenarios

    @property
    def axis_keys(self) -> list[str]:
        return [a.key for a in self.axes]

    def chunk(self, start: int, stop: int) -> Chunk:
        """Scenarios ``start <= id < stop`` (global ids, all inside this case)."""
        if not (self.first_id <= start <= stop <= self.stop_id):
            raise ValueError(
                f"ids [{start}, {stop}) are not inside case {self.name!r} "
                f"[{self.first_id}, {self.stop_id})"
            )
        ids = np.arange(start, stop, dtype=np.int64)
        local = ids - self.first_id
        point_id = local // self.replications
        replicate = local % self.replications
        grid_point = point_id // self.n_design
        columns: dict[str, FloatArray] = {}
        for ax in self.axes:
            if ax.design is not None:
                columns[ax.key] = ax.design[point_id % self.n_design]
            elif ax.is_random:
                assert ax.dist is not None
                columns[ax.key] = draw(self.run_seed, ax.key, ax.kind, ax.dist, replicate)
            else:
                assert ax.values is not None
                stride = self.strides[self.grid_axes.index(ax)]
                columns[ax.key] = ax.values[(grid_point // stride) % len(ax)]
        return Chunk(
            ids=ids,
            case=self,
            point_id=point_id,
            replicate=replicate,
            seed=disturbance_seeds(self.run_seed, replicate),
            columns=columns,
        )


@dataclass(eq=False)
class Chunk:
    """A contiguous id range of one case, as columns (what the batch runner takes).

    ``columns`` has one float64 array per axis key of the case; the runner
    overrides ``case.params`` with them scenario by scenario.
    """

    ids: IntArray
    case: Case
    point_id: IntArray
    replicate: IntArray
    seed: SeedArray
    columns: dict[str, FloatArray]

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def start(self) -> int:
        return int(self.ids[0]) if len(self.ids) else self.case.first_id

    def swept(self, keys: Iterable[str]) -> dict[str, FloatArray]:
        """One column per key (e.g. ``Config.swept_keys``): this chunk's axis values,
        or the case's base value for a key it does not sweep (NaN if the case has
        no such parameter), so chunks of different cases share a schema."""
        out: dict[str, FloatArray] = {}
        for k in keys:
            if k in self.columns:
                out[k] = self.columns[k]
            else:
                out[k] = np.full(len(self.ids), self.case.params.get(k, np.nan), dtype=np.float64)
        return out


@dataclass(eq=False)
class Scenario:
    """One scenario: everything ``_core.simulate`` needs."""

    id: int
    case: Case
    point_id: int
    replicate: int
    seed: int
    params: dict[str, float]
    options: dict[str, str]
    arrays: dict[str, FloatArray]
    swept: dict[str, float]


def find_case(cases: Sequence[Case], k: int) -> Case:
    """The case holding scenario id ``k``."""
    total = cases[-1].stop_id if cases else 0
    if not 0 <= k < total:
        raise IndexError(f"scenario id {k} out of range [0, {total})")
    starts = [c.first_id for c in cases]
    i = bisect.bisect_right(starts, k) - 1
    while cases[i].n_scenarios == 0:  # defensive: empty cases cannot hold an id
        i += 1
    return cases[i]


def plan_chunks(cases: Sequence[Case], chunk_size: int) -> list[tuple[int, int]]:
    """Half-open id ranges of at most ``chunk_size`` ids, never spanning two cases."""
    if (
        isinstance(chunk_size, bool)
        or not isinstance(chunk_size, int | np.integer)
        or chunk_size < 1
    ):
        raise ValueError(f"chunk_size must be an integer >= 1, got {chunk_size!r}")
    size = int(chunk_size)
    out: list[tuple[int, int]] = []
    for c in cases:
        out.extend((s, min(s + size, c.stop_id)) for s in range(c.first_id, c.stop_id, size))
    return out


class ChunkPlan(Sequence[tuple[int, int]]):
    """The chunks of :func:`plan_chunks`, computed from their index on demand:
    a plan of 10**9 scenarios costs as little memory as one of ten (a list of
    every chunk would not), and a resumed run finds chunk ``i`` directly.

    ``spans`` are the cases' ``(first_id, n_scenarios)`` in id order.
    """

    def __init__(self, spans: Iterable[tuple[int, int]], chunk_size: int) -> None:
        if (
            isinstance(chunk_size, bool)
            or not isinstance(chunk_size, int | np.integer)
            or chunk_size < 1
        ):
            raise ValueError(f"chunk_size must be an integer >= 1, got {chunk_size!r}")
        self.size = int(chunk_size)
        self._spans = [(int(a), int(n)) for a, n in spans if int(n) > 0]
        self._first_chunk: list[int] = []  # index of each case's first chunk
        total = 0
        for _, n in self._spans:
            self._first_chunk.append(total)
            total += -(-n // self.size)
        self._len = total

    @classmethod
    def of(cls, cases: Sequence[Case], chunk_size: int) -> ChunkPlan:
        return cls(((c.first_id, c.n_scenarios) for c in cases), chunk_size)

    def __len__(self) -> int:
        return self._len

    def __getitem__(self, i: int) -> tuple[int, int]:  # type: ignore[override]
        if isinstance(i, slice):
            raise TypeError("a ChunkPlan is indexed by one chunk index")
        if i < 0:
            i += self._len
        if not 0 <= i < self._len:
            raise IndexError(f"chunk index {i} out of range [0, {self._len})")
        c = bisect.bisect_right(self._first_chunk, i) - 1
        first, n = self._spans[c]
        start = first + (i - self._first_chunk[c]) * self.size
        return start, min(start + self.size, first + n)

    def __iter__(self) -> Iterator[tuple[int, int]]:
        for i in range(self._len):
            yield self[i]


def make_chunk(cases: Sequence[Case], start: int, stop: int) -> Chunk:
    if stop <= start:
        raise ValueError(f"empty id range [{start}, {stop})")
    return find_case(cases, start).chunk(start, stop)


def make_scenario(cases: Sequence[Case], k: int) -> Scenario:
    k = int(k)
    case = find_case(cases, k)
    ch = case.chunk(k, k + 1)
    swept = {key: float(col[0]) for key, col in ch.columns.items()}
    params = dict(case.params)
    params.update(swept)
    return Scenario(
        id=k,
        case=case,
        point_id=int(ch.point_id[0]),
        replicate=int(ch.replicate[0]),
        seed=int(ch.seed[0]),
        params=params,
        options=dict(case.options),
        arrays=dict(case.arrays),
        swept=swept,
    )
