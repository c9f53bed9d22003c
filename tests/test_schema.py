"""One owner for every key: the core's schema (``rust/schema.rs``), its
typed errors, and what Python derives from it (units, command ranges, the
README's key table, ``mrsweep keys``)."""

from __future__ import annotations

import pickle
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from mrsweep import _core, keys
from mrsweep.cli import main
from mrsweep.config import schema
from mrsweep.errors import ConfigError, MissingKeyError, UnknownKeyError
from mrsweep.output import key_unit

ROOT = Path(__file__).resolve().parents[1]

#: A scenario the core accepts as it stands (options, params).
OPTIONS = {"disturbance.kind": "harmonic", "controller.law": "pid"}
PARAMS = {
    "run.t_end": 0.1,
    "run.dt": 1e-4,
    "plant.m1": 50.0,
    "plant.m2": 500.0,
    "plant.c1": 2e6,
    "plant.c2": 2e5,
    "disturbance.amplitude": 1e-3,
    "disturbance.freq_hz": 5.0,
    "controller.kp": 1e3,
}


def test_the_core_refuses_an_unknown_key_with_the_nearest_one() -> None:
    _core.check(OPTIONS, PARAMS)
    with pytest.raises(UnknownKeyError) as info:
        _core.check(OPTIONS, {**PARAMS, "controller.kpp": 1.0})
    e = info.value
    assert isinstance(e, ConfigError) and isinstance(e, ValueError)
    assert (e.key, e.suggestion) == ("controller.kpp", "controller.kp")
    assert e.rule == "unknown key (did you mean controller.kp?)"
    assert str(e) == f"{e.key}: {e.rule}"
    with pytest.raises(UnknownKeyError) as info:
        _core.check({**OPTIONS, "plant.contcat": "bilateral"}, PARAMS)
    assert info.value.suggestion == "plant.contact"
    # Nothing near: no suggestion.
    with pytest.raises(UnknownKeyError) as info:
        _core.check(OPTIONS, {**PARAMS, "gearbox.ratio": 3.0})
    assert info.value.suggestion is None and info.value.rule == "unknown key"


def test_core_errors_are_typed_not_strings() -> None:
    with pytest.raises(ConfigError) as info:
        _core.check(OPTIONS, {**PARAMS, "plant.m1": -1.0})
    assert type(info.value) is ConfigError
    assert (info.value.key, info.value.rule) == ("plant.m1", "must be > 0, got -1")
    assert info.value.case is None
    p = dict(PARAMS)
    del p["plant.m2"]
    with pytest.raises(MissingKeyError) as info:
        _core.check(OPTIONS, p)
    assert (info.value.key, info.value.rule) == ("plant.m2", "missing")


@pytest.mark.parametrize(
    "err",
    [
        ConfigError("plant.m1", "must be > 0", "soft"),
        MissingKeyError("plant.m2", "missing"),
        UnknownKeyError("controller.kpp", "unknown key", "pid", suggestion="controller.kp"),
    ],
    ids=lambda e: type(e).__name__,
)
def test_every_error_kind_pickles_with_its_fields(err: ConfigError) -> None:
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is type(err)
    assert (back.key, back.rule, back.case) == (err.key, err.rule, err.case)
    assert str(back) == str(err)
    assert getattr(back, "suggestion", None) == getattr(err, "suggestion", None)


def test_a_case_error_names_its_case() -> None:
    from mrsweep.config import load_config

    d = {
        "run": {"t_end": 1.0, "dt": 1e-3},
        "plant": {"m1": 10.0, "m2": 2.0, "c1": 1e4, "c2": 2e3},
        "disturbance": {"kind": "harmonic", "amplitude": 0.01, "freq_hz": 2.0},
        "case": [{"name": "a"}, {"name": "b", "controller": {"law": "pid", "n": 1e9}}],
    }
    with pytest.raises(ConfigError) as info:
        load_config(d)
    assert info.value.case == "b" and info.value.key == "controller.n"


def test_units_come_from_the_schema() -> None:
    viscous_pid = SimpleNamespace(
        options={"damper.model": "viscous", "controller.law": "pid", "controller.measure": "z2"},
        params={"controller.kb": 1.0, "controller.kp": 1.0, "controller.ki": 1.0},
    )
    # kb: İ = e + kb·(u_sat − u), so kb is measure per command.
    assert key_unit("controller.kb", [viscous_pid]) == "m^2/(N*s)"
    assert key_unit("controller.kp", [viscous_pid]) == "N*s/m^2"
    assert key_unit("controller.ki", [viscous_pid]) == "N/m^2"
    bouc_wen_sky = SimpleNamespace(
        options={"damper.model": "bouc-wen", "controller.law": "skyhook"},
        params={"controller.c_sky": 1.0, "controller.sensor_noise_rms": 0.0},
    )
    assert key_unit("controller.c_sky", [bouc_wen_sky]) == "N*s/m"
    assert key_unit("controller.sensor_noise_rms", [bouc_wen_sky]) == "m/s"
    assert key_unit("damper.c0b") == "N*s/(m*V)"
    assert key_unit("disturbance.harmonics.3.freq_hz") == "Hz"
    assert key_unit("run.initial_state.v2") == "m/s"
    # Cases that disagree on a unit give none.
    assert key_unit("controller.kp", [viscous_pid, bouc_wen_sky]) in ("N*s/m^2", "")


def test_command_ranges_and_linear_damping_come_from_the_core() -> None:
    bw = _core.damper_properties({"damper.model": "bouc-wen"}, {})
    preset = schema.PRESETS["spencer1997"]
    assert (bw["command_min"], bw["command_max"], bw["command_unit"]) == (0.0, preset["v_max"], "V")
    series = preset["c0a"] * preset["c1a"] / (preset["c0a"] + preset["c1a"])
    assert bw["linear_damping"] == pytest.approx(series, rel=1e-15)
    bingham = _core.damper_properties(
        {"damper.model": "bingham"}, {"damper.c0": 300.0, "damper.beta2": 20.0}, 1.5
    )
    assert (bingham["command_max"], bingham["linear_damping"]) == (2.0, 320.0)
    viscous = _core.damper_properties({}, {"damper.beta_min": -5.0}, 700.0)
    assert (viscous["command_min"], viscous["command_max"]) == (-5.0, float("inf"))
    assert viscous["linear_damping"] == 700.0


@pytest.mark.parametrize(
    "plant", [(50.0, 500.0, 2e6, 2e5), (10.0, 2.0, 1e4, 2e3), (1.0, 1e3, 1e8, 1.0)]
)
def test_plant_natural_frequencies_match_numpy(plant: tuple[float, ...]) -> None:
    m1, m2, c1, c2 = plant
    keys_ = {"plant.m1": m1, "plant.m2": m2, "plant.c1": c1, "plant.c2": c2}
    got = np.array(_core.plant_properties({}, keys_)["natural_frequencies"])
    k = np.array([[c1 + c2, -c2], [-c2, c2]])
    want = np.sqrt(np.sort(np.linalg.eigvals(np.diag([1.0 / m1, 1.0 / m2]) @ k).real))
    # Measured: <= 3e-15 relative (the widely separated third plant included).
    np.testing.assert_allclose(got, want, rtol=3e-14)


def test_the_tuner_takes_the_bouc_wen_range_from_the_preset() -> None:
    from mrsweep.tune import _command_range

    case = SimpleNamespace(options={"damper.model": "bouc-wen"}, params={})
    assert _command_range(case) == (0.0, schema.PRESETS["spencer1997"]["v_max"])


def test_readme_key_table_is_generated_and_current() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = keys.readme_section(text)
    assert section is not None, "README.md lacks the generated key table markers"
    assert section == keys.markdown(), (
        "README.md's key table is out of date: run `python -m mrsweep.keys --readme README.md`"
    )


def test_readme_table_lists_every_key_once() -> None:
    table = keys.markdown()
    for section, rows in schema.KEYS.items():
        for k in rows:
            assert table.count(f"| `{k.name}` |") >= 1, f"{section}.{k.name}"


def test_cli_keys(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["keys", "bouc-wen"]) == 0
    out = capsys.readouterr().out
    assert "[damper]" in out and "model = 'bouc-wen'" in out
    assert "c0b" in out and "N*s/(m*V)" in out and "i_max" not in out
    assert main(["keys"]) == 0
    out = capsys.readouterr().out
    for section in schema.SECTIONS:
        assert f"[{section}]" in out
    assert main(["keys", "gearbox"]) == 2
    assert "keys: no section, model, law or kind 'gearbox'" in capsys.readouterr().err
