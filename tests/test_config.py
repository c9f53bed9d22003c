"""Config loading and validation (the README's Config): every rule names its dotted key."""

from __future__ import annotations

import copy
import math
import pickle
import warnings
from pathlib import Path
from typing import Any

import mrsweep
import numpy as np
import pytest
from mrsweep.config import Config, load_config
from mrsweep.errors import ConfigError, MrsweepWarning


def valid() -> dict[str, Any]:
    """A small valid config (fresh copy each call)."""
    return {
        "run": {"name": "t", "t_end": 2.0, "dt": 1e-3, "seed": 3},
        "plant": {"m1": 10.0, "m2": 2.0, "c1": 1e4, "c2": 2e3, "beta1": 5.0},
        "damper": {"model": "viscous", "beta_min": 0.0, "beta_max": 500.0},
        "controller": {"law": "passive", "command": 100.0},
        "disturbance": {"kind": "harmonic", "amplitude": 0.01, "freq_hz": 2.0},
    }


def with_cases() -> dict[str, Any]:
    d = valid()
    d["case"] = [
        {"name": "passive"},
        {"name": "pid", "controller": {"law": "pid", "kp": 1e3, "ki": 10.0}},
    ]
    return d


def _set(path: str, value: Any):
    def mutate(d: dict[str, Any]) -> None:
        *head, last = path.split(".")
        t = d
        for k in head:
            t = t[int(k)] if isinstance(t, list) else t.setdefault(k, {})
        t[last] = value

    return mutate


def _del(path: str):
    def mutate(d: dict[str, Any]) -> None:
        *head, last = path.split(".")
        t = d
        for k in head:
            t = t[k]
        del t[last]

    return mutate


def _seq(*fs):
    def mutate(d: dict[str, Any]) -> None:
        for f in fs:
            f(d)

    return mutate


MALFORMED = [
    # (id, base, mutation, expected key, substring of the rule)
    ("unknown key", valid, _set("plant.mass", 1.0), "plant.mass", "unknown key"),
    ("unknown section", valid, _set("plnt", {}), "plnt", "unknown key"),
    ("unknown run key", valid, _set("run.tend", 1.0), "run.tend", "unknown key"),
    ("wrong type", valid, _set("plant.m1", "abc"), "plant.m1", "must be a number, got 'abc'"),
    ("bool is not a number", valid, _set("plant.m2", True), "plant.m2", "must be a number"),
    ("mass zero", valid, _set("plant.m1", 0), "plant.m1", "> 0"),
    ("mass negative", valid, _set("plant.m2", -1.5), "plant.m2", "> 0"),
    ("dt negative", valid, _set("run.dt", -1e-3), "run.dt", "> 0"),
    ("dt zero", valid, _set("run.dt", 0.0), "run.dt", "> 0"),
    ("dt >= t_end", valid, _set("run.dt", 2.0), "run.dt", "< run.t_end"),
    ("dt beyond RK4", valid, _set("plant.c1", 1e9), "run.dt", "omega_max"),
    (
        "damped RK4",
        valid,
        _seq(_set("controller.law", "pid"), _set("damper.beta_max", 1e6)),
        "run.dt",
        "|R(lambda*dt)|",
    ),
    ("beta_min > beta_max", valid, _set("damper.beta_min", 600.0), "damper.beta_min", "<="),
    ("NaN", valid, _set("plant.c2", math.nan), "plant.c2", "nan"),
    ("NaN beta", valid, _set("damper.beta_max", math.nan), "damper.beta_max", "nan"),
    ("inf not allowed", valid, _set("plant.m1", math.inf), "plant.m1", "finite"),
    ("huge int", valid, _set("plant.m1", 10**400), "plant.m1", "finite"),
    ("empty axis", valid, _set("plant.m2", []), "plant.m2", "empty"),
    ("bad axis element", valid, _set("plant.m2", [1.0, -2.0]), "plant.m2", "axis element 1"),
    ("linspace short", valid, _set("plant.m2", {"linspace": [1, 2]}), "plant.m2", "linspace"),
    ("linspace n=0", valid, _set("plant.m2", {"linspace": [1, 2, 0]}), "plant.m2", "n must"),
    ("linspace n float", valid, _set("plant.m2", {"linspace": [1, 2, 3.0]}), "plant.m2", "integer"),
    ("linspace to 0", valid, _set("plant.m2", {"linspace": [0, 2, 3]}), "plant.m2", "> 0"),
    ("geomspace sign", valid, _set("plant.m2", {"geomspace": [-1, 2, 3]}), "plant.m2", "sign"),
    (
        "two axis forms",
        valid,
        _set("plant.m2", {"linspace": [1, 2, 2], "uniform": [1, 2]}),
        "plant.m2",
        "exactly one",
    ),
    ("uniform reversed", valid, _set("plant.m2", {"uniform": [3, 2]}), "plant.m2", "low must be"),
    ("normal sd < 0", valid, _set("plant.m2", {"normal": [3, -1]}), "plant.m2", "sd"),
    (
        "normal draw breaks rule",
        valid,
        _seq(_set("run.replications", 200), _set("plant.m2", {"normal": [1.0, 2.0]})),
        "plant.m2",
        "replicate",
    ),
    ("int swept", valid, _set("run.replications", [1, 2]), "run.replications", "cannot be swept"),
    (
        "string swept",
        valid,
        _set("plant.contact", ["unilateral"]),
        "plant.contact",
        "cannot be swept",
    ),
    ("int as float", valid, _set("run.seed", 1.0), "run.seed", "integer"),
    ("seed negative", valid, _set("run.seed", -1), "run.seed", ">= 0"),
    ("unknown law", valid, _set("controller.law", "fuzzy"), "controller.law", "must be one of"),
    (
        "unknown kind",
        valid,
        _set("disturbance.kind", "earthquake"),
        "disturbance.kind",
        "must be one of",
    ),
    ("unknown model", valid, _set("damper.model", "ferrofluid"), "damper.model", "must be one of"),
    ("missing m1", valid, _del("plant.m1"), "plant.m1", "missing"),
    ("missing t_end", valid, _del("run.t_end"), "run.t_end", "missing"),
    ("missing kind", valid, _del("disturbance.kind"), "disturbance.kind", "missing"),
    ("missing freq", valid, _del("disturbance.freq_hz"), "disturbance.freq_hz", "missing"),
    ("missing run", valid, _del("run"), "run", "missing"),
    ("section not a table", valid, _set("plant", 3), "plant", "table"),
    (
        "command out of range",
        valid,
        _set("controller.command", 900.0),
        "controller.command",
        "range",
    ),
    ("rate too fast", valid, _set("controller.rate_hz", 5000.0), "controller.rate_hz", "run.dt"),
    (
        "alpha > 1",
        valid,
        _seq(_set("controller.law", "hybrid"), _set("controller.alpha", 1.5)),
        "controller.alpha",
        "in [0, 1]",
    ),
    ("phase word", valid, _set("disturbance.phase", "sometimes"), "disturbance.phase", '"random"'),
    (
        "f_hi <= f_lo",
        valid,
        _set("disturbance", {"kind": "band-limited-noise", "rms": 0.01, "f_lo": 5.0, "f_hi": 5.0}),
        "disturbance.f_hi",
        "> disturbance.f_lo",
    ),
    (
        "bad harmonic",
        valid,
        _set(
            "disturbance",
            {
                "kind": "multi-harmonic",
                "harmonics": [
                    {"amplitude": 0.01, "freq_hz": 2.0},
                    {"amplitude": 0.01, "freq_hz": -1},
                ],
            },
        ),
        "disturbance.harmonics.1.freq_hz",
        "> 0",
    ),
    (
        "harmonics empty",
        valid,
        _set("disturbance", {"kind": "multi-harmonic", "harmonics": []}),
        "disturbance.harmonics",
        "non-empty",
    ),
    (
        "record out of range",
        valid,
        _set("run.record", {"scenarios": [0, 5]}),
        "run.record.scenarios",
        "range",
    ),
    # The core's rule for n (1 <= n <= 64), which the config used to state as ">= 1".
    (
        "bouc-wen n < 1",
        valid,
        _set("damper", {"model": "bouc-wen", "n": 0.5}),
        "damper.n",
        "in [1, 64]",
    ),
    ("duplicate case", with_cases, _set("case.1.name", "passive"), "case[1].name", "duplicate"),
    (
        "case without name",
        with_cases,
        _del_case_name := (lambda d: d["case"][0].pop("name")),
        "case[0].name",
        "missing",
    ),
    (
        "error in a case",
        with_cases,
        _set("case.1.controller.kp", "x"),
        "case.pid.controller.kp",
        "number",
    ),
    (
        "unknown key in a case",
        with_cases,
        _set("case.1.controller.kpp", 1.0),
        "case.pid.controller.kpp",
        "unknown",
    ),
    ("run in a case", with_cases, _set("case.1.run", {"dt": 1e-4}), "case.pid.run", "global"),
    ("case not a list", valid, _set("case", {"name": "x"}), "case", "array of tables"),
    # Drift cases: rules the config and the core used to state differently.
    (
        "typo gets the nearest key",
        valid,
        _set("controller.kpp", 1.0),
        "controller.kpp",
        "did you mean controller.kp?",
    ),
    (
        "typo in a case",
        with_cases,
        _set("case.1.controller.kpp", 1.0),
        "case.pid.controller.kpp",
        "did you mean case.pid.controller.kp?",
    ),
    (
        "chirp phase word",
        valid,
        _set(
            "disturbance",
            {
                "kind": "chirp",
                "amplitude": 1e-3,
                "f_start": 0.0,
                "f_end": 5.0,
                "phase": "often",
            },
        ),
        "disturbance.phase",
        '"random"',
    ),
    (
        "chirp f_end < 0",
        valid,
        _set(
            "disturbance",
            {
                "kind": "chirp",
                "amplitude": 1e-3,
                "f_start": 0.0,
                "f_end": -5.0,
            },
        ),
        "disturbance.f_end",
        ">= 0",
    ),
    (
        "shock amplitude < 0",
        valid,
        _set(
            "disturbance",
            {
                "kind": "shock",
                "amplitude": -1e-3,
                "duration": 0.1,
            },
        ),
        "disturbance.amplitude",
        ">= 0",
    ),
    (
        "bouc-wen c0a < 0",
        valid,
        _set("damper", {"model": "bouc-wen", "c0a": -1.0}),
        "damper.c0a",
        ">= 0",
    ),
    (
        "bouc-wen n > 64",
        valid,
        _set("damper", {"model": "bouc-wen", "n": 65.0}),
        "damper.n",
        "in [1, 64]",
    ),
    (
        "v_ref is bouc-wen's",
        valid,
        _set("damper", {"model": "bouc-wen", "v_ref": 0.0}),
        "damper.v_ref",
        "> 0",
    ),
    (
        "passive bouc-wen command beyond the preset's v_max",
        valid,
        _seq(_set("damper", {"model": "bouc-wen"}), _set("controller.command", 3.0)),
        "controller.command",
        "[0.0, 2.25] V",
    ),
    (
        "harmonic typo",
        valid,
        _set(
            "disturbance",
            {
                "kind": "multi-harmonic",
                "harmonics": [{"amplitude": 0.01, "freq_hz": 2.0, "phse": 1.0}],
            },
        ),
        "disturbance.harmonics.0.phse",
        "did you mean disturbance.harmonics.0.phase?",
    ),
]


#: Values the core always accepted and the config used to refuse.
NOW_VALID = [
    (
        "harmonic phase random",
        {"kind": "harmonic", "amplitude": 0.01, "freq_hz": 2.0, "phase": "random"},
    ),
    (
        "chirp phase random",
        {
            "kind": "chirp",
            "amplitude": 1e-3,
            "f_start": 1.0,
            "f_end": 5.0,
            "phase": "random",
        },
    ),
    ("chirp from 0 Hz", {"kind": "chirp", "amplitude": 1e-3, "f_start": 0.0, "f_end": 5.0}),
    ("chirp down to 0 Hz", {"kind": "chirp", "amplitude": 1e-3, "f_start": 5.0, "f_end": 0.0}),
]


@pytest.mark.parametrize(("dist",), [pytest.param(d, id=i) for i, d in NOW_VALID])
def test_core_rules_accepted(dist: dict[str, Any]) -> None:
    d = valid()
    d["disturbance"] = dist
    cfg = load_config(d)
    assert cfg.resolved["case"][0]["disturbance"]["kind"] == dist["kind"]
    m = mrsweep.simulate(cfg, every=0).metrics
    assert m["status"] == "ok"


@pytest.mark.parametrize(
    ("base", "mutate", "key", "rule"),
    [pytest.param(b, m, k, r, id=i) for i, b, m, k, r in MALFORMED],
)
def test_malformed(base, mutate, key: str, rule: str) -> None:
    d = base()
    mutate(d)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MrsweepWarning)
        with pytest.raises(ConfigError) as info:
            load_config(d)
    err = info.value
    assert err.key == key, str(err)
    assert rule in err.rule, str(err)
    assert str(err) == f"{key}: {err.rule}"
    assert isinstance(err, ValueError)


def test_base_error_inside_case_names_the_case() -> None:
    # A base value that only breaks a rule in one case says which case.
    d = with_cases()
    d["case"][1]["damper"] = {"beta_max": 50.0}  # the base passive command 100 is out of range
    d["case"][1]["controller"] = {"law": "passive"}
    d["case"][1]["controller"]["command"] = 100.0
    with pytest.raises(ConfigError) as info:
        load_config(d)
    assert info.value.key == "case.pid.controller.command"
    d["case"][1]["controller"] = {}
    with pytest.raises(ConfigError) as info:
        load_config(d)
    assert info.value.key == "controller.command"
    assert "(in case 'pid')" in info.value.rule


def test_missing_key_in_explicit_case() -> None:
    d = with_cases()
    del d["disturbance"]
    d["case"][0]["disturbance"] = {"kind": "harmonic", "amplitude": 0.01, "freq_hz": 1.0}
    d["case"][1]["disturbance"] = {"kind": "harmonic", "amplitude": 0.01}
    with pytest.raises(ConfigError) as info:
        load_config(d)
    assert info.value.key == "case.pid.disturbance.freq_hz"


# ---------------------------------------------------------------- recorded files


def _recorded(tmp_path: Path, name: str) -> dict[str, Any]:
    d = valid()
    d["disturbance"] = {"kind": "recorded", "path": str(tmp_path / name)}
    return d


@pytest.mark.parametrize(
    ("name", "content", "reason"),
    [
        ("absent.csv", None, "cannot read"),
        ("nocol.csv", "t,z\n0,0\n1,0\n", "no column 'z0'"),
        ("short.csv", "t,z0\n0,0\n", "at least 2 rows"),
        ("nonmono.csv", "t,z0\n0,0\n1,0.1\n1,0.2\n", "strictly increasing"),
        ("nan.csv", "t,z0\n0,0\n1,\n2,0\n", "NaN"),
        ("text.csv", "t,z0\n0,a\n1,b\n", "numeric"),
        ("bad.txt", "t,z0\n0,0\n1,0\n", ".csv or .parquet"),
    ],
)
def test_recorded_errors(tmp_path: Path, name: str, content: str | None, reason: str) -> None:
    if content is not None:
        (tmp_path / name).write_text(content)
    with pytest.raises(ConfigError) as info:
        load_config(_recorded(tmp_path, name))
    assert info.value.key == "disturbance.path"
    assert reason in info.value.rule, str(info.value)


def test_recorded_csv_and_parquet(tmp_path: Path) -> None:
    pd = pytest.importorskip("pandas")
    t = np.linspace(0.0, 2.0, 201)
    frame = pd.DataFrame({"t": t, "z0": 0.01 * np.sin(t), "v0": 0.01 * np.cos(t)})
    frame.to_csv(tmp_path / "rec.csv", index=False)
    cfg = load_config(_recorded(tmp_path, "rec.csv"))
    arrays = cfg.cases[0].arrays
    assert set(arrays) == {"disturbance.t", "disturbance.z0", "disturbance.v0"}
    assert arrays["disturbance.t"].dtype == np.float64
    np.testing.assert_allclose(arrays["disturbance.z0"], frame["z0"])
    assert cfg.scenario(0).arrays.keys() == arrays.keys()

    pytest.importorskip("pyarrow")
    frame[["t", "z0"]].to_parquet(tmp_path / "rec.parquet")
    cfg2 = load_config(_recorded(tmp_path, "rec.parquet"))
    assert set(cfg2.cases[0].arrays) == {"disturbance.t", "disturbance.z0"}

    # The hash covers the file's bytes.
    before = cfg.hash
    frame.assign(z0=frame["z0"] * 2).to_csv(tmp_path / "rec.csv", index=False)
    assert load_config(_recorded(tmp_path, "rec.csv")).hash != before


def test_recorded_path_is_relative_to_the_config_file(tmp_path: Path) -> None:
    sub = tmp_path / "cfg"
    sub.mkdir()
    (sub / "rec.csv").write_text("t,z0\n0,0\n1,0.01\n2,0\n")
    (sub / "run.toml").write_text(
        """
[run]
t_end = 2.0
dt = 1e-3
[plant]
m1 = 10.0
m2 = 2.0
c1 = 1e4
c2 = 2e3
[disturbance]
kind = "recorded"
path = "rec.csv"
"""
    )
    cfg = load_config(sub / "run.toml")
    path = cfg.resolved["case"][0]["disturbance"]["path"]
    assert Path(path).is_absolute() and Path(path) == sub / "rec.csv"
    assert cfg.name == "run"  # the file's stem
    assert cfg.source == sub / "run.toml"


# ---------------------------------------------------------------- valid configs


def test_defaults_resolved() -> None:
    d = valid()
    del d["controller"]
    del d["damper"]
    cfg = load_config(d)
    assert isinstance(cfg, Config)
    case = cfg.resolved["case"][0]
    assert case["name"] == "base"
    assert case["plant"]["gravity"] == 9.81
    assert case["plant"]["contact"] == "unilateral"
    assert case["plant"]["equations"] == "newton"
    assert case["damper"] == {"model": "viscous", "tau": 0.0, "beta_min": 0.0, "beta_max": math.inf}
    assert case["controller"]["law"] == "passive"
    assert case["controller"]["command"] == 0.0  # beta_min
    assert "rate_hz" not in case["controller"]
    run = cfg.resolved["run"]
    assert run["replications"] == 1 and run["t_start_metrics"] == 0.0
    assert run["initial_state"] == {"z1": 0.0, "v1": 0.0, "z2": 0.0, "v2": 0.0}
    assert run["output"] == "results/t" and cfg.output == Path("results/t")
    assert cfg.chunk_size is None and "chunk_size" not in run
    assert cfg.n_scenarios == 1 and cfg.seed == 3 and cfg.replications == 1

    c = cfg.cases[0]
    assert c.options["controller.law"] == "passive"
    assert c.options["damper.model"] == "viscous"
    assert c.params["plant.m1"] == 10.0
    assert c.params["damper.beta_max"] == math.inf
    assert c.params["controller.command"] == 0.0
    assert "controller.rate_hz" not in c.params
    assert c.params["run.dt"] == 1e-3 and c.params["run.initial_state.z2"] == 0.0


def test_passive_default_command_follows_beta_min() -> None:
    d = valid()
    del d["controller"]["command"]
    d["damper"]["beta_min"] = 50.0
    assert load_config(d).cases[0].params["controller.command"] == 50.0
    d["damper"]["beta_min"] = -math.inf
    assert load_config(d).cases[0].params["controller.command"] == 0.0
    d["damper"]["beta_min"] = [0.0, 10.0]
    with pytest.raises(ConfigError) as info:
        load_config(d)
    assert info.value.key == "controller.command"


def test_other_models_keys_are_ignored() -> None:
    d = valid()
    d["damper"].update({"c0": 10.0, "i_max": "not checked", "preset": 3})  # bingham/bouc-wen keys
    d["controller"].update({"kp": "x", "c_sky": -1})  # pid/skyhook keys, law is passive
    cfg = load_config(d)
    assert "damper.c0" not in cfg.cases[0].params
    assert "controller.kp" not in cfg.cases[0].params
    assert "c0" not in cfg.resolved["case"][0]["damper"]


def test_models_laws_kinds() -> None:
    d = valid()
    d["damper"] = {"model": "bingham", "c0": 100.0, "fy0": 20.0, "fy_gain": 50.0}
    d["controller"] = {"law": "skyhook", "variant": "on-off", "c_sky": 800.0}
    d["disturbance"] = {
        "kind": "multi-harmonic",
        "harmonics": [
            {"amplitude": 0.01, "freq_hz": 2.0, "phase": "random"},
            {"amplitude": [0.001, 0.002], "freq_hz": 4.0},
        ],
    }
    cfg = load_config(d)
    c = cfg.cases[0]
    assert c.options["disturbance.harmonics.0.phase"] == "random"
    assert "disturbance.harmonics.0.phase" not in c.params
    assert c.params["disturbance.harmonics.1.phase"] == 0.0
    assert c.params["damper.i_max"] == 2.0 and c.params["damper.v_eps"] == 1e-3
    assert c.options["controller.variant"] == "on-off"
    assert [a.key for a in c.axes] == ["disturbance.harmonics.1.amplitude"]

    d["damper"] = {"model": "bouc-wen", "eta": 190.0}
    cfg = load_config(d)
    assert cfg.cases[0].options["damper.preset"] == "spencer1997"
    assert cfg.cases[0].params["damper.eta"] == 190.0
    assert "damper.alpha_a" not in cfg.cases[0].params  # None: the core's preset fills it

    for dist in (
        {"kind": "band-limited-noise", "rms": 0.01, "f_lo": 0.5, "f_hi": 20.0},
        {"kind": "uniform-random", "amplitude": 0.01, "sample_hz": 10.0},
        {"kind": "shock", "amplitude": 0.05, "duration": 0.1},
        {"kind": "bump", "height": 0.05, "length": 1.0, "speed": 10.0},
        {"kind": "chirp", "amplitude": 0.01, "f_start": 0.5, "f_end": 20.0},
    ):
        d["disturbance"] = dist
        cfg = load_config(d)
        assert cfg.cases[0].options["disturbance.kind"] == dist["kind"]
    assert cfg.cases[0].params["disturbance.phase"] == 0.0


def test_warnings() -> None:
    d = valid()
    d["plant"]["equations"] = "as-printed"
    with pytest.warns(MrsweepWarning, match="as-printed"):
        cfg = load_config(d)
    assert any("Newton" in w for w in cfg.warnings)

    d = valid()
    d["damper"] = {"beta_min": -math.inf, "beta_max": math.inf}
    d["controller"] = {"law": "pid", "kp": 100.0}
    with pytest.warns(MrsweepWarning, match="not an MR damper"):
        cfg = load_config(d)
    assert cfg.cases[0].params["damper.beta_min"] == -math.inf


def test_sections_from_cases_alone() -> None:
    d = valid()
    dist = d.pop("disturbance")
    d["case"] = [
        {"name": "a", "disturbance": dist},
        {"name": "b", "disturbance": {**dist, "freq_hz": [1.0, 3.0]}},
    ]
    cfg = load_config(d)
    assert [c.name for c in cfg.cases] == ["a", "b"]
    assert cfg.n_scenarios == 3
    assert cfg.swept_keys == ["disturbance.freq_hz"]


def test_deep_merge_keeps_base_keys() -> None:
    cfg = load_config(with_cases())
    pid = cfg.case("pid")
    assert pid.params["controller.kp"] == 1e3 and pid.params["controller.ki"] == 10.0
    assert pid.params["plant.m1"] == 10.0
    assert "controller.command" not in pid.params  # passive-only key of the base, ignored
    assert cfg.case("passive").params["controller.command"] == 100.0


def _reverse(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _reverse(v) for k, v in reversed(list(obj.items()))}
    if isinstance(obj, list):
        return [_reverse(v) for v in obj]
    return obj


def test_hash_round_trip() -> None:
    d = with_cases()
    d["plant"]["m2"] = {"linspace": [1.0, 3.0, 3]}
    cfg = load_config(d)
    assert len(cfg.hash) == 64
    assert load_config(copy.deepcopy(d)).hash == cfg.hash
    assert load_config(_reverse(d)).hash == cfg.hash  # key order (one axis: ids unchanged)
    assert load_config(cfg.resolved).hash == cfg.hash  # resolved is a valid input
    assert load_config(cfg) is cfg

    ints = copy.deepcopy(d)
    ints["plant"]["m1"] = 10  # int and float are the same value
    assert load_config(ints).hash == cfg.hash

    changed = copy.deepcopy(d)
    changed["plant"]["c2"] = 2001.0
    assert load_config(changed).hash != cfg.hash
    changed = copy.deepcopy(d)
    changed["run"]["seed"] = 4
    assert load_config(changed).hash != cfg.hash

    # With two axes, their order fixes the ids, so it changes the hash.
    two = copy.deepcopy(d)
    two["plant"]["c2"] = [2e3, 3e3]
    swapped = copy.deepcopy(two)
    swapped["plant"] = _reverse(two["plant"])
    a, b = load_config(two), load_config(swapped)
    assert a.cases[0].axis_keys == ["plant.m2", "plant.c2"]
    assert b.cases[0].axis_keys == ["plant.c2", "plant.m2"]
    assert a.hash != b.hash
    assert load_config(b.resolved).hash == b.hash


def test_toml_file(tmp_path: Path) -> None:
    p = tmp_path / "sweep.toml"
    p.write_text(
        """
[run]
name = "t"
t_end = 2.0
dt = 1e-3
seed = 3

[plant]
m1 = 10.0
m2 = 2.0
c1 = 1e4
c2 = 2e3
beta1 = 5.0

[damper]
model = "viscous"
beta_min = 0.0
beta_max = 500.0

[controller]
law = "passive"
command = 100.0

[disturbance]
kind = "harmonic"
amplitude = 0.01
freq_hz = 2.0
"""
    )
    assert load_config(p).hash == load_config(valid()).hash
    assert load_config(str(p)).hash == load_config(valid()).hash


def test_toml_inf(tmp_path: Path) -> None:
    p = tmp_path / "inf.toml"
    text = "[run]\nt_end = 1.0\ndt = 1e-3\n[plant]\nm1 = 1.0\nm2 = 1.0\nc1 = 100.0\nc2 = 100.0\n"
    text += '[damper]\nbeta_min = -inf\nbeta_max = inf\n[controller]\nlaw = "pid"\n'
    text += '[disturbance]\nkind = "harmonic"\namplitude = 0.01\nfreq_hz = 1.0\n'
    p.write_text(text)
    with pytest.warns(MrsweepWarning):
        cfg = load_config(p)
    assert cfg.cases[0].params["damper.beta_min"] == -math.inf
    p.write_text(text.replace("m1 = 1.0", "m1 = nan"))
    with pytest.raises(ConfigError) as info:
        load_config(p)
    assert info.value.key == "plant.m1"


def test_toml_syntax_error(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text("[run]\nt_end = 1.0\ndt = = 2\n")
    with pytest.raises(ConfigError) as info:
        load_config(p)
    assert info.value.key == ""
    assert "line 3" in info.value.rule


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path / "nope.toml")
    assert info.value.key == ""
    assert "nope.toml" in info.value.rule


def test_not_a_config() -> None:
    with pytest.raises(ConfigError) as info:
        load_config(42)  # type: ignore[arg-type]
    assert info.value.key == ""


def test_config_error_pickles() -> None:
    err = ConfigError("case.pid.controller.kp", "must be a number, got 'x'")
    back = pickle.loads(pickle.dumps(err))
    assert isinstance(back, ConfigError)
    assert back.key == err.key and back.rule == err.rule
    assert str(back) == "case.pid.controller.kp: must be a number, got 'x'"


def test_config_pickles() -> None:
    cfg = load_config(with_cases())
    back = pickle.loads(pickle.dumps(cfg))
    assert back.hash == cfg.hash and back.n_scenarios == cfg.n_scenarios
    assert back.scenario(1).params == cfg.scenario(1).params


def test_run_axes_and_record() -> None:
    d = valid()
    d["run"]["dt"] = [1e-3, 5e-4]
    d["run"]["t_end"] = {"linspace": [1.0, 2.0, 2]}
    d["run"]["record"] = {"scenarios": [3, 0, 3], "every": 10}
    d["run"]["chunk_size"] = 2
    cfg = load_config(d)
    assert cfg.cases[0].axis_keys == ["run.t_end", "run.dt"]  # as written in [run]
    assert cfg.n_scenarios == 4
    assert cfg.record_scenarios == [0, 3] and cfg.record_every == 10
    assert cfg.chunk_size == 2 and cfg.chunks() == [(0, 2), (2, 4)]
    d["run"]["t_start_metrics"] = 1.0  # must be < every t_end
    with pytest.raises(ConfigError) as info:
        load_config(d)
    assert info.value.key == "run.t_start_metrics"


def test_describe() -> None:
    d = with_cases()
    d["case"][1]["controller"]["kp"] = {"uniform": [0.0, 1e3]}
    d["plant"]["m2"] = [1.0, 2.0]
    text = load_config(d).describe()
    for s in ("'passive'", "'pid'", "plant.m2", "controller.kp", "uniform", "total: 4 scenarios"):
        assert s in text


#: The example configs' hashes before the schema moved into the core: a run
#: started before resumes after (the hash is what --resume compares).
EXAMPLE_HASHES = {
    "grid.toml": "3f3915c3b2bd8ca60dd67688c016293f7f699aca60e0cb5642ec4a7764582d51",
    "paper.toml": "09911213f82b8970782d7103cf115f05d94d930b71eef02f2a704bfad0822d02",
    "quick.toml": "5f3cd674ffe8d1143a9fe178627cfde6e8ef4049cbd6d020836ee13c34051bca",
}


@pytest.mark.parametrize("name", sorted(EXAMPLE_HASHES))
def test_example_hashes_are_stable(name: str) -> None:
    path = Path(__file__).resolve().parents[1] / "examples" / name
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MrsweepWarning)
        assert load_config(path).hash == EXAMPLE_HASHES[name]
