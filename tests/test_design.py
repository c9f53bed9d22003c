"""``[design]`` (joint designs), the new distributions and ``mrsweep.expand``.

Outside truths: SALib's own Saltelli sampler for the layout, the stratification
properties of Sobol' nets and Latin hypercubes, closed-form CDFs of the
marginals, and a plain (design-free) run for reproducibility."""

from __future__ import annotations

import json
import math

import mrsweep
import numpy as np
import pandas as pd
import pytest
from mrsweep import ConfigError, expand, read_results, runner, sweep
from mrsweep.cli import main
from mrsweep.design import _design_seed

BASE = {
    "run": {"name": "design", "seed": 3, "t_end": 0.2, "dt": 1e-4, "replications": 2},
    "plant": {"m1": 50.0, "m2": 500.0, "c1": 2e6, "c2": 2e5, "beta1": 2e3},
    "damper": {"beta_min": 200.0, "beta_max": 2e4},
    "controller": {"law": "passive", "command": 2000.0},
    "disturbance": {"kind": "uniform-random", "amplitude": 0.01, "sample_hz": 10.0},
}


def config(design=None, **over):
    top = json.loads(json.dumps(BASE))
    for dotted, v in over.items():
        sec, key = dotted.split("__")
        top[sec][key] = v
    if design is not None:
        top["design"] = design
    return top


def test_saltelli_layout_is_salibs():
    # Truth: SALib.sample.sobol builds the same A/B/AB rows from the same scrambled
    # Sobol' sequence (bounds [0, 1] leave the unit design unscaled).
    from SALib.sample import sobol as salib_sobol

    top = config(
        {"method": "saltelli", "n": 64},
        plant__m1={"uniform": [40.0, 60.0]},
        plant__m2={"normal": [500.0, 10.0]},
        controller__command={"lognormal": [2000.0, 0.1]},
    )
    cfg = mrsweep.load_config(top)
    d = cfg.design
    assert d.keys == ("controller.command", "plant.m1", "plant.m2")  # sorted
    problem = {"num_vars": 3, "names": list(d.keys), "bounds": [[0, 1]] * 3}
    ref = salib_sobol.sample(
        problem, 64, calc_second_order=False, seed=np.random.default_rng(_design_seed(3))
    )
    np.testing.assert_array_equal(d.unit, ref)
    assert cfg.n_scenarios == 64 * (3 + 2) * 2


@pytest.mark.parametrize("method", ["sobol", "lhs"])
def test_every_column_is_stratified(method):
    # A scrambled Sobol' net of 2^m points and a Latin hypercube both put exactly one
    # point in each of the n equal strata of every coordinate.
    n = 256
    top = config(
        {"method": method, "n": n},
        plant__m1={"uniform": [40.0, 60.0]},
        plant__m2={"uniform": [400.0, 600.0]},
    )
    u = mrsweep.load_config(top).design.unit
    for j in range(u.shape[1]):
        counts = np.bincount(np.floor(u[:, j] * n).astype(int), minlength=n)
        assert (counts == 1).all()


def test_halton_takes_any_n_and_sobol_refuses_it():
    top = config({"method": "halton", "n": 100}, plant__m1={"uniform": [40.0, 60.0]})
    assert mrsweep.load_config(top).design.n_rows == 100
    top["design"]["method"] = "sobol"
    with pytest.raises(ConfigError) as e:
        mrsweep.load_config(top)
    assert e.value.key == "design.n" and "power of two" in e.value.rule


def _cdfs():
    phi = lambda z: 0.5 * (1 + math.erf(z / math.sqrt(2)))

    def tri(x, a, c, b):
        return (
            (x - a) ** 2 / ((b - a) * (c - a)) if x <= c else 1 - (b - x) ** 2 / ((b - a) * (b - c))
        )

    def trunc(x, m, s, lo, hi):
        return (phi((x - m) / s) - phi((lo - m) / s)) / (phi((hi - m) / s) - phi((lo - m) / s))

    return {
        "uniform": ([1.0, 3.0], lambda x: (x - 1.0) / 2.0),
        "normal": ([2.0, 0.5], lambda x: phi((x - 2.0) / 0.5)),
        "lognormal": ([2.0, 0.3], lambda x: phi(math.log(x / 2.0) / 0.3)),
        "truncnormal": ([2.0, 1.0, 1.5, 4.0], lambda x: trunc(x, 2.0, 1.0, 1.5, 4.0)),
        "triangular": ([1.0, 1.5, 4.0], lambda x: tri(x, 1.0, 1.5, 4.0)),
    }


@pytest.mark.parametrize("kind", list(_cdfs()))
def test_marginals_follow_their_closed_form_cdf(kind):
    # Sobol' rows are stratified, so the sorted values sit at CDF ~ (k + 1/2) / n.
    params, cdf = _cdfs()[kind]
    n = 1024
    top = config({"method": "sobol", "n": n}, plant__beta1={kind: params})
    df = expand(top)
    v = np.sort(df.loc[df["replicate"] == 0, "plant.beta1"].to_numpy())
    assert len(v) == n
    f = np.array([cdf(x) for x in v])
    # Measured max |F - (k + 1/2)/n| = 0.47/n (inside one stratum); allow 1/n.
    assert np.max(np.abs(f - (np.arange(n) + 0.5) / n)) <= 1.0 / n


@pytest.mark.parametrize("kind", ["lognormal", "truncnormal", "triangular"])
def test_new_distributions_as_per_replicate_draws(kind):
    # Without [design], the new kinds are independent draws per replicate.
    from scipy.stats import kstest

    params, cdf = _cdfs()[kind]
    top = config(plant__beta1={kind: params})
    top["run"]["replications"] = 4000
    df = expand(top)
    v = df["plant.beta1"].to_numpy()
    assert len(np.unique(v)) == 4000
    d = kstest(v, np.vectorize(cdf)).statistic
    # Measured D <= 0.012; the 0.1 % critical value at n = 4000 is 0.031.
    assert d < 0.031


def test_correlation_gaussian_copula():
    n = 4096
    top = config(
        {
            "method": "sobol",
            "n": n,
            "correlation": {"keys": ["plant.c1", "plant.c2"], "matrix": [[1, 0.6], [0.6, 1]]},
        },
        plant__c1={"normal": [2e6, 1e5]},
        plant__c2={"normal": [2e5, 1e4]},
        plant__m1={"normal": [50.0, 2.0]},
    )
    df = expand(top)
    one = df[df["replicate"] == 0]
    r = np.corrcoef(one[["plant.c1", "plant.c2", "plant.m1"]].to_numpy().T)
    # Measured r12 = 0.59991, |r13|, |r23| < 8e-4, sd 0.02 % off.
    assert r[0, 1] == pytest.approx(0.6, abs=1e-3)
    assert abs(r[0, 2]) < 5e-3 and abs(r[1, 2]) < 5e-3
    # Normal marginals keep their moments under the copula.
    assert one["plant.c1"].mean() == pytest.approx(2e6, rel=1e-4)
    assert one["plant.c1"].std() == pytest.approx(1e5, rel=2e-3)


def test_expand_ids_cases_and_grid_multiply_with_the_design():
    top = config({"method": "sobol", "n": 4}, plant__m1={"uniform": [40.0, 60.0]})
    top["controller"] = {"law": "pid", "kp": [1e4, 1e5, 1e6]}
    top["case"] = [{"name": "a"}, {"name": "b", "damper": {"beta_max": 1e4}}]
    cfg = mrsweep.load_config(top)
    df = expand(cfg)
    assert len(df) == cfg.n_scenarios == 2 * 3 * 4 * 2
    assert (df["scenario_id"] == np.arange(len(df))).all()
    a = df[df["case"] == "a"]
    # replicate fastest, then design row, then grid point.
    assert list(a["replicate"][:4]) == [0, 1, 0, 1]
    assert list(a["design_row"][:8]) == [0, 0, 1, 1, 2, 2, 3, 3]
    assert (a["point_id"] == a["grid_point"] * 4 + a["design_row"]).all()
    # The design is common to the cases (same rows), the seed to every design row.
    b = df[df["case"] == "b"]
    np.testing.assert_array_equal(a["plant.m1"].to_numpy(), b["plant.m1"].to_numpy())
    assert a.groupby("replicate")["seed"].nunique().eq(1).all()
    # Every row equals the scenario the runner would build.
    for k in (0, 13, 37, 47):
        sc = cfg.scenario(k)
        row = df.iloc[k]
        assert sc.params["plant.m1"] == row["plant.m1"] and sc.seed == row["seed"]
        assert sc.params["controller.kp"] == row["controller.kp"]


def test_design_does_not_depend_on_replications_and_keys_on_seed():
    top = config({"method": "lhs", "n": 16}, plant__m1={"uniform": [40.0, 60.0]})
    d1 = mrsweep.load_config(top).design.unit
    top["run"]["replications"] = 7
    np.testing.assert_array_equal(d1, mrsweep.load_config(top).design.unit)
    top["run"]["seed"] = 4
    assert not np.array_equal(d1, mrsweep.load_config(top).design.unit)


def test_resolved_round_trips_with_the_design():
    top = config(
        {"method": "halton", "n": 10, "scramble": False},
        plant__m1={"triangular": [40.0, 50.0, 60.0]},
    )
    cfg = mrsweep.load_config(top)
    assert cfg.resolved["design"] == {"method": "halton", "n": 10, "scramble": False}
    again = mrsweep.load_config(cfg.resolved)
    assert again.hash == cfg.hash
    pd.testing.assert_frame_equal(expand(cfg), expand(again))
    top["design"]["scramble"] = True
    assert mrsweep.load_config(top).hash != cfg.hash


@pytest.mark.parametrize(
    "design,over,key,rule",
    [
        ({"method": "grid", "n": 8}, {}, "design.method", "must be one of"),
        ({"n": 8}, {}, "design.method", "missing required key"),
        ({"method": "sobol"}, {}, "design.n", "missing required key"),
        ({"method": "sobol", "n": 0}, {}, "design.n", ">= 1"),
        ({"method": "sobol", "n": 8, "seed": 1}, {}, "design.seed", "unknown key"),
        ({"method": "sobol", "n": 8, "scramble": 1}, {}, "design.scramble", "true or false"),
        ({"method": "sobol", "n": 8}, {"m1": 50.0}, "design", "at least one random axis"),
        (
            {"method": "saltelli", "n": 8, "correlation": {"keys": ["plant.m1", "plant.m2"],
                                                           "matrix": [[1, 0.5], [0.5, 1]]}},
            {}, "design.correlation", "independent inputs",
        ),
        (
            {"method": "sobol", "n": 8, "correlation": {"keys": ["plant.m1", "plant.c9"],
                                                        "matrix": [[1, 0.5], [0.5, 1]]}},
            {}, "design.correlation.keys", "not a random axis",
        ),
        (
            {"method": "sobol", "n": 8, "correlation": {"keys": ["plant.m1", "plant.m2"],
                                                        "matrix": [[1, 0.5], [0.4, 1]]}},
            {}, "design.correlation.matrix", "symmetric",
        ),
        (
            {"method": "sobol", "n": 8, "correlation": {"keys": ["plant.m1", "plant.m2"],
                                                        "matrix": [[1, 1.0], [1.0, 1]]}},
            {}, "design.correlation.matrix", "(-1, 1)",
        ),
        ({"method": "sobol", "n": 8}, {"m1": {"normal": [50.0, 100.0]}}, "plant.m1",
         "normal value at design row"),
        (None, {"m1": {"lognormal": [-1.0, 0.1]}}, "plant.m1", "median must be > 0"),
        (None, {"m1": {"truncnormal": [50.0, 1.0, 60.0, 40.0]}}, "plant.m1", "low must be < high"),
        (None, {"m1": {"triangular": [40.0, 70.0, 60.0]}}, "plant.m1", "low <= mode <= high"),
        (None, {"m1": {"lognormal": [50.0]}}, "plant.m1", "must be a list [median, sigma]"),
    ],
)  # fmt: skip
def test_design_config_errors_name_the_key(design, over, key, rule):
    top = config(design)
    top["plant"]["m1"] = {"uniform": [40.0, 60.0]}
    top["plant"]["m2"] = {"uniform": [400.0, 600.0]}
    if "m1" in over and over["m1"] == 50.0:
        top["plant"]["m2"] = 500.0
    top["plant"].update(over)
    with pytest.raises(ConfigError) as e:
        mrsweep.load_config(top)
    assert e.value.key == key and rule in e.value.rule, (e.value.key, e.value.rule)


def test_design_error_exits_2_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(
        '[run]\nt_end = 0.1\ndt = 1e-4\noutput = "out"\n'
        "[plant]\nm1 = { uniform = [40.0, 60.0] }\nm2 = 500.0\nc1 = 2e6\nc2 = 2e5\n"
        '[disturbance]\nkind = "harmonic"\namplitude = 1e-3\nfreq_hz = 5.0\n'
        '[design]\nmethod = "saltelli"\nn = 12\n'
    )
    assert main(["run", str(path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "design.n: saltelli needs a power of two" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_sweep_bits_independent_of_jobs_chunks_and_resume(tmp_path, monkeypatch):
    top = config(
        {"method": "sobol", "n": 8},
        plant__m1={"lognormal": [50.0, 0.1]},
        damper__beta_max={"truncnormal": [2e4, 5e3, 1e4, 3e4]},
    )
    top["controller"] = {"law": "skyhook"}
    ref = read_results(sweep(top, output=tmp_path / "a", jobs=1, chunk_size=16, progress=False))
    other = read_results(sweep(top, output=tmp_path / "b", jobs=2, chunk_size=3, progress=False))
    pd.testing.assert_frame_equal(ref, other, check_exact=True)
    assert ref["plant.m1"].nunique() == 8

    real = runner._batch
    calls = []

    def failing(options, params, columns, seeds, arrays):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("injected failure")
        return real(options, params, columns, seeds, arrays)

    monkeypatch.setattr(runner, "_batch", failing)
    with pytest.raises(runner.ChunkError):
        sweep(top, output=tmp_path / "c", jobs=1, chunk_size=5, progress=False)
    monkeypatch.setattr(runner, "_batch", real)
    sweep(top, output=tmp_path / "c", resume=True, progress=False)
    pd.testing.assert_frame_equal(ref, read_results(tmp_path / "c"), check_exact=True)
    # The table's inputs are expand()'s.
    inputs = expand(top)
    for k in ("plant.m1", "damper.beta_max", "seed"):
        np.testing.assert_array_equal(ref[k].to_numpy(), inputs[k].to_numpy())


def test_validate_prints_the_design(capsys):
    top = config({"method": "saltelli", "n": 8}, plant__m1={"uniform": [40.0, 60.0]})
    text = mrsweep.load_config(top).describe()
    assert "design: saltelli, 24 rows (n = 8 base samples x (d + 2))" in text
    assert "per design row" in text


def test_core_rules_are_checked_at_the_design_extremes():
    # n*h < 2 for the PID's derivative filter is a rule only the core knows: a design
    # column reaching n = 3e4 at dt = 1e-4 is refused before anything runs.
    top = config({"method": "sobol", "n": 8})
    top["controller"] = {"law": "pid", "kp": 1e4, "n": {"uniform": [100.0, 3e4]}}
    with pytest.raises(ConfigError) as e:
        mrsweep.load_config(top)
    assert "controller.n" in e.value.key
    top["controller"]["n"] = {"uniform": [100.0, 1e4]}
    assert mrsweep.load_config(top).design.n_rows == 8


# Regression pins (not truths): the first rows of each method's unit design at
# run.seed 3 (scipy 1.17's qmc). A change here means every [design] run's inputs
# changed: bump it on purpose, with a note in the README, never silently.
PINS = {
    "sobol": [[0.9637571787461638, 0.49076572991907597], [0.09928194805979729, 0.78817518055439]],
    "halton": [[0.14695321715025156, 0.532282566661209], [0.6469532171502516, 0.19894923332787579]],
    "lhs": [[0.8149362223970231, 0.1585086310730528], [0.21818226769007243, 0.25206839221525185]],
    "saltelli": [
        [0.9637571787461638, 0.49076572991907597],
        [0.10009582061320543, 0.49076572991907597],
    ],
}


@pytest.mark.parametrize("method", list(PINS))
def test_design_bits_are_pinned(method):
    top = config(
        {"method": method, "n": 4},
        plant__m1={"uniform": [40.0, 60.0]},
        plant__m2={"uniform": [400.0, 600.0]},
    )
    assert mrsweep.load_config(top).design.unit[:2].tolist() == PINS[method]


def test_iman_conover_keeps_each_columns_values_and_meets_the_rank_correlation():
    # Truth: Iman-Conover only permutes a column, so a Latin hypercube stays one (one
    # point per stratum), and the Spearman correlation approaches the target.
    from scipy.stats import spearmanr

    n = 512
    corr = {"keys": ["plant.c1", "plant.c2"], "matrix": [[1, 0.7], [0.7, 1]]}
    axes = {"plant__c1": {"uniform": [1.8e6, 2.2e6]}, "plant__c2": {"lognormal": [2e5, 0.2]}}
    ic = mrsweep.load_config(
        config({"method": "lhs", "n": n, "correlation": {**corr, "method": "iman-conover"}}, **axes)
    ).design.unit
    plain = mrsweep.load_config(config({"method": "lhs", "n": n}, **axes)).design.unit
    gc = mrsweep.load_config(config({"method": "lhs", "n": n, "correlation": corr}, **axes))
    for j in range(2):
        np.testing.assert_array_equal(np.sort(ic[:, j]), np.sort(plain[:, j]))
        counts = np.bincount(np.floor(ic[:, j] * n).astype(int), minlength=n)
        assert (counts == 1).all()
    # The Gaussian copula does not keep the strata (that is the point of the option).
    gcounts = np.bincount(np.floor(gc.design.unit[:, 1] * n).astype(int), minlength=n)
    assert not (gcounts == 1).all()
    rho = spearmanr(ic[:, 0], ic[:, 1]).statistic
    # Normal scores at r = 0.7 have Spearman 6/pi asin(0.35) = 0.6829; measured 0.6805.
    target = 6 / math.pi * math.asin(0.7 / 2)
    assert rho == pytest.approx(target, abs=0.02)
    assert (
        "correlated (iman-conover)"
        in mrsweep.load_config(
            config(
                {"method": "lhs", "n": n, "correlation": {**corr, "method": "iman-conover"}}, **axes
            )
        ).describe()
    )


def test_correlation_method_is_checked():
    top = config(
        {"method": "lhs", "n": 2, "correlation": {"keys": ["plant.m1", "plant.m2"],
                                                  "matrix": [[1, 0.5], [0.5, 1]], "method": "x"}},
        plant__m1={"uniform": [40.0, 60.0]},
        plant__m2={"uniform": [400.0, 600.0]},
    )  # fmt: skip
    with pytest.raises(ConfigError) as e:
        mrsweep.load_config(top)
    assert e.value.key == "design.correlation.method"
    top["design"]["correlation"]["method"] = "iman-conover"
    with pytest.raises(ConfigError) as e:
        mrsweep.load_config(top)
    assert e.value.key == "design.n" and "more points" in e.value.rule
