"""Joint designs: the ``[design]`` section, distributions, and ``mrsweep.expand``.

Without ``[design]`` every random-draw axis takes one independent draw per
replicate (see :mod:`mrsweep.grid`). With it, the random-draw axes of the whole
run become the columns of one joint design::

    [design]
    method = "sobol"        # "sobol" | "halton" | "lhs" | "saltelli"
    n = 1024                # sobol, saltelli: a power of two
    scramble = true         # default; the scrambling is keyed from run.seed
    correlation = { keys = ["plant.c1", "plant.c2"], matrix = [[1, 0.6], [0.6, 1]] }

Dimensions
    Every key written as a distribution anywhere in the file (``[run]``, the base
    sections, any ``[[case]]``) is one dimension, in sorted key order, so a key's
    column does not depend on where the file writes it. A case that does not
    use a key simply ignores its column.

Rows
    ``sobol``, ``halton``, ``lhs``: ``n`` rows of a ``scipy.stats.qmc`` sequence.
    ``saltelli``: ``n * (d + 2)`` rows in the layout SALib's Sobol' analysis
    reads: base sample ``i`` gives rows ``i*(d+2) + j`` for ``j = 0`` (matrix A),
    ``j = 1..d`` (A with column ``j-1`` taken from B) and ``j = d+1`` (B), where
    A and B are the two halves of one ``2d``-dimensional scrambled Sobol'
    sequence (the construction of Saltelli 2010 and of ``SALib.sample.sobol``).
    Correlation is refused with ``saltelli``: Sobol' indices assume independent
    inputs.

Scenarios
    The design multiplies every case's grid: a case has ``n_grid * n_rows``
    points, ``point_id = grid_point * n_rows + design_row``, and each point runs
    ``run.replications`` replicates (the disturbance seed still depends on the
    replicate only: common random numbers across cases, grid points and design
    rows). So ``N = sum over cases of n_grid * n_rows * replications``.

Marginals (inverse CDFs of ``scipy.stats``, applied to the design's unit column)
    ``uniform = [low, high]``, ``normal = [mean, sd]``,
    ``lognormal = [median, sigma]`` (``exp(N(ln median, sigma))``),
    ``truncnormal = [mean, sd, low, high]`` (a normal cut to [low, high]),
    ``triangular = [low, mode, high]``.

Correlation
    ``method = "gaussian-copula"`` (default): the unit columns of ``keys`` go to
    normal scores, are multiplied by the Cholesky factor of ``matrix`` and come
    back through the normal CDF. ``matrix`` is the correlation of the normal
    scores (for normal marginals the Pearson correlation; for others, close to
    the rank correlation). ``method = "iman-conover"`` (Iman & Conover 1982)
    instead reorders each column's own values so that their ranks follow
    normal scores with that correlation: every column keeps exactly its
    values, so a Latin hypercube stays one, at the price of a correlation met
    approximately (it needs ``n`` larger than the number of keys). ``matrix``
    must be symmetric with a unit diagonal and positive definite.

Reproducible
    The scrambling seed is ``mix64(run.seed XOR DESIGN_TAG)``; the design depends
    on ``run.seed``, ``[design]`` and the set of random keys only, never on
    jobs, chunking, resuming or ``run.replications``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from mrsweep.errors import ConfigError

if TYPE_CHECKING:
    import pandas as pd

METHODS: tuple[str, ...] = ("sobol", "halton", "lhs", "saltelli")
#: Distribution forms of an axis table; uniform and normal are also per-replicate
#: draws with their own generator (mrsweep.grid), the rest go through ``ppf``.
DISTRIBUTIONS: tuple[str, ...] = ("uniform", "normal", "lognormal", "truncnormal", "triangular")
NEW_DISTRIBUTIONS: tuple[str, ...] = ("lognormal", "truncnormal", "triangular")
DESIGN_TAG = 0x6D72737765657051  # "mrsweepQ": keeps the design's seed apart
MAX_DESIGN_ROWS = 10_000_000
#: Unit values are kept this far inside (0, 1) so inverse CDFs stay finite.
_EDGE = 2.0**-53

FloatArray = npt.NDArray[np.float64]


# ---------------------------------------------------------------- distributions


def _show(v: object) -> str:
    return repr(v) if not isinstance(v, str) else f'"{v}"'


def _numbers(arg: object, key: str, form: str, names: str, size: int) -> list[float]:
    if not isinstance(arg, list) or len(arg) != size:
        raise ConfigError(key, f"{form} must be a list [{names}], got {_show(arg)}")
    out = []
    for x in arg:
        if not isinstance(x, numbers.Real) or isinstance(x, bool):
            raise ConfigError(key, f"{form}: must be a number, got {_show(x)}")
        f = float(x)
        if not math.isfinite(f):
            raise ConfigError(key, f"{form}: parameters must be finite, got {_show(x)}")
        out.append(f)
    return out


def parse_distribution(form: str, arg: object, key: str) -> tuple[float, ...]:
    """Parameters of a ``lognormal``, ``truncnormal`` or ``triangular`` axis."""
    if form == "lognormal":
        median, sigma = _numbers(arg, key, form, "median, sigma", 2)
        if median <= 0:
            raise ConfigError(key, f"lognormal: median must be > 0, got {median}")
        if sigma < 0:
            raise ConfigError(key, f"lognormal: sigma must be >= 0, got {sigma}")
        return (median, sigma)
    if form == "truncnormal":
        mean, sd, lo, hi = _numbers(arg, key, form, "mean, sd, low, high", 4)
        if sd <= 0:
            raise ConfigError(key, f"truncnormal: sd must be > 0, got {sd}")
        if not lo < hi:
            raise ConfigError(key, f"truncnormal: low must be < high, got [{lo}, {hi}]")
        return (mean, sd, lo, hi)
    if form == "triangular":
        lo, mode, hi = _numbers(arg, key, form, "low, mode, high", 3)
        if not (lo <= mode <= hi and lo < hi):
            raise ConfigError(
                key, f"triangular: needs low <= mode <= high and low < high, got {[lo, mode, hi]}"
            )
        return (lo, mode, hi)
    raise ValueError(f"not a distribution handled here: {form!r}")


def ppf(kind: str, dist: Sequence[float], u: npt.ArrayLike) -> FloatArray:
    """Inverse CDF of a distribution axis at unit values ``u`` in (0, 1)."""
    from scipy import stats

    u = np.clip(np.asarray(u, dtype=np.float64), _EDGE, 1.0 - _EDGE)
    if kind == "uniform":
        a, b = dist
        return a + (b - a) * u
    if kind == "normal":
        m, sd = dist
        return m + sd * stats.norm.ppf(u)
    if kind == "lognormal":
        median, sigma = dist
        return median * np.exp(sigma * stats.norm.ppf(u))
    if kind == "truncnormal":
        m, sd, lo, hi = dist
        return np.asarray(stats.truncnorm.ppf(u, (lo - m) / sd, (hi - m) / sd, loc=m, scale=sd))
    if kind == "triangular":
        lo, mode, hi = dist
        c = (mode - lo) / (hi - lo)
        return np.asarray(stats.triang.ppf(u, c, loc=lo, scale=hi - lo))
    raise ValueError(f"not a distribution: {kind!r}")


def describe_distribution(kind: str, dist: Sequence[float]) -> str:
    """``validate``'s line for a lognormal, truncnormal or triangular axis."""
    names = {
        "lognormal": "LogN(median, sigma)",
        "truncnormal": "TruncN(mean, sd, low, high)",
        "triangular": "Tri(low, mode, high)",
    }
    p = ", ".join(f"{x:g}" for x in dist)
    return f"{kind:<10} {names.get(kind, kind)} = ({p})"


# ---------------------------------------------------------------- the design


@dataclass(frozen=True, eq=False)
class Design:
    """A validated ``[design]``: the unit design (rows x keys) before the marginals."""

    method: str
    n: int
    scramble: bool
    keys: tuple[str, ...]
    correlation: tuple[tuple[str, ...], FloatArray, str] | None  # keys, matrix, method
    unit: FloatArray = field(repr=False)
    resolved: dict[str, Any] = field(repr=False)

    @property
    def n_rows(self) -> int:
        return int(self.unit.shape[0])

    def column(self, key: str) -> FloatArray:
        return self.unit[:, self.keys.index(key)]

    def values(self, key: str, kind: str, dist: Sequence[float]) -> FloatArray:
        """The key's value at every design row (read-only)."""
        v = np.ascontiguousarray(ppf(kind, dist, self.column(key)), dtype=np.float64)
        v.flags.writeable = False
        return v

    def describe(self) -> str:
        rows = f"{self.n_rows} rows"
        if self.method == "saltelli":
            rows += f" (n = {self.n} base samples x (d + 2))"
        corr = ""
        if self.correlation is not None:
            corr = f", correlated ({self.correlation[2]}): {', '.join(self.correlation[0])}"
        scr = "scrambled" if self.scramble else "unscrambled"
        return f"design: {self.method}, {rows}, {scr}, d = {len(self.keys)}{corr}"


def random_axis_keys(top: Mapping[str, Any]) -> list[str]:
    """Dotted keys written as a distribution anywhere in a raw config, sorted."""
    found: set[str] = set()

    def walk(node: Any, path: str) -> None:
        if isinstance(node, Mapping):
            if len(node) == 1 and next(iter(node)) in DISTRIBUTIONS and path:
                found.add(path)
                return
            for k, v in node.items():
                walk(v, f"{path}.{k}" if path else str(k))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                if isinstance(v, Mapping):
                    walk(v, f"{path}.{i}")

    for sec, tab in top.items():
        if sec == "design":
            continue
        if sec == "case" and isinstance(tab, list):
            for c in tab:
                if isinstance(c, Mapping):
                    for csec, ctab in c.items():
                        if csec != "name":
                            walk(ctab, str(csec))
        else:
            walk(tab, str(sec))
    return sorted(found)


def _bool(raw: object, key: str) -> bool:
    if not isinstance(raw, bool | np.bool_):
        raise ConfigError(key, f"must be true or false, got {_show(raw)}")
    return bool(raw)


def _design_seed(run_seed: int) -> int:
    from mrsweep.grid import mix64

    return int(mix64(np.uint64(run_seed) ^ np.uint64(DESIGN_TAG))[0])


def parse_design(raw: object, keys: Sequence[str], run_seed: int) -> Design | None:
    """Validate ``[design]`` (None: no section) over the run's random keys."""
    if raw is None:
        return None
    if not isinstance(raw, Mapping):
        raise ConfigError("design", f"must be a table ([design]), got {_show(raw)}")
    for k in raw:
        if k not in ("method", "n", "scramble", "correlation"):
            raise ConfigError(f"design.{k}", "unknown key")
    if "method" not in raw:
        raise ConfigError("design.method", f"missing required key (one of {', '.join(METHODS)})")
    method = raw["method"]
    if method not in METHODS:
        raise ConfigError(
            "design.method", f"must be one of {', '.join(METHODS)}, got {_show(method)}"
        )
    if "n" not in raw:
        raise ConfigError("design.n", "missing required key (the number of design points)")
    n = raw["n"]
    if not isinstance(n, numbers.Integral) or isinstance(n, bool) or n < 1:
        raise ConfigError("design.n", f"must be an integer >= 1, got {_show(n)}")
    n = int(n)
    if method in ("sobol", "saltelli") and n & (n - 1):
        raise ConfigError(
            "design.n",
            f"{method} needs a power of two (the balance of Sobol' points), got {n}; "
            f"use {1 << (n.bit_length() - 1)} or {1 << n.bit_length()}",
        )
    scramble = _bool(raw.get("scramble", True), "design.scramble")
    keys = tuple(keys)
    if not keys:
        raise ConfigError(
            "design",
            "needs at least one random axis (a key written as { uniform = [...] }, "
            "{ normal = [...] }, { lognormal = [...] }, ...)",
        )
    d = len(keys)
    rows = n * (d + 2) if method == "saltelli" else n
    if rows > MAX_DESIGN_ROWS:
        raise ConfigError("design.n", f"the design has {rows} rows; at most {MAX_DESIGN_ROWS}")
    correlation = None
    if "correlation" in raw:
        if method == "saltelli":
            raise ConfigError(
                "design.correlation",
                "not with method saltelli: Sobol' indices assume independent inputs",
            )
        correlation = _correlation(raw["correlation"], keys)
        if correlation[2] == "iman-conover" and n <= len(correlation[0]):
            raise ConfigError(
                "design.n",
                f"iman-conover needs more points than correlated keys ({len(correlation[0])}), "
                f"got {n}",
            )

    unit = _unit_design(method, n, scramble, d, _design_seed(run_seed))
    if correlation is not None:
        cols = [keys.index(k) for k in correlation[0]]
        if correlation[2] == "iman-conover":
            try:
                unit = _iman_conover(unit, cols, correlation[1])
            except np.linalg.LinAlgError:
                raise ConfigError(
                    "design.correlation",
                    "iman-conover: the design's columns are too few or too alike; use a larger n",
                ) from None
        else:
            unit = _gaussian_copula(unit, cols, correlation[1])
    unit = np.ascontiguousarray(unit, dtype=np.float64)
    unit.flags.writeable = False
    resolved: dict[str, Any] = {"method": method, "n": n, "scramble": scramble}
    if correlation is not None:
        resolved["correlation"] = {
            "keys": list(correlation[0]),
            "matrix": correlation[1].tolist(),
            "method": correlation[2],
        }
    return Design(method, n, scramble, keys, correlation, unit, resolved)


CORRELATION_METHODS = ("gaussian-copula", "iman-conover")


def _correlation(raw: object, keys: Sequence[str]) -> tuple[tuple[str, ...], FloatArray, str]:
    key = "design.correlation"
    if not isinstance(raw, Mapping) or not {"keys", "matrix"} <= set(raw):
        raise ConfigError(
            key, f"must be a table {{ keys = [...], matrix = [[...], ...] }}, got {_show(raw)}"
        )
    for k in raw:
        if k not in ("keys", "matrix", "method"):
            raise ConfigError(f"{key}.{k}", "unknown key")
    how = raw.get("method", "gaussian-copula")
    if how not in CORRELATION_METHODS:
        raise ConfigError(
            f"{key}.method", f"must be one of {', '.join(CORRELATION_METHODS)}, got {_show(how)}"
        )
    ck = raw["keys"]
    if not isinstance(ck, list) or len(ck) < 2 or not all(isinstance(k, str) for k in ck):
        raise ConfigError(f"{key}.keys", f"must be a list of at least two keys, got {_show(ck)}")
    if len(set(ck)) != len(ck):
        raise ConfigError(f"{key}.keys", f"lists a key twice: {ck}")
    for k in ck:
        if k not in keys:
            raise ConfigError(
                f"{key}.keys",
                f"{k!r} is not a random axis of this run (random axes: {', '.join(keys)})",
            )
    m = raw["matrix"]
    k = len(ck)
    if not (
        isinstance(m, list)
        and len(m) == k
        and all(isinstance(r, list) and len(r) == k for r in m)
        and all(isinstance(x, numbers.Real) and not isinstance(x, bool) for r in m for x in r)
    ):
        raise ConfigError(f"{key}.matrix", f"must be a {k} x {k} matrix of numbers, got {_show(m)}")
    c = np.array(m, dtype=np.float64)
    if not np.isfinite(c).all():
        raise ConfigError(f"{key}.matrix", "must be finite")
    if not np.array_equal(c, c.T):
        raise ConfigError(f"{key}.matrix", "must be symmetric")
    if not np.all(np.diag(c) == 1.0):
        raise ConfigError(f"{key}.matrix", "must have a unit diagonal")
    if np.any(np.abs(c[~np.eye(k, dtype=bool)]) >= 1.0):
        raise ConfigError(f"{key}.matrix", "off-diagonal entries must be in (-1, 1)")
    try:
        np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        raise ConfigError(f"{key}.matrix", "must be positive definite") from None
    return tuple(ck), c, how


def _unit_design(method: str, n: int, scramble: bool, d: int, seed: int) -> FloatArray:
    from scipy.stats import qmc

    rng = np.random.default_rng(seed)
    if method == "sobol":
        u = qmc.Sobol(d, scramble=scramble, rng=rng).random(n)
    elif method == "halton":
        u = qmc.Halton(d, scramble=scramble, rng=rng).random(n)
    elif method == "lhs":
        u = qmc.LatinHypercube(d, scramble=scramble, rng=rng).random(n)
    else:
        u = saltelli_rows(qmc.Sobol(2 * d, scramble=scramble, rng=rng).random(n))
    if not scramble:
        # Unscrambled Sobol'/Halton start at 0: keep every point inside (0, 1).
        u = np.clip(u, 0.5 / n, 1.0 - 0.5 / n)
    return u


def saltelli_rows(base: FloatArray) -> FloatArray:
    """The (n*(d+2), d) Saltelli layout from an (n, 2d) base sequence (see module doc)."""
    n, two_d = base.shape
    d = two_d // 2
    a, b = base[:, :d], base[:, d:]
    out = np.empty((n, d + 2, d))
    out[:, 0] = a
    for j in range(d):
        out[:, j + 1] = a
        out[:, j + 1, j] = b[:, j]
    out[:, d + 1] = b
    return out.reshape(n * (d + 2), d)


def _iman_conover(unit: FloatArray, cols: list[int], c: FloatArray) -> FloatArray:
    """Reorder the columns ``cols`` so their ranks follow van der Waerden scores
    with correlation ``c`` (Iman & Conover 1982); the values stay the column's own."""
    from scipy import stats

    x = unit[:, cols]
    n = len(x)
    ranks = np.argsort(np.argsort(x, axis=0, kind="stable"), axis=0, kind="stable")
    s = stats.norm.ppf(np.arange(1, n + 1) / (n + 1))[ranks]  # scores in x's own order
    e = np.corrcoef(s, rowvar=False)
    t = s @ np.linalg.inv(np.linalg.cholesky(e)).T @ np.linalg.cholesky(c).T
    out = unit.copy()
    for j, col in enumerate(cols):
        target = np.argsort(np.argsort(t[:, j], kind="stable"), kind="stable")
        out[:, col] = np.sort(x[:, j])[target]
    return out


def _gaussian_copula(unit: FloatArray, cols: list[int], c: FloatArray) -> FloatArray:
    from scipy import stats

    out = unit.copy()
    z = stats.norm.ppf(np.clip(unit[:, cols], _EDGE, 1.0 - _EDGE))
    out[:, cols] = stats.norm.cdf(z @ np.linalg.cholesky(c).T)
    return out


# ---------------------------------------------------------------- expand


def expand(config: Any) -> pd.DataFrame:
    """Every scenario's inputs, nothing run: one row per scenario id.

    Columns: ``scenario_id``, ``case``, ``point_id``, ``grid_point``,
    ``design_row``, ``replicate``, ``seed`` (the disturbance seed, uint64), then
    one column per swept key (``Config.swept_keys``, as in the run's table).
    """
    import pandas as pd

    from mrsweep.config import load_config

    cfg = load_config(config)
    frames = []
    for case in cfg.cases:
        if case.n_scenarios == 0:
            continue
        ch = case.chunk(case.first_id, case.stop_id)
        cols: dict[str, Any] = {
            "scenario_id": ch.ids,
            "case": pd.Categorical([case.name] * len(ch), categories=[c.name for c in cfg.cases]),
            "point_id": ch.point_id,
            "grid_point": ch.point_id // case.n_design,
            "design_row": ch.point_id % case.n_design,
            "replicate": ch.replicate,
            "seed": ch.seed,
        }
        cols.update(ch.swept(cfg.swept_keys))
        frames.append(pd.DataFrame(cols))
    if not frames:
        return pd.DataFrame(columns=["scenario_id", "case", "point_id", "replicate", "seed"])
    return pd.concat(frames, ignore_index=True)
