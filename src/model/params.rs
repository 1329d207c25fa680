//! Machine and feed parameters: the paper's Nomenclature as defaults, loading from TOML (any subset
//! of keys overrides the defaults) and validation with messages that name the offending key.
//!
//! Symbols in the doc comments are the paper's; SI units throughout, angles of the eliminators in
//! degrees in files and radians in code.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Normal-force law between feed layers (and between the bottom layer and the trough).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ContactLaw {
    /// Eq. (8): F = k_s δ^p c_R with c_R = 1 in compression, R² in restitution, (1+R²)/2 at δ̇ = 0.
    Paper,
    /// F = max(0, k_s δ^p + c δ̇) with c from the restitution coefficient (well-posed alternative).
    SpringDashpot,
}

impl ContactLaw {
    /// Every law (what tests that must cover each one iterate).
    pub const ALL: [ContactLaw; 2] = [ContactLaw::Paper, ContactLaw::SpringDashpot];

    pub fn name(self) -> &'static str {
        match self {
            ContactLaw::Paper => "paper",
            ContactLaw::SpringDashpot => "spring-dashpot",
        }
    }
}

/// How the vibrator's rotation is driven.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DriveKind {
    /// Induction motor with Kloss's static characteristic, Eq. (11); ω_ss is the control value.
    Motor,
    /// Prescribed φ̇ = ω_ss(t); the motor equation is dropped.
    Kinematic,
    /// A prescribed trough vibration (the `[vibration]` table) at ω_ss: the trough moves
    /// harmonically without rotation; motor, eliminators and suspension drop out and the feed
    /// does not act back (conveying theory's setting, docs/MODEL-NOTES.md).
    Prescribed,
}

impl DriveKind {
    /// Every drive (what tests that must cover each one iterate).
    pub const ALL: [DriveKind; 3] = [
        DriveKind::Motor,
        DriveKind::Kinematic,
        DriveKind::Prescribed,
    ];

    pub fn name(self) -> &'static str {
        match self {
            DriveKind::Motor => "motor",
            DriveKind::Kinematic => "kinematic",
            DriveKind::Prescribed => "prescribed",
        }
    }
}

/// The trough + frame ("main body"), its suspension and damping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BodyParams {
    /// m_r, trough mass (kg).
    pub mass: f64,
    /// J_r, moment of inertia of the body about its mass centre (kg·m²).
    pub inertia: f64,
    /// l1, distance from the mass centre to the left suspension (m).
    pub support_left: f64,
    /// l2, distance from the mass centre to the right suspension (m).
    pub support_right: f64,
    /// h, height of the trough surface above the mass centre (m).
    pub trough_height: f64,
    /// H, distance from the mass centre to the horizontal suspension hitch (m).
    pub hitch_height: f64,
    /// k_x, horizontal stiffness of one suspension (N/m); there are two.
    pub k_x: f64,
    /// k_y, vertical stiffness of one suspension (N/m); there are two.
    pub k_y: f64,
    /// b_x, horizontal damping of one suspension (N·s/m).
    pub b_x: f64,
    /// b_y, vertical damping of one suspension (N·s/m).
    pub b_y: f64,
}

impl Default for BodyParams {
    fn default() -> Self {
        Self {
            mass: 120.0,
            inertia: 25.0,
            support_left: 0.5,
            support_right: 0.5,
            trough_height: 0.0,
            hitch_height: 0.0,
            k_x: 75_000.0,
            k_y: 75_000.0,
            b_x: 50.0,
            b_y: 50.0,
        }
    }
}

/// The rotating unbalance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VibratorParams {
    /// m_w, unbalanced mass (kg).
    pub mass: f64,
    /// J_w, moment of inertia of the rotor about its axis (kg·m²).
    pub inertia: f64,
    /// e, eccentricity of the unbalanced mass (m).
    pub eccentricity: f64,
}

impl Default for VibratorParams {
    fn default() -> Self {
        Self {
            mass: 5.0,
            inertia: 0.1,
            eccentricity: 0.086,
        }
    }
}

/// The two Frahm eliminators.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EliminatorParams {
    /// m1 (kg).
    pub m1: f64,
    /// m2 (kg).
    pub m2: f64,
    /// k_f1 (N/m), stiffness along u1.
    pub k_f1: f64,
    /// k_f2 (N/m), stiffness along u2.
    pub k_f2: f64,
    /// b_f1 (N·s/m).
    pub b_f1: f64,
    /// b_f2 (N·s/m).
    pub b_f2: f64,
    /// β1, direction of eliminator 1 from the horizontal (degrees).
    pub beta1_deg: f64,
    /// β2, direction of eliminator 2 from the horizontal (degrees).
    pub beta2_deg: f64,
}

impl Default for EliminatorParams {
    fn default() -> Self {
        Self {
            m1: 18.0,
            m2: 18.0,
            k_f1: 444_132.0,
            k_f2: 320_885.0,
            b_f1: 60.0,
            b_f2: 50.0,
            beta1_deg: 45.0,
            beta2_deg: 135.0,
        }
    }
}

/// The induction motor (Kloss's static characteristic) and the drive kind.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotorParams {
    /// M_max, break-over torque (N·m).
    pub breakover_torque: f64,
    /// s_b, break-over slip: ω_max = (1 − s_b) ω_ss. Default: rated slip of a 1450 rev/min motor.
    pub breakover_slip: f64,
    /// Motor (Kloss) or kinematic (prescribed φ̇).
    pub drive: DriveKind,
}

impl Default for MotorParams {
    fn default() -> Self {
        Self {
            breakover_torque: 49.4,
            breakover_slip: 1.0 - 1450.0 / 1500.0,
            drive: DriveKind::Motor,
        }
    }
}

/// The prescribed trough vibration of `motor.drive = "prescribed"` (ignored by the other drives):
/// with θ = ω_ss t + φ0 the trough's displacement is
/// A (cos β, sin β) sin θ + A_n (−sin β, cos β) sin(θ + ψ), without rotation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VibrationParams {
    /// A, amplitude along the vibration direction (m); the prescribed drive needs A > 0.
    pub amplitude: f64,
    /// β, vibration direction from the trough surface (degrees, in [0, 180]).
    pub angle_deg: f64,
    /// A_n, amplitude of a second component normal to the first (m); 0 is linear vibration.
    pub amplitude_normal: f64,
    /// ψ, phase lead of the normal component (degrees); 90 with A_n > 0 is an ellipse on the
    /// axes (cos β, sin β), (−sin β, cos β).
    pub phase_deg: f64,
}

impl Default for VibrationParams {
    fn default() -> Self {
        Self {
            amplitude: 0.0,
            angle_deg: 30.0,
            amplitude_normal: 0.0,
            phase_deg: 90.0,
        }
    }
}

impl VibrationParams {
    /// The displacement as x = xs sin θ + xc cos θ, y = ys sin θ + yc cos θ: [xs, xc, ys, yc].
    pub fn coefficients(&self) -> [f64; 4] {
        let (sb, cb) = self.angle_deg.to_radians().sin_cos();
        let (sp, cp) = self.phase_deg.to_radians().sin_cos();
        let a = self.amplitude;
        let n = self.amplitude_normal;
        [
            a * cb - n * sb * cp,
            -n * sb * sp,
            a * sb + n * cb * cp,
            n * cb * sp,
        ]
    }

    /// The vertical amplitude of the orbit (m): Γ = (this) ω² / g is the throw number.
    pub fn vertical_amplitude(&self) -> f64 {
        let [_, _, ys, yc] = self.coefficients();
        ys.hypot(yc)
    }
}

/// The feed: columns of stacked layers with stiff contacts, restitution and Coulomb friction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FeedParams {
    /// Total feed mass (kg), shared equally by all layers. Zero means an empty trough.
    pub mass: f64,
    /// n_c, number of columns.
    pub columns: u32,
    /// n_l, layers per column.
    pub layers: u32,
    /// d, spacing between columns (m); columns are centred on the mass centre. Not in the paper.
    pub column_spacing: f64,
    /// k_s, contact stiffness (N/m^p).
    pub stiffness: f64,
    /// p, Hertz–Stajerman exponent.
    pub exponent: f64,
    /// R, restitution coefficient of normal impulses, in (0, 1].
    pub restitution: f64,
    /// μ, Coulomb friction coefficient.
    pub friction: f64,
    /// Normal-force law.
    pub contact: ContactLaw,
}

impl Default for FeedParams {
    fn default() -> Self {
        Self {
            mass: 20.0,
            columns: 5,
            layers: 4,
            column_spacing: 0.2,
            stiffness: 1e8,
            exponent: 1.0,
            restitution: 0.05,
            friction: 0.4,
            contact: ContactLaw::Paper,
        }
    }
}

/// Every parameter of one conveyor with its feed, except the operating point ω_ss.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    pub body: BodyParams,
    pub vibrator: VibratorParams,
    pub eliminators: EliminatorParams,
    pub motor: MotorParams,
    pub feed: FeedParams,
    /// The prescribed trough vibration (`motor.drive = "prescribed"` only).
    pub vibration: VibrationParams,
    /// g (m/s²); acts on the feed only (the machine's weight is balanced by static deflection).
    pub gravity: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            body: BodyParams::default(),
            vibrator: VibratorParams::default(),
            eliminators: EliminatorParams::default(),
            motor: MotorParams::default(),
            feed: FeedParams::default(),
            vibration: VibrationParams::default(),
            gravity: 9.81,
        }
    }
}

/// A parameter that failed validation: the dotted key, its value and what is allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}`: {message}")]
pub struct ParamError {
    pub key: String,
    pub message: String,
}

/// Why a parameter document or file, or the `[params]` table of a study or scenario, is refused.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    /// The TOML did not parse (the parser's message, with line and column).
    #[error("{0}")]
    Toml(String),
    #[error(transparent)]
    Invalid(#[from] ParamError),
    /// A value of a study's or scenario's `[params]` table, its key as the file spells it.
    #[error("`params.{}`: {}", .0.key, .0.message)]
    InTable(ParamError),
    /// A top-level shorthand (`contact`, `drive`) and its `[params]` key set different values.
    #[error("`{shorthand}` = \"{given}\" and `params.{key}` = \"{table}\" disagree; give it once (the shorthand or the table)")]
    Conflict {
        shorthand: &'static str,
        key: &'static str,
        given: &'static str,
        table: &'static str,
    },
    #[error("cannot read parameter file {}: {err}", path.display())]
    Read { path: PathBuf, err: std::io::Error },
    /// A parameter file that does not load, and why.
    #[error("{}: {err}", path.display())]
    File {
        path: PathBuf,
        err: Box<ParamsError>,
    },
}

fn check(key: &str, value: f64, ok: bool, allowed: &str) -> Result<(), ParamError> {
    if !value.is_finite() {
        return Err(ParamError {
            key: key.into(),
            message: format!("must be a finite number, got {value}"),
        });
    }
    if !ok {
        return Err(ParamError {
            key: key.into(),
            message: format!("{allowed}, got {value}"),
        });
    }
    Ok(())
}

fn positive(key: &str, v: f64) -> Result<(), ParamError> {
    check(key, v, v > 0.0, "must be > 0")
}

fn non_negative(key: &str, v: f64) -> Result<(), ParamError> {
    check(key, v, v >= 0.0, "must be >= 0")
}

fn finite(key: &str, v: f64) -> Result<(), ParamError> {
    check(key, v, true, "")
}

impl Params {
    /// Parse a TOML document holding any subset of the parameters; unset keys keep their defaults.
    pub fn from_toml_str(text: &str) -> Result<Self, ParamsError> {
        let params: Params =
            toml::from_str(text).map_err(|e| ParamsError::Toml(format_toml_error(&e)))?;
        params.validate()?;
        Ok(params)
    }

    /// Read and parse a parameter file.
    pub fn from_toml_file(path: &Path) -> Result<Self, ParamsError> {
        let text = std::fs::read_to_string(path).map_err(|err| ParamsError::Read {
            path: path.to_path_buf(),
            err,
        })?;
        Self::from_toml_str(&text).map_err(|err| ParamsError::File {
            path: path.to_path_buf(),
            err: Box::new(err),
        })
    }

    /// The `[params]` table of a study or scenario file with the file's top-level `contact` and
    /// `drive` shorthands applied, validated; an error names the key as the file spells it
    /// (`params.…`).
    pub fn resolve_file_table(
        mut self,
        contact: Option<ContactLaw>,
        drive: Option<DriveKind>,
    ) -> Result<Params, ParamsError> {
        // The table's value is known only when it differs from the default; then a shorthand
        // that says otherwise no longer beats it silently.
        let defaults = Params::default();
        if let Some(c) = contact {
            if self.feed.contact != defaults.feed.contact && self.feed.contact != c {
                return Err(ParamsError::Conflict {
                    shorthand: "contact",
                    key: "feed.contact",
                    given: c.name(),
                    table: self.feed.contact.name(),
                });
            }
            self.feed.contact = c;
        }
        if let Some(d) = drive {
            if self.motor.drive != defaults.motor.drive && self.motor.drive != d {
                return Err(ParamsError::Conflict {
                    shorthand: "drive",
                    key: "motor.drive",
                    given: d.name(),
                    table: self.motor.drive.name(),
                });
            }
            self.motor.drive = d;
        }
        self.validate().map_err(ParamsError::InTable)?;
        Ok(self)
    }

    /// Check every value for finiteness and physical sense; the first failure is returned.
    pub fn validate(&self) -> Result<(), ParamError> {
        let b = &self.body;
        positive("body.mass", b.mass)?;
        positive("body.inertia", b.inertia)?;
        positive("body.support_left", b.support_left)?;
        positive("body.support_right", b.support_right)?;
        finite("body.trough_height", b.trough_height)?;
        finite("body.hitch_height", b.hitch_height)?;
        positive("body.k_x", b.k_x)?;
        positive("body.k_y", b.k_y)?;
        non_negative("body.b_x", b.b_x)?;
        non_negative("body.b_y", b.b_y)?;
        let v = &self.vibrator;
        non_negative("vibrator.mass", v.mass)?;
        positive("vibrator.inertia", v.inertia)?;
        non_negative("vibrator.eccentricity", v.eccentricity)?;
        let e = &self.eliminators;
        positive("eliminators.m1", e.m1)?;
        positive("eliminators.m2", e.m2)?;
        positive("eliminators.k_f1", e.k_f1)?;
        positive("eliminators.k_f2", e.k_f2)?;
        non_negative("eliminators.b_f1", e.b_f1)?;
        non_negative("eliminators.b_f2", e.b_f2)?;
        finite("eliminators.beta1_deg", e.beta1_deg)?;
        finite("eliminators.beta2_deg", e.beta2_deg)?;
        let m = &self.motor;
        non_negative("motor.breakover_torque", m.breakover_torque)?;
        check(
            "motor.breakover_slip",
            m.breakover_slip,
            m.breakover_slip > 0.0 && m.breakover_slip < 1.0,
            "must lie in (0, 1)",
        )?;
        let f = &self.feed;
        non_negative("feed.mass", f.mass)?;
        if f.columns == 0 {
            return Err(ParamError {
                key: "feed.columns".into(),
                message: "must be at least 1".into(),
            });
        }
        if f.layers == 0 {
            return Err(ParamError {
                key: "feed.layers".into(),
                message: "must be at least 1".into(),
            });
        }
        if f.columns * f.layers > MAX_LAYERS as u32 {
            return Err(ParamError {
                key: "feed.columns".into(),
                message: format!(
                    "columns × layers must not exceed {MAX_LAYERS}, got {}",
                    f.columns * f.layers
                ),
            });
        }
        non_negative("feed.column_spacing", f.column_spacing)?;
        positive("feed.stiffness", f.stiffness)?;
        check(
            "feed.exponent",
            f.exponent,
            f.exponent >= 1.0 && f.exponent <= 3.0,
            "must lie in [1, 3]",
        )?;
        check(
            "feed.restitution",
            f.restitution,
            f.restitution > 0.0 && f.restitution <= 1.0,
            "must lie in (0, 1]",
        )?;
        non_negative("feed.friction", f.friction)?;
        let w = &self.vibration;
        non_negative("vibration.amplitude", w.amplitude)?;
        check(
            "vibration.angle_deg",
            w.angle_deg,
            (0.0..=180.0).contains(&w.angle_deg),
            "must lie in [0, 180] degrees from the trough surface",
        )?;
        non_negative("vibration.amplitude_normal", w.amplitude_normal)?;
        finite("vibration.phase_deg", w.phase_deg)?;
        if m.drive == DriveKind::Prescribed && w.amplitude + w.amplitude_normal <= 0.0 {
            return Err(ParamError {
                key: "vibration.amplitude".into(),
                message: "the prescribed drive (`motor.drive = \"prescribed\"`) needs a trough vibration: set `[vibration]` amplitude (m) > 0 and angle_deg".into(),
            });
        }
        if m.drive == DriveKind::Prescribed && w.amplitude + w.amplitude_normal > RUNAWAY_AMPLITUDE
        {
            return Err(ParamError {
                key: "vibration.amplitude".into(),
                message: format!(
                    "amplitude + amplitude_normal must stay below {RUNAWAY_AMPLITUDE} m (the divergence bound on the trough's displacement), got {}",
                    w.amplitude + w.amplitude_normal
                ),
            });
        }
        check("gravity", self.gravity, self.gravity >= 0.0, "must be >= 0")?;
        Ok(())
    }

    /// Mass of one feed layer, m_n = M_feed / (n_c n_l).
    pub fn layer_mass(&self) -> f64 {
        self.feed.mass / (self.feed.columns * self.feed.layers) as f64
    }

    /// Lever arm s_k of column k: evenly spaced by d and centred on the mass centre.
    pub fn column_arm(&self, k: usize) -> f64 {
        let centre = (self.feed.columns as f64 - 1.0) / 2.0;
        (k as f64 - centre) * self.feed.column_spacing
    }

    /// Largest time step the explicit scheme survives with the stiffest contact chain: a column
    /// of n layers on a rigid trough has highest eigenfrequency below 2 √(k_s/m_n), and symplectic
    /// Euler is stable for ω dt < 2. Zero feed mass gives the body's own limit.
    pub fn stability_limit_dt(&self) -> f64 {
        2.0 / self.stiffest_mode().1
    }

    /// What sets [`Params::stability_limit_dt`], and its ω_max bound (rad/s): the feed's contact
    /// springs, or the body's stiffest mode (an eliminator or the suspension), so that a refusal
    /// names the parameter to change.
    pub fn stiffest_mode(&self) -> (StiffestMode, f64) {
        let e = &self.eliminators;
        let k_body = 2.0 * (self.body.k_x + self.body.k_y);
        let w1 = (e.k_f1 / e.m1).sqrt();
        let w2 = (e.k_f2 / e.m2).sqrt();
        // An eliminator on a body is stiffened by at most the factor (1 + m_e/m_body) in ω².
        let ratio = (1.0 + (e.m1 + e.m2) / self.body.mass).sqrt();
        let suspension = (k_body / self.body.mass).sqrt();
        let (mut mode, mut omega) = if w1.max(w2) * ratio >= suspension {
            let which = if w2 > w1 { 2 } else { 1 };
            (StiffestMode::Eliminator(which), w1.max(w2) * ratio * 1.5)
        } else {
            (StiffestMode::Suspension, suspension * 1.5)
        };
        let m_n = self.layer_mass();
        if m_n > 0.0 {
            let contact = 2.0 * (self.feed.stiffness / m_n).sqrt();
            if contact >= omega {
                (mode, omega) = (StiffestMode::Contact, contact);
            }
        }
        (mode, omega)
    }
}

/// The mode that bounds the explicit part of the step ([`Params::stiffest_mode`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StiffestMode {
    /// The feed's contact springs: ω = 2√(k_s/m_n).
    Contact,
    /// Eliminator 1 or 2: √(k_f/m) stiffened by the body.
    Eliminator(u8),
    /// The suspension springs on the trough.
    Suspension,
}

/// Largest prescribed vibration amplitude (m): beyond it the trough would cross the divergence
/// bound of the protocol (engine::protocol::RUNAWAY_DISPLACEMENT, 1 m).
pub const RUNAWAY_AMPLITUDE: f64 = 0.5;

/// Upper bound on n_c × n_l, shared with the GPU kernel's fixed-size per-instance arrays.
pub const MAX_LAYERS: usize = 64;

/// Render a TOML parse error; the toml crate's Display names the line and column and quotes the
/// offending line, and for an unknown key lists the keys that are allowed there.
pub fn format_toml_error(e: &toml::de::Error) -> String {
    let text = e.to_string().trim_end().to_string();
    match unknown_field_hint(e.message()) {
        Some(hint) => format!("{text}; {hint}"),
        None => text,
    }
}

/// A "did you mean" for serde's "unknown field `X`, expected one of `a`, `b`, …": the allowed
/// name within two edits of X or sharing its start (`elim` → `eliminators`), or for a quoted
/// dotted key (`"elim.k_f2"`, one key to TOML) the parameter it resembles.
fn unknown_field_hint(message: &str) -> Option<String> {
    let rest = message.strip_prefix("unknown field `")?;
    let (field, rest) = rest.split_once('`')?;
    let expected: Vec<&str> = rest
        .split('`')
        .skip(1)
        .step_by(2)
        .filter(|s| !s.is_empty())
        .collect();
    if field.contains('.') {
        let near = super::param_keys::suggestions(field);
        let shown = near
            .first()
            .map(|k| format!("; did you mean `{k}`?"))
            .unwrap_or_default();
        return Some(format!(
            "a quoted dotted key is one key to TOML: write the parameter as a table (`[eliminators]` then `k_f2 = …`) or unquoted (`eliminators.k_f2 = …`){shown}"
        ));
    }
    let best = expected
        .iter()
        .map(|k| (super::param_keys::edit_distance(k, field), *k))
        .filter(|(d, k)| {
            *d <= 2 || (field.len() >= 3 && (k.starts_with(field) || field.starts_with(*k)))
        })
        .min()?;
    Some(format!("did you mean `{}`?", best.1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_get_the_name_they_resemble() {
        let e = |t: &str| format_toml_error(&toml::from_str::<Params>(t).unwrap_err());
        assert!(
            e("[elim]\nk_f2 = 1\n").ends_with("did you mean `eliminators`?"),
            "{}",
            e("[elim]\nk_f2 = 1\n")
        );
        assert!(e("[eliminators]\nk_f22 = 1\n").ends_with("did you mean `k_f2`?"));
        let dotted = e("\"elim.k_f2\" = 1\n");
        assert!(
            dotted.contains("a quoted dotted key is one key")
                && dotted.contains("`eliminators.k_f2`"),
            "{dotted}"
        );
        assert!(!e("[zzzzzz]\n").contains("did you mean"));
    }

    #[test]
    fn defaults_are_valid_and_match_the_nomenclature() {
        let p = Params::default();
        p.validate().unwrap();
        assert_eq!(p.eliminators.k_f1, 444_132.0);
        assert_eq!(p.layer_mass(), 1.0);
        assert!((p.column_arm(0) + 0.4).abs() < 1e-15);
        assert!((p.column_arm(4) - 0.4).abs() < 1e-15);
    }

    #[test]
    fn a_subset_overrides_only_what_it_names() {
        let p = Params::from_toml_str("[feed]\nmass = 35.0\n").unwrap();
        assert_eq!(p.feed.mass, 35.0);
        assert_eq!(p.feed.layers, 4);
        assert_eq!(p.body, BodyParams::default());
    }

    #[test]
    fn a_linear_vibration_has_the_throw_number_of_its_vertical_component() {
        let v = VibrationParams {
            amplitude: 2e-3,
            angle_deg: 30.0,
            ..Default::default()
        };
        let [xs, xc, ys, yc] = v.coefficients();
        assert!((xs - 2e-3 * 30f64.to_radians().cos()).abs() < 1e-18);
        assert!((ys - 1e-3).abs() < 1e-15 && xc == 0.0 && yc == 0.0);
        assert!((v.vertical_amplitude() - 1e-3).abs() < 1e-15);
    }

    #[test]
    fn the_prescribed_drive_is_refused_without_or_with_a_bad_vibration() {
        let e = Params::from_toml_str("[motor]\ndrive = \"prescribed\"\n").unwrap_err();
        assert!(
            matches!(&e, ParamsError::Invalid(p) if p.key == "vibration.amplitude" && p.message.contains("needs")),
            "{e:?}"
        );
        let e = Params::from_toml_str(
            "[motor]\ndrive = \"prescribed\"\n[vibration]\namplitude = -1e-3\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("`vibration.amplitude`: must be >= 0"), "{e}");
        let e = Params::from_toml_str(
            "[motor]\ndrive = \"prescribed\"\n[vibration]\namplitude = 1e-3\nangle_deg = 200\n",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("`vibration.angle_deg`: must lie in [0, 180]"),
            "{e}"
        );
        let p = Params::from_toml_str(
            "[motor]\ndrive = \"prescribed\"\n[vibration]\namplitude = 1e-3\nangle_deg = 45\n",
        )
        .unwrap();
        assert_eq!(p.motor.drive, DriveKind::Prescribed);
    }
}
