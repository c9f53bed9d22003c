"""Sweep expansion (the README's Config): ids, chunks, seeds and random draws."""

from __future__ import annotations

import copy
import itertools
import warnings
from typing import Any

import numpy as np
import pytest
from mrsweep.config import Config, load_config
from mrsweep.errors import MrsweepWarning
from mrsweep.grid import disturbance_seeds, draw

R = 3


def sweep() -> dict[str, Any]:
    """Two cases: 'passive' with a 3 x 2 grid, 'pid' adding a 2-value gain axis
    and a random draw; R replicates."""
    return {
        "run": {"name": "g", "t_end": 1.0, "dt": 1e-3, "seed": 11, "replications": R},
        "plant": {
            "m1": 10.0,
            "m2": {"linspace": [1.0, 3.0, 3]},
            "c1": 1e4,
            "c2": [1e3, 2e3],
            "beta1": {"uniform": [0.0, 20.0]},
        },
        "damper": {"beta_min": 0.0, "beta_max": 800.0},
        "controller": {"law": "passive", "command": 200.0},
        "disturbance": {"kind": "harmonic", "amplitude": 0.01, "freq_hz": 2.0, "phase": "random"},
        "case": [
            {"name": "passive"},
            {
                "name": "pid",
                "controller": {"law": "pid", "kp": [10.0, 20.0], "ki": {"normal": [5.0, 1.0]}},
            },
        ],
    }


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config(sweep())


def test_counts(cfg: Config) -> None:
    passive, pid = cfg.cases
    assert passive.n_points == 6 and passive.n_scenarios == 6 * R
    assert pid.n_points == 12 and pid.n_scenarios == 12 * R
    assert cfg.n_scenarios == 18 * R
    assert (passive.first_id, pid.first_id) == (0, 6 * R)
    assert passive.axis_keys == ["plant.m2", "plant.c2", "plant.beta1"]
    assert pid.axis_keys == [
        "plant.m2",
        "plant.c2",
        "plant.beta1",
        "controller.kp",
        "controller.ki",
    ]
    assert cfg.swept_keys == pid.axis_keys


def test_id_order(cfg: Config) -> None:
    """Case, then row-major grid (last declared axis fastest), then replicate."""
    k = 0
    for case in cfg.cases:
        grid = [a for a in case.axes if not a.is_random]
        shape = [len(a) for a in grid]
        for point in range(case.n_points):
            idx = np.unravel_index(point, shape)  # C order: last index fastest
            for rep in range(R):
                s = cfg.scenario(k)
                assert s.id == k and s.case is case
                assert (s.point_id, s.replicate) == (point, rep)
                assert k == case.first_id + point * R + rep
                for ax, i in zip(grid, idx, strict=True):
                    assert s.params[ax.key] == ax.values[i]
                k += 1
    assert k == cfg.n_scenarios
    with pytest.raises(IndexError):
        cfg.scenario(cfg.n_scenarios)


@pytest.mark.parametrize("size", [1, 5, 7, 10_000])
def test_chunks_cover_and_never_span_cases(cfg: Config, size: int) -> None:
    chunks = cfg.chunks(size)
    assert chunks[0][0] == 0 and chunks[-1][1] == cfg.n_scenarios
    for (_, b), (c, _) in itertools.pairwise(chunks):
        assert b == c
    for a, b in chunks:
        assert 0 < b - a <= size
        assert cfg.case_of(a) is cfg.case_of(b - 1)
    with pytest.raises(ValueError):
        cfg.chunk(0, cfg.n_scenarios)  # spans both cases


def test_chunk_columns_match_scenarios(cfg: Config) -> None:
    for a, b in cfg.chunks(4):
        ch = cfg.chunk(a, b)
        assert set(ch.columns) == set(ch.case.axis_keys)
        for j, k in enumerate(range(a, b)):
            s = cfg.scenario(k)
            assert ch.ids[j] == k
            assert ch.point_id[j] == s.point_id and ch.replicate[j] == s.replicate
            assert int(ch.seed[j]) == s.seed
            for key, col in ch.columns.items():
                assert col.dtype == np.float64
                assert col[j] == s.params[key] == s.swept[key]
        assert ch.ids.dtype == np.int64 and ch.seed.dtype == np.uint64


def test_chunking_does_not_change_anything(cfg: Config) -> None:
    def collect(size: int) -> dict[str, np.ndarray]:
        parts = [cfg.chunk(a, b) for a, b in cfg.chunks(size)]
        out = {
            "ids": np.concatenate([p.ids for p in parts]),
            "seed": np.concatenate([p.seed for p in parts]),
            "point": np.concatenate([p.point_id for p in parts]),
        }
        for key in cfg.swept_keys:
            out[key] = np.concatenate([p.swept(cfg.swept_keys)[key] for p in parts])
        return out

    ref = collect(cfg.n_scenarios)
    for size in (1, 7):
        got = collect(size)
        for key, col in ref.items():
            np.testing.assert_array_equal(got[key], col, err_msg=key)
    np.testing.assert_array_equal(ref["ids"], np.arange(cfg.n_scenarios))


def test_swept_fills_base_values(cfg: Config) -> None:
    ch = cfg.chunk(0, 3)  # passive case: no controller.kp parameter
    cols = ch.swept(cfg.swept_keys)
    assert list(cols) == cfg.swept_keys
    assert np.isnan(cols["controller.kp"]).all()
    d = sweep()
    d["case"][0]["controller"] = {"law": "pid", "kp": 7.0}
    other = load_config(d)
    np.testing.assert_array_equal(other.chunk(0, 3).swept(other.swept_keys)["controller.kp"], 7.0)


def test_seeds_depend_only_on_replicate(cfg: Config) -> None:
    by_rep: dict[int, set[int]] = {}
    for k in range(cfg.n_scenarios):
        s = cfg.scenario(k)
        by_rep.setdefault(s.replicate, set()).add(s.seed)
    assert all(len(v) == 1 for v in by_rep.values())  # same across cases and points
    seeds = [next(iter(by_rep[r])) for r in range(R)]
    assert len(set(seeds)) == R  # different across replicates
    assert seeds == [int(x) for x in disturbance_seeds(11, np.arange(R))]

    d = sweep()
    d["run"]["seed"] = 12
    assert load_config(d).scenario(0).seed != cfg.scenario(0).seed
    # Many replicates: all distinct, and a replicate's seed ignores the replicate count.
    many = disturbance_seeds(11, np.arange(100_000))
    assert len(np.unique(many)) == len(many)
    assert [int(x) for x in many[:R]] == seeds


def test_random_draws_depend_on_seed_replicate_key(cfg: Config) -> None:
    pid = cfg.cases[1]
    beta1: dict[int, set[float]] = {}
    for case in cfg.cases:
        for k in range(case.first_id, case.stop_id):
            s = cfg.scenario(k)
            beta1.setdefault(s.replicate, set()).add(s.params["plant.beta1"])
    # Common random numbers: every case and point sees one value per replicate.
    assert all(len(v) == 1 for v in beta1.values())
    values = [next(iter(beta1[r])) for r in range(R)]
    assert len(set(values)) == R and all(0.0 <= v <= 20.0 for v in values)
    np.testing.assert_array_equal(values, draw(11, "plant.beta1", "uniform", (0.0, 20.0), range(R)))

    # More replicates keep the first ones' values.
    d = sweep()
    d["run"]["replications"] = 10
    more = load_config(d)
    assert [more.chunk(r, r + 1).columns["plant.beta1"][0] for r in range(R)] == values
    # Another run seed, or another key, gives other numbers.
    d = sweep()
    d["run"]["seed"] = 99
    assert load_config(d).scenario(0).params["plant.beta1"] != values[0]
    assert (
        draw(11, "plant.beta1", "uniform", (0, 1), [0])[0]
        != draw(11, "plant.m1", "uniform", (0, 1), [0])[0]
    )

    ki = [cfg.scenario(pid.first_id + r).params["controller.ki"] for r in range(R)]
    np.testing.assert_array_equal(ki, draw(11, "controller.ki", "normal", (5.0, 1.0), range(R)))


def test_normal_draws_look_normal() -> None:
    x = draw(5, "controller.kp", "normal", (2.0, 3.0), np.arange(200_000))
    assert abs(x.mean() - 2.0) < 0.03 and abs(x.std() - 3.0) < 0.03
    u = draw(5, "controller.kp", "uniform", (-1.0, 1.0), np.arange(200_000))
    assert u.min() >= -1.0 and u.max() <= 1.0 and abs(u.mean()) < 0.01


def test_million_scenarios() -> None:
    d = {
        "run": {"t_end": 1.0, "dt": 1e-3, "replications": 10, "seed": 1},
        "plant": {
            "m1": 10.0,
            "m2": {"geomspace": [0.5, 5.0, 1000]},
            "c1": 1e4,
            "c2": {"linspace": [1e3, 5e3, 100]},
        },
        "controller": {"law": "pid", "kp": {"normal": [100.0, 10.0]}},
        "damper": {"beta_max": 500.0},
        "disturbance": {"kind": "band-limited-noise", "rms": 0.01, "f_lo": 0.5, "f_hi": 20.0},
    }
    cfg = load_config(d)
    assert cfg.n_scenarios == 1_000_000
    chunks = cfg.chunks(100_000)
    assert len(chunks) == 10 and chunks[-1] == (900_000, 1_000_000)
    total = 0
    for a, b in chunks:
        ch = cfg.chunk(a, b)
        total += len(ch)
    assert total == 1_000_000
    for k in (0, 99_999, 100_000, 999_999):
        ch = cfg.chunk(*chunks[k // 100_000])
        j = k - int(ch.ids[0])
        s = cfg.scenario(k)
        for key, col in ch.columns.items():
            assert col[j] == s.params[key]
        assert int(ch.seed[j]) == s.seed
    last = cfg.scenario(999_999)
    assert last.params["plant.m2"] == 5.0 and last.params["plant.c2"] == 5e3 and last.replicate == 9


def test_implicit_case_and_no_axes() -> None:
    d = copy.deepcopy(sweep())
    del d["case"]
    d["plant"] = {"m1": 10.0, "m2": 2.0, "c1": 1e4, "c2": 2e3}
    with warnings.catch_warnings():
        warnings.simplefilter("error", MrsweepWarning)
        cfg = load_config(d)
    (case,) = cfg.cases
    assert case.name == "base" and case.axes == [] and case.n_points == 1
    assert cfg.n_scenarios == R
    ch = cfg.chunk(0, R)
    assert ch.columns == {}
    assert cfg.swept_keys == []
