"""``mrsweep tune``: the gain search over Monte Carlo disturbances."""

from __future__ import annotations

import argparse
import copy
import tomllib
import warnings

import mrsweep
import numpy as np
import pytest
from mrsweep import _core
from mrsweep.grid import disturbance_seeds
from mrsweep.tune import TuneResult, main, tune

SMALL = {
    "run": {"name": "small", "seed": 7, "t_end": 1.0, "dt": 2e-4, "replications": 12},
    "plant": {"m1": 50.0, "m2": 500.0, "c1": 2e6, "c2": 2e5, "beta1": 2e3},
    "damper": {"model": "viscous", "beta_min": 200.0, "beta_max": 2e4},
    # Untuned defaults: a weak proportional gain (β2 mostly at its minimum).
    "controller": {"law": "pid", "kp": 1e5, "ki": 0.0, "kd": 0.0},
    "disturbance": {"kind": "uniform-random", "amplitude": 1e-3, "sample_hz": 10.0},
}


def held_out(config: dict, gains: dict[str, float], seed: int, replications: int) -> np.ndarray:
    """z2_abs_integral of ``gains`` on replicates of another run.seed."""
    cfg = mrsweep.load_config(config)
    case = cfg.cases[0]
    seeds = disturbance_seeds(seed, np.arange(replications))
    cols = {f"controller.{k}": np.full(replications, float(v)) for k, v in gains.items()}
    out = _core.run_batch(case.options, case.params, cols, seeds)
    assert np.all(out["status"] == 0)
    return np.asarray(out["z2_abs_integral"])


@pytest.fixture(scope="module")
def result() -> TuneResult:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return tune(SMALL, budget=30, progress=False, jobs=2)


def test_tuned_gains_beat_the_defaults_on_held_out_replicates(result):
    assert set(result.gains) == {"kp", "ki", "kd"}
    assert result.base_gains == {"kp": 1e5, "ki": 0.0, "kd": 0.0}
    assert result.objective < result.base_objective
    # Other disturbances than the ones it was tuned on (run.seed 7 → 1234).
    base = held_out(SMALL, result.base_gains, seed=1234, replications=24)
    tuned = held_out(SMALL, result.gains, seed=1234, replications=24)
    assert tuned.mean() < 0.9 * base.mean()
    # Common random numbers: judge replicate by replicate too.
    assert np.median(base / tuned) > 1.1


def test_history_and_budget(result):
    h = result.history
    assert list(h["stage"].unique()) == ["base", "coarse", "nelder-mead"]
    assert len(h) - 1 == result.evaluations <= 30
    assert result.objective == pytest.approx(h["objective"].min())
    best = h.loc[h["objective"].idxmin()]
    assert {k: best[k] for k in ("kp", "ki", "kd")} == pytest.approx(result.gains)


def test_objective_is_the_mean_over_the_tuning_replicates(result):
    vals = held_out(SMALL, result.gains, seed=SMALL["run"]["seed"], replications=12)
    assert result.objective == pytest.approx(vals.mean(), rel=1e-12)


def test_tuning_is_deterministic(result):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        again = tune(SMALL, budget=30, progress=False, jobs=1)
    assert again.gains == result.gains
    assert again.objective == result.objective


def test_cli_writes_toml_with_objective_and_hash(tmp_path, capsys):
    cfg = copy.deepcopy(SMALL)
    cfg["run"]["replications"] = 4
    path = tmp_path / "small.toml"
    path.write_text(
        "\n".join(
            [
                f"[{sec}]\n" + "\n".join(f"{k} = {_toml(v)}" for k, v in vals.items())
                for sec, vals in cfg.items()
            ]
        ),
        encoding="utf-8",
    )
    out = tmp_path / "best.toml"
    args = argparse.Namespace(
        config=str(path), objective="z2_rms", budget=8, output=str(out), no_progress=True, jobs=1
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(args) == 0
    text = out.read_text()
    parsed = tomllib.loads(text)
    assert set(parsed["controller"]) == {"kp", "ki", "kd"}
    assert mrsweep.load_config(path).hash in text
    assert "mean z2_rms over 4 replicates" in text
    # The file merges over the config: the tuned config loads and runs.
    merged = copy.deepcopy(cfg)
    merged["controller"].update(parsed["controller"])
    res = mrsweep.simulate(merged, 0, every=0)
    assert res.success


def test_tunes_skyhook_gain():
    cfg = copy.deepcopy(SMALL)
    cfg["run"]["replications"] = 4
    cfg["controller"] = {"law": "skyhook", "variant": "continuous", "c_sky": 1e3}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = tune(cfg, budget=10, progress=False, jobs=1)
    assert set(r.gains) == {"c_sky"}
    assert r.objective < r.base_objective


def test_bad_arguments():
    with pytest.raises(mrsweep.ConfigError, match="objective"):
        tune(SMALL, objective="nope", progress=False)
    with pytest.raises(mrsweep.ConfigError, match="budget"):
        tune(SMALL, budget=1, progress=False)
    with pytest.raises(mrsweep.ConfigError, match="case"):
        tune(SMALL, case="missing", progress=False)


def _toml(v):
    if isinstance(v, str):
        return f'"{v}"'
    return repr(v)


def test_explicit_keys():
    cfg = copy.deepcopy(SMALL)
    cfg["run"]["replications"] = 4
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = tune(cfg, budget=12, progress=False, jobs=1, keys=["kp", "bias"])
        assert set(r.gains) == {"kp", "bias"}
        assert r.objective <= r.base_objective
        with pytest.raises(mrsweep.ConfigError, match="--keys"):
            tune(cfg, budget=12, progress=False, keys=["c_sky"])


def test_seed_and_replications_select_the_held_out_tuning_disturbances(tmp_path):
    # `tune --seed S --replications R` (README: tuning on other disturbances
    # than the reported run): the objective is the mean over replicates 0..R-1
    # of run.seed S, not of the config's run.seed.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = tune(SMALL, budget=8, progress=False, jobs=1, seed=2024, replications=5)
    assert (r.seed, r.replications) == (2024, 5)
    on_tuning = held_out(SMALL, r.gains, seed=2024, replications=5)
    assert r.objective == pytest.approx(on_tuning.mean(), rel=1e-12)
    on_config = held_out(SMALL, r.gains, seed=SMALL["run"]["seed"], replications=5)
    assert abs(on_config.mean() / on_tuning.mean() - 1.0) > 1e-3, "the seeds must matter"
    base = held_out(SMALL, r.base_gains, seed=2024, replications=5)
    assert r.base_objective == pytest.approx(base.mean(), rel=1e-12)
    # The CLI passes both through and records them in the written file.
    path = tmp_path / "small.toml"
    path.write_text(
        "\n".join(
            f"[{sec}]\n" + "\n".join(f"{k} = {_toml(v)}" for k, v in vals.items())
            for sec, vals in SMALL.items()
        ),
        encoding="utf-8",
    )
    out = tmp_path / "best.toml"
    args = argparse.Namespace(
        config=str(path),
        objective="z2_abs_integral",
        budget=8,
        output=str(out),
        no_progress=True,
        jobs=1,
        seed=2024,
        replications=5,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(args) == 0
    text = out.read_text()
    assert "over 5 replicates (run.seed = 2024)" in text
    parsed = tomllib.loads(text)["controller"]
    assert parsed == pytest.approx(r.gains, rel=1e-12)


@pytest.mark.parametrize(
    ("law", "key", "base"),
    [
        ("pdd", "k_pdd", 2e5),
        ("sh-add", "f_cross", 4.5),
        ("modulated-friction", "g_n", 2e5),
        ("clipped-optimal", "w_force", 1e-9),  # its gain re-solved per value
    ],
)
def test_the_new_laws_are_tuned_by_their_gain(law, key, base):
    config = copy.deepcopy(SMALL)
    config["run"]["replications"] = 6
    config["controller"] = {"law": law, key: base}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = tune(config, budget=8, progress=False, jobs=2)
    assert set(res.gains) == {key}
    assert res.base_gains == {key: base}
    assert res.objective <= res.base_objective
    assert res.gains[key] > 0
