//! The config schema, as data: every key of every section, with its type,
//! rule, default, unit, the model/law/kind it belongs to and a one-line
//! description. `Params` reads only through this table (so a key, its rule
//! and its default are written once), the core refuses a key the table does
//! not know, and `_core.schema()` hands the table to Python, which parses,
//! merges, sweeps and hashes configs, labels Parquet units, and generates the
//! README's key table from it.
//!
//! Adding a damper model, a law or a disturbance kind: add its name to the
//! section's selector choices (`MODELS`, `LAWS`, `KINDS`), add its keys here
//! with `.only(&[...])`, and read them in the component's `from_params`.

use crate::damper::BOUC_WEN_PRESETS;
use crate::disturbance::{DEFAULT_N_COMPONENTS, KINDS, MAX_N_COMPONENTS};
use crate::force::{FORCE_COLUMNS, FORCE_KINDS};
use crate::metrics::METRIC_NAMES;
use crate::weighting::{ISO10816_BANDS, ISO10816_SUPPORTS};

/// What a key holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Type {
    /// A float; may be swept (an axis).
    Number,
    /// An integer (passed to the core as a float); never swept.
    Integer,
    /// One of a fixed set of strings.
    Choice(&'static [&'static str]),
    /// Free text (a name).
    Text,
    /// A file path, relative to the config file.
    Path,
    /// A list of integers.
    Integers,
    /// An array of tables; its fields are the keys named `<this>.<field>`.
    Tables,
    /// A non-empty list of distinct names from a fixed set (handed to the
    /// core as one option, the names joined by commas).
    Names(&'static [&'static str]),
}

impl Type {
    pub fn name(&self) -> &'static str {
        match self {
            Type::Number => "number",
            Type::Integer => "integer",
            Type::Choice(_) => "choice",
            Type::Text => "text",
            Type::Path => "path",
            Type::Integers => "integers",
            Type::Tables => "tables",
            Type::Names(_) => "names",
        }
    }
}

/// An interval rule lo (<|<=) x (<|<=) hi on a number or integer; NaN is
/// always refused, ±inf only where `inf_ok`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rule {
    pub lo: f64,
    pub hi: f64,
    pub lo_open: bool,
    pub hi_open: bool,
    /// ±inf is a value (the viscous damper's unbounded command range).
    pub inf_ok: bool,
    /// The string "random" is a value (a uniform phase in [0, 2π)).
    pub random_ok: bool,
}

pub const ANY: Rule = Rule {
    lo: f64::NEG_INFINITY,
    hi: f64::INFINITY,
    lo_open: false,
    hi_open: false,
    inf_ok: false,
    random_ok: false,
};
pub const FINITE: Rule = ANY;
pub const POSITIVE: Rule = Rule {
    lo: 0.0,
    lo_open: true,
    ..ANY
};
pub const NON_NEGATIVE: Rule = Rule { lo: 0.0, ..ANY };
pub const UNIT_INTERVAL: Rule = Rule {
    lo: 0.0,
    hi: 1.0,
    ..ANY
};
/// A finite number or ±inf.
pub const EXTENDED: Rule = Rule {
    inf_ok: true,
    ..ANY
};
/// A phase: a finite number (rad) or "random".
pub const PHASE: Rule = Rule {
    random_ok: true,
    ..ANY
};

pub const fn between(lo: f64, hi: f64) -> Rule {
    Rule { lo, hi, ..ANY }
}

impl Rule {
    /// Whether a (non-NaN) value obeys the rule.
    pub fn holds(&self, v: f64) -> bool {
        if v.is_nan() || (v.is_infinite() && !self.inf_ok) {
            return false;
        }
        let lo = if self.lo_open {
            v > self.lo
        } else {
            v >= self.lo
        };
        let hi = if self.hi_open {
            v < self.hi
        } else {
            v <= self.hi
        };
        v.is_infinite() || (lo && hi)
    }

    /// "> 0", ">= 0", "in [0, 1]", "finite" (what follows "must be ").
    pub fn text(&self) -> String {
        // The seed's bound, 2^64 − 1, prints as what it is.
        let show = |v: f64| {
            if v == u64::MAX as f64 {
                "2^64 - 1".to_string()
            } else {
                format!("{v}")
            }
        };
        let (lo, hi) = (self.lo.is_finite(), self.hi.is_finite());
        match (lo, hi) {
            (true, true) => format!(
                "in {}{}, {}{}",
                if self.lo_open { "(" } else { "[" },
                show(self.lo),
                show(self.hi),
                if self.hi_open { ")" } else { "]" }
            ),
            (true, false) => format!(
                "{} {}",
                if self.lo_open { ">" } else { ">=" },
                show(self.lo)
            ),
            (false, true) => format!(
                "{} {}",
                if self.hi_open { "<" } else { "<=" },
                show(self.hi)
            ),
            (false, false) => "finite".to_string(),
        }
    }
}

/// A key's value when the config does not give it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Default {
    /// The config must give it.
    Required,
    Number(f64),
    Text(&'static str),
    /// Left unset; the note says what happens then (the core derives a
    /// value, the key is ignored, a preset supplies it, ...).
    Unset(&'static str),
}

/// What role a key plays beyond its own value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Role {
    Plain,
    /// The low / high end of the damper's command range.
    CommandMin,
    CommandMax,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Key {
    /// Name within its section; a sub-table's keys are dotted
    /// (`initial_state.z1`, `harmonics.amplitude`).
    pub name: &'static str,
    pub ty: Type,
    pub rule: Rule,
    pub default: Default,
    /// SI unit; `command` and `measure` stand for the damper's command unit
    /// and the PID's measured signal's unit. "" for dimensionless words.
    pub unit: &'static str,
    /// Values of the section's selector (`damper.model`, `controller.law`,
    /// `disturbance.kind`) the key belongs to; empty: all.
    pub only: &'static [&'static str],
    /// Read by the Rust core (false: only the Python driver reads it).
    pub core: bool,
    pub role: Role,
    pub doc: &'static str,
}

const BASE: Key = Key {
    name: "",
    ty: Type::Number,
    rule: FINITE,
    default: Default::Required,
    unit: "",
    only: &[],
    core: true,
    role: Role::Plain,
    doc: "",
};

/// A number key.
const fn num(
    name: &'static str,
    rule: Rule,
    default: Default,
    unit: &'static str,
    doc: &'static str,
) -> Key {
    Key {
        name,
        rule,
        default,
        unit,
        doc,
        ..BASE
    }
}

/// A choice key.
const fn choice(
    name: &'static str,
    choices: &'static [&'static str],
    default: Default,
    doc: &'static str,
) -> Key {
    Key {
        name,
        ty: Type::Choice(choices),
        default,
        doc,
        ..BASE
    }
}

const fn req() -> Default {
    Default::Required
}
const fn dflt(v: f64) -> Default {
    Default::Number(v)
}
const fn unset(note: &'static str) -> Default {
    Default::Unset(note)
}

impl Key {
    /// The key belongs only to these values of the section's selector.
    pub const fn only(self, only: &'static [&'static str]) -> Key {
        Key { only, ..self }
    }
    pub const fn driver(self) -> Key {
        Key {
            core: false,
            ..self
        }
    }
    pub const fn typed(self, ty: Type) -> Key {
        Key { ty, ..self }
    }
    pub const fn role(self, role: Role) -> Key {
        Key { role, ..self }
    }
    pub fn applies_to(&self, selected: &str) -> bool {
        self.only.is_empty() || self.only.contains(&selected)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Section {
    pub name: &'static str,
    /// The key that picks a model/law/kind, if the section has one.
    pub selector: Option<&'static str>,
    /// Whether a `[[case]]` may set it (`[run]` is global).
    pub in_case: bool,
    /// A section a config may leave out: its defaults apply, and a config
    /// without it resolves (and hashes) as before the section existed.
    pub optional: bool,
    pub doc: &'static str,
    pub keys: &'static [Key],
}

impl Section {
    pub fn key(&self, name: &str) -> Option<&'static Key> {
        self.keys.iter().find(|k| k.name == name)
    }
}

/// Values of `damper.model`.
pub const MODELS: &[&str] = &["viscous", "bingham", "bouc-wen", "mr-spring"];
/// Values of `controller.law`.
pub const LAWS: &[&str] = &[
    "passive",
    "pid",
    "skyhook",
    "groundhook",
    "hybrid",
    "max-energy",
    "add",
    "pdd",
    "sh-add",
    "clipped-optimal",
    "lyapunov",
    "modulated-friction",
];
const WITH_VARIANT: &[&str] = &["skyhook", "groundhook", "hybrid", "clipped-optimal"];
const ON_STATE: &[&str] = &["clipped-optimal", "lyapunov"];
const OPTIMAL: &[&str] = &["clipped-optimal"];

/// Parameters the Python loader derives (`python/mrsweep/optimal.py`: the
/// gains of the model-based laws, rust/model_laws.rs) and the core reads as
/// `<name>.<i>`, i < count: not config keys (a config naming one is refused
/// as unknown), so not in the tables above.
pub const DERIVED: &[(&str, usize)] = &[
    ("controller.gain_k", 4),
    ("controller.kf_phi", 16),
    ("controller.kf_gamma", 12),
    ("controller.lyap_pb", 4),
];

/// Whether `dotted` is a derived parameter's element.
pub fn is_derived(dotted: &str) -> bool {
    dotted.rsplit_once('.').is_some_and(|(name, i)| {
        DERIVED
            .iter()
            .any(|(n, count)| *n == name && i.parse::<usize>().is_ok_and(|i| i < *count))
    })
}
const MR: &[&str] = &["bingham", "bouc-wen", "mr-spring"];
/// The models an MR spring may be added beside (`damper.spring = "mr"`).
const NOT_SPRING: &[&str] = &["viscous", "bingham", "bouc-wen"];
const BW: &[&str] = &["bouc-wen"];
const PRESET: Default = unset("from damper.preset");
const PRESET_NAMES: &[&str] = &[BOUC_WEN_PRESETS[0].0];

// One row per key: a table, kept as written.
#[rustfmt::skip]
const RUN: &[Key] = &[
    num("name", FINITE, unset("the config file's stem"), "", "name of the sweep (output folder, manifest)")
        .typed(Type::Text)
        .driver(),
    num("seed", between(0.0, 18446744073709551615.0), dflt(0.0), "", "run seed every scenario's seed derives from")
        .typed(Type::Integer)
        .driver(),
    num("t_end", POSITIVE, req(), "s", "simulated time of each scenario"),
    num("dt", POSITIVE, req(), "s", "integration step (RK4, fixed)"),
    num("replications", between(1.0, 1e9), dflt(1.0), "", "replicates per grid point (random draws, disturbance seeds)")
        .typed(Type::Integer)
        .driver(),
    num("t_start_metrics", NON_NEGATIVE, dflt(0.0), "s", "metrics integrate from this time on (skip the transient)"),
    num("initial_state.z1", FINITE, dflt(0.0), "m", "initial displacement of m1 from equilibrium"),
    num("initial_state.v1", FINITE, dflt(0.0), "m/s", "initial velocity of m1"),
    num("initial_state.z2", FINITE, dflt(0.0), "m", "initial displacement of m2 from equilibrium"),
    num("initial_state.v2", FINITE, dflt(0.0), "m/s", "initial velocity of m2"),
    num("output", FINITE, unset("results/<name>"), "", "output directory")
        .typed(Type::Path)
        .driver(),
    num("chunk_size", between(1.0, f64::INFINITY), unset("chosen by the runner"), "", "scenarios per work unit")
        .typed(Type::Integer)
        .driver(),
    num("record.scenarios", between(0.0, f64::INFINITY), unset("none"), "", "ids of the scenarios whose traces are written")
        .typed(Type::Integers)
        .driver(),
    num("record.every", between(1.0, f64::INFINITY), dflt(1.0), "", "trace decimation: every k-th step")
        .typed(Type::Integer)
        .driver(),
];

// One row per key: a table, kept as written.
#[rustfmt::skip]
const PLANT: &[Key] = &[
    num("m1", POSITIVE, req(), "kg", "intermediate mass (frame, inertia block)"),
    num("m2", POSITIVE, req(), "kg", "protected object's mass"),
    num("c1", POSITIVE, req(), "N/m", "stiffness of element 1 (foundation to m1)"),
    num("c2", POSITIVE, req(), "N/m", "stiffness of element 2 (m1 to m2, beside the damper)"),
    num("beta1", NON_NEGATIVE, dflt(0.0), "N*s/m", "viscous damping of element 1"),
    num("gravity", NON_NEGATIVE, dflt(9.81), "m/s^2", "gravity: static preloads that contact loss acts against"),
    choice("contact", &["unilateral", "bilateral"], Default::Text("unilateral"), "unilateral: an element lifts off past its static preload"),
    choice("equations", &["newton", "as-printed"], Default::Text("newton"), "as-printed: the study's m1 equation (not conservative)"),
];

// One row per key: a table, kept as written.
#[rustfmt::skip]
const DAMPER: &[Key] = &[
    choice("model", MODELS, Default::Text("viscous"), "damper model (its command unit: N*s/m, A, V; mr-spring: the MR spring beside beta2 only)"),
    num("tau", NON_NEGATIVE, dflt(0.0), "s", "first-order lag of the damper behind its command"),
    num("beta_min", EXTENDED, dflt(0.0), "N*s/m", "lowest damping coefficient (command range; may be -inf)")
        .only(&["viscous"])
        .role(Role::CommandMin),
    num("beta_max", EXTENDED, dflt(f64::INFINITY), "N*s/m", "highest damping coefficient (command range; may be inf)")
        .only(&["viscous"])
        .role(Role::CommandMax),
    num("beta2", NON_NEGATIVE, dflt(0.0), "N*s/m", "parallel passive viscous coefficient").only(MR),
    num("c0", NON_NEGATIVE, dflt(0.0), "N*s/m", "post-yield viscous coefficient").only(&["bingham"]),
    num("fy0", NON_NEGATIVE, dflt(0.0), "N", "yield force at zero current").only(&["bingham"]),
    num("fy_gain", NON_NEGATIVE, dflt(0.0), "N/A", "yield force per ampere").only(&["bingham"]),
    num("i_max", POSITIVE, dflt(2.0), "A", "highest coil current (command range [0, i_max])")
        .only(&["bingham"])
        .role(Role::CommandMax),
    num("v_eps", POSITIVE, dflt(1e-3), "m/s", "stroke rate that smooths the yield (tanh)").only(&["bingham"]),
    choice("preset", PRESET_NAMES, Default::Text("spencer1997"), "parameter set supplying every key not given").only(BW),
    num("c0a", NON_NEGATIVE, PRESET, "N*s/m", "c0 at zero voltage (c0a + c1a > 0)").only(BW),
    num("c0b", NON_NEGATIVE, PRESET, "N*s/(m*V)", "c0 per volt").only(BW),
    num("k0", NON_NEGATIVE, PRESET, "N/m", "stiffness at large velocities").only(BW),
    num("c1a", NON_NEGATIVE, PRESET, "N*s/m", "c1 at zero voltage (low-velocity roll-off)").only(BW),
    num("c1b", NON_NEGATIVE, PRESET, "N*s/(m*V)", "c1 per volt").only(BW),
    num("k1", NON_NEGATIVE, PRESET, "N/m", "accumulator stiffness").only(BW),
    num("x0", FINITE, PRESET, "m", "accumulator offset (its preload is static: not applied)").only(BW),
    num("alpha_a", NON_NEGATIVE, PRESET, "N/m", "evolutionary coefficient at zero voltage").only(BW),
    num("alpha_b", NON_NEGATIVE, PRESET, "N/(m*V)", "evolutionary coefficient per volt").only(BW),
    num("gamma", NON_NEGATIVE, PRESET, "1/m^2", "hysteresis shape gamma (for n = 2)").only(BW),
    num("beta", FINITE, PRESET, "1/m^2", "hysteresis shape beta (beta + gamma > 0; for n = 2)").only(BW),
    num("a", POSITIVE, PRESET, "1", "hysteresis scale A").only(BW),
    num("n", between(1.0, 64.0), PRESET, "1", "hysteresis exponent").only(BW),
    num("eta", POSITIVE, PRESET, "1/s", "rate of the voltage's first-order filter").only(BW),
    num("v_max", POSITIVE, PRESET, "V", "highest voltage (command range [0, v_max])")
        .only(BW)
        .role(Role::CommandMax),
    // Unset rather than 1.0 so a resolved config (and its hash) stays as it was.
    num("v_ref", POSITIVE, unset("1 m/s"), "m/s", "stroke-rate scale of the sub-step rule's linearisation (not a limit: any rate runs)")
        .only(BW),
    // The MR spring (README "The MR spring"); unset defaults keep a resolved
    // config without one (and its hash) as it was.
    choice("spring", &["fixed", "mr"], Default::Unset("fixed"), "element 2's spring: fixed (plant.c2) or an MR spring beside the damper")
        .only(NOT_SPRING),
    num("k_min", POSITIVE, unset("plant.c2"), "N/m", "MR spring: stiffness at stiffness command 0 (<= k_max)"),
    num("k_max", POSITIVE, unset("plant.c2"), "N/m", "MR spring: stiffness at stiffness command 1"),
    num("tau_k", NON_NEGATIVE, unset("0 s"), "s", "MR spring: first-order lag of the stiffness behind its command"),
];

// One row per key: a table, kept as written.
#[rustfmt::skip]
const CONTROLLER: &[Key] = &[
    choice("law", LAWS, Default::Text("passive"), "control law"),
    num("rate_hz", POSITIVE, unset("every integration step"), "Hz", "sample rate (1/rate_hz >= run.dt)"),
    num("delay", NON_NEGATIVE, dflt(0.0), "s", "measurement delay (at most 1e6 steps)"),
    num("sensor_noise_rms", NON_NEGATIVE, dflt(0.0), "measure", "RMS of white noise on each measured signal"),
    num("command", FINITE, unset("the damper's lowest command (0 if -inf)"), "command", "held command (within the command range)")
        .only(&["passive"]),
    num("kp", FINITE, dflt(0.0), "command/measure", "proportional gain").only(&["pid"]),
    num("ki", FINITE, dflt(0.0), "command/(measure*s)", "integral gain").only(&["pid"]),
    num("kd", FINITE, dflt(0.0), "command*s/measure", "derivative gain").only(&["pid"]),
    num("n", POSITIVE, dflt(100.0), "rad/s", "derivative filter bandwidth (n*h < 2)").only(&["pid"]),
    num("bias", FINITE, dflt(0.0), "command", "output offset").only(&["pid"]),
    choice("anti_windup", &["clamping", "back-calculation", "none"], Default::Text("clamping"), "integrator anti-windup")
        .only(&["pid"]),
    num("kb", NON_NEGATIVE, dflt(1.0), "measure/command", "back-calculation gain: dI/dt = e + kb*(u_sat - u) (h*kb*|ki| < 2)")
        .only(&["pid"]),
    choice("measure", &["z2", "z2-z0", "v2", "a2"], Default::Text("z2"), "signal the PID drives to zero").only(&["pid"]),
    choice("variant", &["continuous", "on-off", "lqr", "lqg"], Default::Text("continuous"), "skyhook family: continuous or on-off; clipped-optimal: lqr (full state, its default) or lqg (Kalman estimate from a2 and stroke)")
        .only(WITH_VARIANT),
    num("c_sky", NON_NEGATIVE, unset("the viscous beta_max when finite, else required where used"), "N*s/m", "sky-hook gain (on v2)")
        .only(&["skyhook", "hybrid"]),
    num("c_ground", NON_NEGATIVE, unset("the viscous beta_max when finite, else required where used"), "N*s/m", "ground-hook gain (on v1)")
        .only(&["groundhook", "hybrid"]),
    num("alpha", UNIT_INTERVAL, dflt(0.5), "1", "hybrid blend: 1 sky-hook, 0 ground-hook").only(&["hybrid"]),
    num("k_pdd", NON_NEGATIVE, unset("plant.c2"), "N/m", "power-driven damper: beta2 = clip(-k_pdd*s/s_dot); viscous only")
        .only(&["pdd"]),
    num("f_cross", POSITIVE, unset("sqrt(2)*sqrt(c2/m2)/(2*pi)"), "Hz", "SH-ADD crossover: skyhook's test below, ADD's above")
        .only(&["sh-add"]),
    num("g_n", NON_NEGATIVE, unset("plant.c2"), "N/m", "modulated friction: force g_n*|s held at the last zero of s_dot|")
        .only(&["modulated-friction"]),
    choice("force_tracking", &["false", "true"], unset("false"), "true: the desired force through the damper's inverse model (MR dampers)")
        .only(&["clipped-optimal", "modulated-friction"]),
    num("q_z1", NON_NEGATIVE, unset("0 (clipped-optimal), 1 (lyapunov)"), "1/m^2", "state weight on z1 (LQR cost; Lyapunov Q)")
        .only(ON_STATE).driver(),
    num("q_v1", NON_NEGATIVE, unset("0 (clipped-optimal), 1 (lyapunov)"), "s^2/m^2", "state weight on v1").only(ON_STATE).driver(),
    num("q_z2", NON_NEGATIVE, unset("0 (clipped-optimal), 1 (lyapunov)"), "1/m^2", "state weight on z2").only(ON_STATE).driver(),
    num("q_v2", NON_NEGATIVE, unset("0 (clipped-optimal), 1 (lyapunov)"), "s^2/m^2", "state weight on v2").only(ON_STATE).driver(),
    num("w_z2", NON_NEGATIVE, dflt(1.0), "1/m^2", "LQR output weight on z2").only(OPTIMAL).driver(),
    num("w_a2", NON_NEGATIVE, dflt(0.0), "s^4/m^2", "LQR output weight on a2").only(OPTIMAL).driver(),
    num("w_stroke", NON_NEGATIVE, dflt(0.0), "1/m^2", "LQR output weight on the stroke z2 - z1").only(OPTIMAL).driver(),
    num("w_force", POSITIVE, dflt(1e-9), "1/N^2", "LQR weight on the damper force").only(OPTIMAL).driver(),
    num("kf_w", POSITIVE, dflt(10.0), "m^2/s^3", "Kalman model: white acceleration noise on m1 (the base motion), intensity")
        .only(OPTIMAL).driver(),
    num("kf_a2_rms", POSITIVE, unset("sensor_noise_rms if > 0, else 0.01"), "m/s^2", "Kalman model: a2 sensor noise per sample")
        .only(OPTIMAL).driver(),
    num("kf_stroke_rms", POSITIVE, unset("sensor_noise_rms if > 0, else 1e-5"), "m", "Kalman model: stroke sensor noise per sample")
        .only(OPTIMAL).driver(),
    // The MR spring's own law, sampled with the damper's (any controller.law).
    choice("stiffness_law", &["passive", "switched", "frequency-tuned"], Default::Unset("passive"), "MR spring's law: held, switched (k_max while s2*s2_dot > 0), or tuned below f_exc/sqrt(2)"),
    num("stiffness_command", UNIT_INTERVAL, unset("0"), "1", "MR spring's held stiffness command u (stiffness_law = passive)"),
    num("excitation_hz", POSITIVE, unset("the disturbance's (instantaneous) frequency"), "Hz", "excitation frequency the frequency-tuned law reads"),
];

const TONE: &[&str] = &["harmonic", "chirp"];
const WITH_START: &[&str] = &["shock", "bump"];
// One row per key: a table, kept as written.
#[rustfmt::skip]
const DISTURBANCE: &[Key] = &[
    choice("kind", &KINDS, req(), "base motion z0(t) of the foundation"),
    num("amplitude", NON_NEGATIVE, req(), "m", "amplitude of z0")
        .only(&["harmonic", "uniform-random", "shock", "chirp"]),
    num("freq_hz", POSITIVE, req(), "Hz", "frequency").only(&["harmonic"]),
    num("phase", PHASE, dflt(0.0), "rad", "phase, or \"random\": uniform in [0, 2*pi)").only(TONE),
    num("harmonics", FINITE, req(), "", "array of tables {amplitude, freq_hz, phase}")
        .typed(Type::Tables)
        .only(&["multi-harmonic"]),
    num("harmonics.amplitude", NON_NEGATIVE, req(), "m", "this harmonic's amplitude").only(&["multi-harmonic"]),
    num("harmonics.freq_hz", POSITIVE, req(), "Hz", "this harmonic's frequency").only(&["multi-harmonic"]),
    num("harmonics.phase", PHASE, dflt(0.0), "rad", "this harmonic's phase, or \"random\"").only(&["multi-harmonic"]),
    num("rms", NON_NEGATIVE, req(), "m", "RMS of z0").only(&["band-limited-noise"]),
    num("f_lo", NON_NEGATIVE, req(), "Hz", "lower band edge").only(&["band-limited-noise"]),
    num("f_hi", POSITIVE, req(), "Hz", "upper band edge (> f_lo)").only(&["band-limited-noise"]),
    num("n_components", between(1.0, MAX_N_COMPONENTS as f64), dflt(DEFAULT_N_COMPONENTS as f64), "1", "sinusoids summed")
        .typed(Type::Integer)
        .only(&["band-limited-noise"]),
    num("sample_hz", POSITIVE, req(), "Hz", "rate of the random knots (Catmull-Rom spline)").only(&["uniform-random"]),
    num("duration", POSITIVE, req(), "s", "half-sine pulse length").only(&["shock"]),
    num("start", NON_NEGATIVE, dflt(0.0), "s", "when the pulse / bump begins").only(WITH_START),
    num("height", FINITE, req(), "m", "bump height (negative: a dip)").only(&["bump"]),
    num("length", POSITIVE, req(), "m", "bump length along the road").only(&["bump"]),
    num("speed", POSITIVE, req(), "m/s", "travel speed over the bump").only(&["bump"]),
    num("f_start", NON_NEGATIVE, req(), "Hz", "frequency at t = 0").only(&["chirp"]),
    num("f_end", NON_NEGATIVE, req(), "Hz", "frequency at run.t_end").only(&["chirp"]),
    num("path", FINITE, req(), "", "CSV/Parquet file with columns t, z0 and optional v0")
        .typed(Type::Path)
        .only(&["recorded"]),
];

// One row per key: a table, kept as written.
#[rustfmt::skip]
const FORCE: &[Key] = &[
    choice("kind", &FORCE_KINDS, Default::Text("none"), "force F(t) on m2, up positive (beside any [disturbance])"),
    num("me", NON_NEGATIVE, req(), "kg*m", "unbalance: mass times eccentricity").only(&["unbalance"]),
    num("f_start", NON_NEGATIVE, req(), "Hz", "rotor speed at t = 0").only(&["unbalance"]),
    num("f_end", NON_NEGATIVE, req(), "Hz", "rotor speed reached at t = ramp, then held").only(&["unbalance"]),
    num("ramp", NON_NEGATIVE, dflt(0.0), "s", "run-up time (linear in speed; 0: f_end from the start)").only(&["unbalance"]),
    num("amplitude", NON_NEGATIVE, req(), "N", "force amplitude").only(&["harmonic"]),
    num("freq_hz", POSITIVE, req(), "Hz", "frequency").only(&["harmonic"]),
    num("phase", PHASE, dflt(0.0), "rad", "phase, or \"random\": uniform in [0, 2*pi)").only(&["unbalance", "harmonic"]),
    num("path", FINITE, req(), "", "CSV/Parquet file with columns t, f (N)")
        .typed(Type::Path)
        .only(&["recorded"]),
];

// One row per key: a table, kept as written.
#[rustfmt::skip]
const METRICS: &[Key] = &[
    choice("iso10816_band", &ISO10816_BANDS, Default::Text("10-1000"), "band (Hz) of v2_rms_iso10816: 10-1000, or 2-1000 for slow machines"),
    num("iso10816_group", between(1.0, 2.0), dflt(2.0), "", "ISO 10816-3 machine group: 1 large (> 300 kW), 2 medium (15-300 kW)")
        .typed(Type::Integer),
    choice("iso10816_support", &ISO10816_SUPPORTS, Default::Text("flexible"), "ISO 10816-3 support class: rigid or flexible (a resilient mount is flexible)"),
    choice("standards", &["on", "off"], Default::Text("on"), "off: skip the ISO 2631-1 / ISO 10816 filters (their metrics NaN) for speed"),
    num("columns", FINITE, unset("every metric"), "", "metric columns to compute and write (a list of metric names; the kernel skips the rest); one list for the whole run")
        .typed(Type::Names(&METRIC_NAMES)),
];

pub static SECTIONS: &[Section] = &[
    Section {
        name: "run",
        selector: None,
        in_case: false,
        optional: false,
        doc: "the run: time grid, seeds, output (global, not in a case)",
        keys: RUN,
    },
    Section {
        name: "plant",
        selector: None,
        in_case: true,
        optional: false,
        doc: "the two-mass mount",
        keys: PLANT,
    },
    Section {
        name: "damper",
        selector: Some("model"),
        in_case: true,
        optional: false,
        doc: "the MR damper in element 2",
        keys: DAMPER,
    },
    Section {
        name: "controller",
        selector: Some("law"),
        in_case: true,
        optional: false,
        doc: "the control law commanding the damper",
        keys: CONTROLLER,
    },
    Section {
        name: "disturbance",
        selector: Some("kind"),
        in_case: true,
        optional: false,
        doc: "the base motion",
        keys: DISTURBANCE,
    },
    Section {
        name: "force",
        selector: Some("kind"),
        in_case: true,
        optional: true,
        doc: "a force on the machine (m2) itself",
        keys: FORCE,
    },
    Section {
        name: "metrics",
        selector: None,
        in_case: true,
        optional: true,
        doc: "which metrics are computed, and settings of the standards' metrics (ISO 10816-3)",
        keys: METRICS,
    },
];

/// Units of the signals `controller.measure` picks (the `measure` of a
/// gain's unit); the semi-active laws measure the velocities v1, v2.
pub const MEASURE_UNITS: &[(&str, &str)] = &[
    ("z2", "m"),
    ("z2-z0", "m"),
    ("v2", "m/s"),
    ("a2", "m/s^2"),
    ("semi-active", "m/s"),
];

/// Sampled columns of a recorded disturbance (the driver reads
/// `disturbance.path` and passes them).
pub const RECORDED_COLUMNS: &[&str] = &["t", "z0", "v0"];

/// Every `<section>.<key>` of [`SECTIONS`], indexed once: a scenario's set-up
/// looks up ~100 keys, and the scans by name were a third of its time.
fn index() -> &'static rustc_hash::FxHashMap<String, &'static Key> {
    static INDEX: std::sync::OnceLock<rustc_hash::FxHashMap<String, &'static Key>> =
        std::sync::OnceLock::new();
    INDEX.get_or_init(|| {
        let mut map = rustc_hash::FxHashMap::default();
        for sec in SECTIONS {
            for k in sec.keys {
                // The first of a repeated name, as the scan found it.
                map.entry(format!("{}.{}", sec.name, k.name)).or_insert(k);
            }
        }
        map
    })
}

/// The key at a dotted path (`plant.m1`, `disturbance.harmonics.3.phase`).
pub fn lookup(dotted: &str) -> Option<&'static Key> {
    if let Some(k) = index().get(dotted) {
        return Some(k);
    }
    // Not a key of a section (the index holds them all): a field of an
    // array of tables, <section>.<table>.<index>.<field>.
    let (section, rest) = dotted.split_once('.')?;
    let sec = SECTIONS.iter().find(|s| s.name == section)?;
    let (table, tail) = rest.split_once('.')?;
    let (index, field) = tail.split_once('.')?;
    let parent = sec.key(table)?;
    if parent.ty != Type::Tables || index.parse::<usize>().is_err() {
        return None;
    }
    sec.keys
        .iter()
        .find(|k| k.name.strip_prefix(table).and_then(|f| f.strip_prefix('.')) == Some(field))
}

/// Whether the core accepts `dotted` as a parameter name.
pub fn is_known(dotted: &str) -> bool {
    lookup(dotted).is_some()
        || is_derived(dotted)
        || dotted
            .strip_prefix("disturbance.")
            .is_some_and(|c| RECORDED_COLUMNS.contains(&c))
        || dotted
            .strip_prefix("force.")
            .is_some_and(|c| FORCE_COLUMNS.contains(&c))
}

/// Every dotted key of the schema, in table order.
pub fn dotted_keys() -> impl Iterator<Item = String> {
    SECTIONS
        .iter()
        .flat_map(|s| s.keys.iter().map(move |k| format!("{}.{}", s.name, k.name)))
}

/// The nearest known key to an unknown one, if one is near enough to be a
/// likely typo (edit distance at most a third of its length, at least 2).
pub fn suggest(unknown: &str) -> Option<String> {
    // Compare index-free: disturbance.harmonics.3.phse -> harmonics.phse.
    let normalised = normalise(unknown);
    let limit = (normalised.len() / 3).max(2);
    let (dist, best) = dotted_keys()
        .map(|k| (edit_distance(&normalised, &k), k))
        .min_by_key(|(d, _)| *d)?;
    if dist > limit {
        return None;
    }
    // Put the index back for a field of an array of tables.
    match (unknown.split('.').nth(2), best.split('.').count()) {
        (Some(i), 3) if i.parse::<usize>().is_ok() => {
            let parts: Vec<&str> = best.split('.').collect();
            Some(format!("{}.{}.{}.{}", parts[0], parts[1], i, parts[2]))
        }
        _ => Some(best),
    }
}

fn normalise(key: &str) -> String {
    key.split('.')
        .filter(|p| p.parse::<usize>().is_err())
        .collect::<Vec<_>>()
        .join(".")
}

/// Levenshtein distance over chars.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != *cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The index answers as the scan by name did: every `<section>.<key>`
    /// gives the key the section's first match holds (the same `Key`, by
    /// address), a table's field under an index still resolves through the
    /// scan, and unknown paths give None.
    #[test]
    fn lookup_through_the_index_is_the_scan_by_name() {
        let mut n = 0;
        for sec in SECTIONS {
            for k in sec.keys {
                let dotted = format!("{}.{}", sec.name, k.name);
                let want = SECTIONS
                    .iter()
                    .find(|s| s.name == sec.name)
                    .unwrap()
                    .key(&k.name);
                let got = lookup(&dotted);
                assert!(
                    std::ptr::eq(got.unwrap(), want.unwrap()),
                    "{dotted}: {got:?} vs {want:?}"
                );
                n += 1;
            }
        }
        assert!(n > 100, "{n} keys");
        let field = lookup("disturbance.harmonics.3.phase").expect("a table's field");
        assert_eq!(field.name, "harmonics.phase");
        for unknown in [
            "plant",
            "plant.",
            "plant.m9",
            "nosuch.m1",
            "disturbance.harmonics.x.phase",
            "",
        ] {
            assert!(lookup(unknown).is_none(), "{unknown}");
        }
    }

    #[test]
    fn every_key_is_found_by_its_dotted_path() {
        for k in dotted_keys() {
            assert!(lookup(&k).is_some(), "{k}");
        }
        assert!(lookup("disturbance.harmonics.12.phase").is_some());
        assert!(lookup("disturbance.harmonics.x.phase").is_none());
        assert!(lookup("controller.kpp").is_none());
        assert!(is_known("disturbance.z0"));
    }

    #[test]
    fn a_typo_gets_the_nearest_key() {
        assert_eq!(suggest("controller.kpp").as_deref(), Some("controller.kp"));
        assert_eq!(suggest("plant.mass1").as_deref(), Some("plant.m1"));
        assert_eq!(
            suggest("disturbance.harmonics.2.phse").as_deref(),
            Some("disturbance.harmonics.2.phase")
        );
        assert_eq!(suggest("completely.different.thing"), None);
    }

    #[test]
    fn a_scenario_refuses_an_unknown_key_and_names_the_nearest() {
        use crate::error::Error;
        use crate::params::Params;
        use crate::scenario::Scenario;
        let p = Params::reference_plant();
        assert!(Scenario::from_params(&p, 0).is_ok());
        let e = Scenario::from_params(&p.clone().with("controller.kpp", 1.0), 0).unwrap_err();
        assert_eq!(
            e,
            Error::Unknown {
                key: "controller.kpp".into(),
                suggestion: Some("controller.kp".into())
            }
        );
        assert_eq!(
            e.to_string(),
            "controller.kpp: unknown key (did you mean controller.kp?)"
        );
        // A harmonic's index is kept, an option is checked like a number.
        let e = Scenario::from_params(&p.with_opt("disturbance.harmonics.4.phse", "random"), 0)
            .unwrap_err();
        assert_eq!(
            e.rule(),
            "unknown key (did you mean disturbance.harmonics.4.phase?)"
        );
    }

    #[test]
    fn selector_choices_and_scopes_agree() {
        for s in SECTIONS {
            let Some(sel) = s.selector else { continue };
            let Type::Choice(values) = s.key(sel).unwrap().ty else {
                panic!("{}.{sel} is not a choice", s.name)
            };
            for k in s.keys {
                for v in k.only {
                    assert!(
                        values.contains(v),
                        "{}.{}: {v} is not a {sel}",
                        s.name,
                        k.name
                    );
                }
            }
        }
    }

    #[test]
    fn defaults_obey_their_rules() {
        for s in SECTIONS {
            for k in s.keys {
                if let Default::Number(v) = k.default {
                    assert!(k.rule.holds(v), "{}.{} default {v}", s.name, k.name);
                }
                if let (Default::Text(t), Type::Choice(c)) = (k.default, k.ty) {
                    assert!(c.contains(&t), "{}.{} default {t}", s.name, k.name);
                }
            }
        }
    }

    #[test]
    fn rule_text() {
        assert_eq!(POSITIVE.text(), "> 0");
        assert_eq!(NON_NEGATIVE.text(), ">= 0");
        assert_eq!(UNIT_INTERVAL.text(), "in [0, 1]");
        assert_eq!(FINITE.text(), "finite");
        assert!(EXTENDED.holds(f64::INFINITY) && !FINITE.holds(f64::INFINITY));
    }
}
