//! The ShiftSpec: which shift factors a deployment has, and how strong each one is.
//!
//! A spec is parsed from a TOML *string* (reading the file is the caller's job), validated,
//! and then sampled once per seed into a [`ResolvedSpec`] of concrete numbers. Every error
//! names the offending field as a dotted path.

use nalgebra::{DMatrix, DVector};
use rand::{Rng, RngCore};
use serde::{Deserialize, Serialize};

use crate::error::{CsaError, Result};
use crate::ident::actuator::Actuator;
use crate::ident::frame::{CommandFrame, FRAME_DIM};
use crate::ident::policy::PolicyRemap;
use crate::mask::{Factor, Mask, Module};

/// Policy remaps in a spec must be at least this well conditioned: a worse one cannot be
/// inverted reliably from probes, so it is almost certainly a typo.
pub const SPEC_CONDITION_LIMIT: f64 = 1e6;

/// A magnitude: a fixed value, or a range `{ min, max }` sampled uniformly per seed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged, expecting = "a number or a table { min, max }")]
pub enum Magnitude {
    Value(f64),
    Range(Range),
}

/// A closed interval of a real magnitude.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Range {
    pub min: f64,
    pub max: f64,
}

impl Magnitude {
    /// The value for one seed: a range draws one uniform number from `rng`, a value or a
    /// degenerate range draws nothing.
    pub fn sample(&self, rng: &mut dyn RngCore) -> f64 {
        match *self {
            Magnitude::Value(v) => v,
            Magnitude::Range(Range { min, max }) => {
                if min == max {
                    min
                } else {
                    rng.random_range(min..=max)
                }
            }
        }
    }

    /// The interval of values this magnitude can take.
    pub fn bounds(&self) -> (f64, f64) {
        match *self {
            Magnitude::Value(v) => (v, v),
            Magnitude::Range(Range { min, max }) => (min, max),
        }
    }

    /// The centre of the interval, used to check a spec before sampling.
    pub fn nominal(&self) -> f64 {
        let (lo, hi) = self.bounds();
        0.5 * (lo + hi)
    }

    fn check_finite_range(&self, field: &str) -> Result<()> {
        let (lo, hi) = self.bounds();
        for value in [lo, hi] {
            if !value.is_finite() {
                return Err(CsaError::NonFinite {
                    field: field.to_owned(),
                    value,
                });
            }
        }
        if lo > hi {
            return Err(CsaError::InvalidRange {
                field: field.to_owned(),
                min: lo,
                max: hi,
            });
        }
        Ok(())
    }

    fn check_positive(&self, field: &str) -> Result<()> {
        self.check_finite_range(field)?;
        let (lo, _) = self.bounds();
        if lo <= 0.0 {
            return Err(CsaError::NonPositive {
                field: field.to_owned(),
                value: lo,
            });
        }
        Ok(())
    }
}

/// An integer magnitude (control steps): a value or a range sampled uniformly, inclusive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged, expecting = "an integer or a table { min, max } of integers")]
pub enum StepMagnitude {
    Value(i64),
    Range(StepRange),
}

/// A closed interval of an integer magnitude.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepRange {
    pub min: i64,
    pub max: i64,
}

impl StepMagnitude {
    /// The interval of values this magnitude can take.
    pub fn bounds(&self) -> (i64, i64) {
        match *self {
            StepMagnitude::Value(v) => (v, v),
            StepMagnitude::Range(StepRange { min, max }) => (min, max),
        }
    }

    fn sample(&self, rng: &mut dyn RngCore) -> i64 {
        let (lo, hi) = self.bounds();
        if lo == hi {
            lo
        } else {
            rng.random_range(lo..=hi)
        }
    }
}

/// The whole spec, as written in TOML.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShiftSpec {
    /// A label for reports.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observation: Option<ObservationShift>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy: Option<PolicyShift>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dynamics: Option<DynamicsShift>,
}

/// Perception factor `E`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationShift {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pixel: Option<PixelShift>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub appearance: Option<AppearanceShift>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub extrinsic: Option<ExtrinsicShift>,
}

/// Camera extrinsics: the sensor camera itself moved by `(x, y, z)` metres in the world
/// frame and turned about its own axes (`pan_deg` about its up axis, counter-clockwise seen
/// from above the camera; `tilt_deg` about its right axis, up positive; `roll_deg` about its
/// optical axis), in that order. Perception still believes the camera is where it was, so
/// a point is seen where the moved camera's pixel and depth put it through the nominal
/// camera: a rigid motion of every perceived point, with parallax, which no pixel
/// translation undoes exactly.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtrinsicShift {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x: Option<Magnitude>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y: Option<Magnitude>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub z: Option<Magnitude>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pan_deg: Option<Magnitude>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tilt_deg: Option<Magnitude>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub roll_deg: Option<Magnitude>,
}

impl ExtrinsicShift {
    /// Each field's name and magnitude, in declaration (and drawing) order.
    pub fn fields(&self) -> [(&'static str, &Option<Magnitude>); 6] {
        [
            ("x", &self.x),
            ("y", &self.y),
            ("z", &self.z),
            ("pan_deg", &self.pan_deg),
            ("tilt_deg", &self.tilt_deg),
            ("roll_deg", &self.roll_deg),
        ]
    }
}

/// The widest turn an extrinsic shift may give the camera about any of its axes: beyond it
/// the camera looks somewhere else rather than at the workspace from another pose.
pub const MAX_EXTRINSIC_TURN_DEG: f64 = 45.0;

/// Pixel translation: image content moves by `(dx, dy)` pixels (x right, y down).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PixelShift {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dx: Option<Magnitude>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dy: Option<Magnitude>,
}

/// Appearance: `out_c = contrast · colour_gain_c · in_c + brightness`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AppearanceShift {
    /// Additive offset on pixel values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub brightness: Option<Magnitude>,
    /// Multiplier on all channels (positive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contrast: Option<Magnitude>,
    /// Per-channel multipliers (positive), e.g. `[r, g, b]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour_gain: Option<Vec<Magnitude>>,
}

/// Action-interface factor `g` on the arm part of the command: executed `= A u + b`.
///
/// `A` is `diag(scale)`, `matrix`, or the rotation `rotation_z_deg` (one of them); `b` is
/// `bias`; missing parts are identity and zero.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyShift {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<Vec<Magnitude>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bias: Option<Vec<Magnitude>>,
    /// Row-major square matrix.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub matrix: Option<Vec<Vec<Magnitude>>>,
    /// A turn of the TCP translation by this many degrees about the world z axis
    /// (counter-clockwise seen from above): `A = [[c, -s, 0], [s, c, 0], [0, 0, 1]]` on the
    /// three translation entries. A convenience for sweeps over the angle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_z_deg: Option<Magnitude>,
    /// The actuator family, after the remap: per arm entry, the width of a dead zone (an
    /// entry up to it executes as zero, a larger one loses it; normalized command units;
    /// [`crate::ident::actuator::Actuator`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deadzone: Option<Vec<Magnitude>>,
    /// Per arm entry, executed values are clipped to `±saturation` (large commands are cut).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub saturation: Option<Vec<Magnitude>>,
    /// The frame the deployment reads the TCP translation in, after the remap and the
    /// actuator: `"tcp"` turns it with the gripper (ManiSkill's `body_translation`), a
    /// state-dependent turn ([`crate::ident::frame`]); `"root"` is the source's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<CommandFrame>,
}

impl PolicyShift {
    /// How many leading command entries the remap covers: the size of whichever field
    /// defines `A` (a z rotation covers the three translation entries), else the bias's;
    /// 0 for an empty shift, which validation refuses.
    pub fn dim(&self) -> usize {
        self.matrix
            .as_ref()
            .map(Vec::len)
            .or(self.scale.as_ref().map(Vec::len))
            .or(self.rotation_z_deg.map(|_| 3))
            .or(self.bias.as_ref().map(Vec::len))
            .or(self.deadzone.as_ref().map(Vec::len))
            .or(self.saturation.as_ref().map(Vec::len))
            .or(self.turns_frame().then_some(FRAME_DIM))
            .unwrap_or(0)
    }

    /// Whether the spec reads the translation in the TCP's frame.
    pub fn turns_frame(&self) -> bool {
        self.frame == Some(CommandFrame::Tcp)
    }
}

/// The fields of [`PolicyShift`] that each define `A`; a spec sets at most one.
const POLICY_MATRIX_FIELDS: [&str; 3] = ["matrix", "scale", "rotation_z_deg"];

/// Dynamics factor `f`: multipliers on the simulation model and a constant action delay.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DynamicsShift {
    /// Multiplier on each task object's mass and inertia.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object_mass: Option<Magnitude>,
    /// Multiplier on the sliding friction of each task object's geoms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object_friction: Option<Magnitude>,
    /// Multiplier on the arm drive's damping `kd`, which acts inside the drive's force clamp
    /// (the PhysX drive law `clamp(kp·(g·q* − q) − kd·q̇, ±limit)` that `tasks` emulates).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_damping: Option<Magnitude>,
    /// Multiplier `g` on the arm drive's setpoint in that law, not on its stiffness: each
    /// joint then settles at this fraction of its target (a miscalibrated drive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuator_gain: Option<Magnitude>,
    /// Control steps between a command and its execution.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay: Option<StepMagnitude>,
}

/// The allowed keys, walked before serde so an unknown key is reported with its full path
/// (serde's `deny_unknown_fields` alone only knows the key, not where it is).
enum Schema {
    /// A [`Magnitude`]: a number or a `{ min, max }` table.
    Magnitude,
    /// An array whose items follow the inner schema.
    List(&'static Schema),
    /// A table with exactly these optional keys.
    Table(&'static [(&'static str, Schema)]),
    /// A single value serde checks (a word such as a frame's name).
    Word,
}

const PIXEL_KEYS: &[(&str, Schema)] = &[("dx", Schema::Magnitude), ("dy", Schema::Magnitude)];
const APPEARANCE_KEYS: &[(&str, Schema)] = &[
    ("brightness", Schema::Magnitude),
    ("contrast", Schema::Magnitude),
    ("colour_gain", Schema::List(&Schema::Magnitude)),
];
const EXTRINSIC_KEYS: &[(&str, Schema)] = &[
    ("x", Schema::Magnitude),
    ("y", Schema::Magnitude),
    ("z", Schema::Magnitude),
    ("pan_deg", Schema::Magnitude),
    ("tilt_deg", Schema::Magnitude),
    ("roll_deg", Schema::Magnitude),
];
const OBSERVATION_KEYS: &[(&str, Schema)] = &[
    ("pixel", Schema::Table(PIXEL_KEYS)),
    ("appearance", Schema::Table(APPEARANCE_KEYS)),
    ("extrinsic", Schema::Table(EXTRINSIC_KEYS)),
];
const POLICY_KEYS: &[(&str, Schema)] = &[
    ("scale", Schema::List(&Schema::Magnitude)),
    ("bias", Schema::List(&Schema::Magnitude)),
    ("matrix", Schema::List(&Schema::List(&Schema::Magnitude))),
    ("rotation_z_deg", Schema::Magnitude),
    ("deadzone", Schema::List(&Schema::Magnitude)),
    ("saturation", Schema::List(&Schema::Magnitude)),
    ("frame", Schema::Word),
];
const DYNAMICS_KEYS: &[(&str, Schema)] = &[
    ("object_mass", Schema::Magnitude),
    ("object_friction", Schema::Magnitude),
    ("joint_damping", Schema::Magnitude),
    ("actuator_gain", Schema::Magnitude),
    ("delay", Schema::Magnitude),
];
const FACTOR_KEYS: &[(&str, Schema)] = &[
    ("observation", Schema::Table(OBSERVATION_KEYS)),
    ("policy", Schema::Table(POLICY_KEYS)),
    ("dynamics", Schema::Table(DYNAMICS_KEYS)),
];
const RANGE_KEYS: &[&str] = &["min", "max"];

fn check_keys(value: &toml::Value, schema: &Schema, path: &str) -> Result<()> {
    match (schema, value) {
        (Schema::Table(keys), toml::Value::Table(table)) => {
            for (key, child) in table {
                let child_path = format!("{path}.{key}");
                match keys.iter().find(|(name, _)| name == key) {
                    Some((_, child_schema)) => check_keys(child, child_schema, &child_path)?,
                    None => {
                        return Err(CsaError::UnknownField {
                            field: child_path,
                            expected: keys
                                .iter()
                                .map(|(name, _)| *name)
                                .collect::<Vec<_>>()
                                .join(", "),
                        });
                    }
                }
            }
            Ok(())
        }
        (Schema::Magnitude, toml::Value::Table(table)) => {
            for key in table.keys() {
                if !RANGE_KEYS.contains(&key.as_str()) {
                    return Err(CsaError::UnknownField {
                        field: format!("{path}.{key}"),
                        expected: RANGE_KEYS.join(", "),
                    });
                }
            }
            Ok(())
        }
        (Schema::List(item), toml::Value::Array(items)) => {
            for (i, child) in items.iter().enumerate() {
                check_keys(child, item, &format!("{path}[{i}]"))?;
            }
            Ok(())
        }
        // Wrong types are reported by serde, with the line.
        _ => Ok(()),
    }
}

impl ShiftSpec {
    /// Parses and validates a spec from TOML text.
    pub fn from_toml_str(text: &str) -> Result<ShiftSpec> {
        let table: toml::Table = toml::from_str(text).map_err(|e| CsaError::Toml {
            reason: e.to_string().trim_end().to_owned(),
        })?;
        ShiftSpec::from_toml_table(table)
    }

    /// Validates a spec already parsed as a TOML table (e.g. a `[shift]` table of a larger
    /// file), with the same checks and field paths as [`ShiftSpec::from_toml_str`].
    pub fn from_toml_table(table: toml::Table) -> Result<ShiftSpec> {
        for (key, value) in &table {
            if key == "name" {
                continue;
            }
            match FACTOR_KEYS.iter().find(|(name, _)| name == key) {
                Some((_, schema)) => check_keys(value, schema, key)?,
                None => return Err(CsaError::UnknownFactor { field: key.clone() }),
            }
        }
        let spec: ShiftSpec =
            toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| CsaError::Toml {
                    reason: e.to_string().trim_end().to_owned(),
                })?;
        spec.validate()?;
        Ok(spec)
    }

    /// The same spec with one scalar magnitude set, by its dotted path (e.g.
    /// `dynamics.actuator_gain`, `observation.pixel.dx`, `policy.rotation_z_deg`), then
    /// validated again: what a sweep cell deploys. Setting `policy.rotation_z_deg` replaces
    /// the spec's `policy.matrix` or `policy.scale`, which it would otherwise conflict with. A path that names no scalar magnitude is
    /// [`CsaError::UnknownField`] with the keys allowed there; a value the spec's rules
    /// refuse is the error those rules give, naming the field.
    pub fn with_value(&self, path: &str, value: f64) -> Result<ShiftSpec> {
        let segments: Vec<&str> = path.split('.').collect();
        let mut keys = FACTOR_KEYS;
        let mut walked = String::new();
        let mut leaf_is_steps = false;
        let mut leaf_is_list = false;
        for (i, segment) in segments.iter().enumerate() {
            let here = if walked.is_empty() {
                segment.to_string()
            } else {
                format!("{walked}.{segment}")
            };
            let unknown = |expected: &[(&str, Schema)]| CsaError::UnknownField {
                field: here.clone(),
                expected: expected
                    .iter()
                    .map(|(name, _)| *name)
                    .collect::<Vec<_>>()
                    .join(", "),
            };
            let Some((_, schema)) = keys.iter().find(|(name, _)| name == segment) else {
                return Err(unknown(keys));
            };
            let last = i + 1 == segments.len();
            match (schema, last) {
                (Schema::Table(inner), false) => keys = inner,
                (Schema::Magnitude, true) => leaf_is_steps = here == "dynamics.delay",
                // A per-entry list takes the value on every entry (e.g. a deadzone width).
                (Schema::List(Schema::Magnitude), true) if segments[0] == "policy" => {
                    leaf_is_list = true
                }
                _ => {
                    return Err(CsaError::InvalidField {
                        field: here,
                        reason: "a sweep sets one number; name a scalar magnitude such as \
                                 dynamics.actuator_gain or observation.pixel.dx"
                            .into(),
                    });
                }
            }
            walked = here;
        }
        if !value.is_finite() {
            return Err(CsaError::NonFinite {
                field: path.to_string(),
                value,
            });
        }
        let leaf = if leaf_is_steps {
            if value.fract() != 0.0 {
                return Err(CsaError::InvalidField {
                    field: path.to_string(),
                    reason: format!("a delay is a whole number of control steps, got {value}"),
                });
            }
            toml::Value::Integer(value as i64)
        } else {
            toml::Value::Float(value)
        };
        let mut table = toml::Table::try_from(self).map_err(|e| CsaError::Toml {
            reason: e.to_string(),
        })?;
        let mut at = &mut table;
        for segment in &segments[..segments.len() - 1] {
            at = at
                .entry(segment.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .expect("the schema walk above checked this is a table");
        }
        let leaf_name = segments[segments.len() - 1];
        // A swept rotation replaces whatever else defined the policy's matrix.
        if segments[0] == "policy" && POLICY_MATRIX_FIELDS.contains(&leaf_name) {
            for other in POLICY_MATRIX_FIELDS.iter().filter(|f| **f != leaf_name) {
                at.remove(*other);
            }
        }
        let leaf = if leaf_is_list {
            let entries = self.policy.as_ref().map_or(0, PolicyShift::dim);
            if entries == 0 {
                return Err(CsaError::InvalidField {
                    field: path.to_string(),
                    reason: "a sweep sets every entry of this list; the spec must say how many \
                             entries the policy shift has (e.g. give the list once)"
                        .into(),
                });
            }
            toml::Value::Array(vec![leaf; entries])
        } else {
            leaf
        };
        at.insert(leaf_name.to_string(), leaf);
        ShiftSpec::from_toml_table(table)
    }

    /// The spec as TOML text; parsing it back gives the same spec.
    pub fn to_toml_string(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| CsaError::Toml {
            reason: e.to_string(),
        })
    }

    /// The factors this spec shifts.
    pub fn mask(&self) -> Mask {
        Mask::from_bits([
            self.observation.is_some(),
            self.policy.is_some(),
            self.dynamics.is_some(),
        ])
    }

    /// Checks that the pixel translation's magnitudes (every value a range may draw) are
    /// smaller than a `width × height` image: a shift of the image size or more would leave
    /// nothing of the rendered content, so a vision protocol refuses it up front.
    pub fn check_image_size(&self, width: usize, height: usize) -> Result<()> {
        let Some(pixel) = self.observation.as_ref().and_then(|o| o.pixel.as_ref()) else {
            return Ok(());
        };
        for (field, magnitude, size) in [
            ("observation.pixel.dx", &pixel.dx, width),
            ("observation.pixel.dy", &pixel.dy, height),
        ] {
            if let Some(m) = magnitude {
                let (lo, hi) = m.bounds();
                let widest = lo.abs().max(hi.abs());
                if widest >= size as f64 {
                    return Err(CsaError::InvalidField {
                        field: field.into(),
                        reason: format!(
                            "a shift of {widest} px is at least the {width}x{height} image's \
                             size; it must be smaller than {size} px"
                        ),
                    });
                }
            }
        }
        Ok(())
    }

    /// Checks every field; [`ShiftSpec::from_toml_str`] already calls this.
    pub fn validate(&self) -> Result<()> {
        if let Some(obs) = &self.observation {
            if obs.pixel.is_none() && obs.appearance.is_none() && obs.extrinsic.is_none() {
                return Err(empty("observation"));
            }
            if let Some(extrinsic) = &obs.extrinsic {
                if extrinsic.fields().iter().all(|(_, m)| m.is_none()) {
                    return Err(empty("observation.extrinsic"));
                }
                for (name, magnitude) in extrinsic.fields() {
                    let field = format!("observation.extrinsic.{name}");
                    check_opt(magnitude, &field, Magnitude::check_finite_range)?;
                    let (lo, hi) = magnitude.map_or((0.0, 0.0), |m| m.bounds());
                    let widest = lo.abs().max(hi.abs());
                    if name.ends_with("_deg") && widest > MAX_EXTRINSIC_TURN_DEG {
                        return Err(CsaError::InvalidField {
                            field,
                            reason: format!(
                                "a turn of {widest} degrees points the camera away from the \
                                 workspace; at most {MAX_EXTRINSIC_TURN_DEG} degrees"
                            ),
                        });
                    }
                }
            }
            if let Some(pixel) = &obs.pixel {
                if pixel.dx.is_none() && pixel.dy.is_none() {
                    return Err(empty("observation.pixel"));
                }
                check_opt(
                    &pixel.dx,
                    "observation.pixel.dx",
                    Magnitude::check_finite_range,
                )?;
                check_opt(
                    &pixel.dy,
                    "observation.pixel.dy",
                    Magnitude::check_finite_range,
                )?;
            }
            if let Some(app) = &obs.appearance {
                if app.brightness.is_none() && app.contrast.is_none() && app.colour_gain.is_none() {
                    return Err(empty("observation.appearance"));
                }
                check_opt(
                    &app.brightness,
                    "observation.appearance.brightness",
                    Magnitude::check_finite_range,
                )?;
                check_opt(
                    &app.contrast,
                    "observation.appearance.contrast",
                    Magnitude::check_positive,
                )?;
                if let Some(gains) = &app.colour_gain {
                    if gains.is_empty() {
                        return Err(CsaError::InvalidField {
                            field: "observation.appearance.colour_gain".into(),
                            reason: "needs at least one channel".into(),
                        });
                    }
                    for (i, g) in gains.iter().enumerate() {
                        g.check_positive(&format!("observation.appearance.colour_gain[{i}]"))?;
                    }
                }
            }
        }
        if let Some(policy) = &self.policy {
            validate_policy(policy)?;
        }
        if let Some(dynamics) = &self.dynamics {
            let multipliers = [
                (&dynamics.object_mass, "dynamics.object_mass"),
                (&dynamics.object_friction, "dynamics.object_friction"),
                (&dynamics.joint_damping, "dynamics.joint_damping"),
                (&dynamics.actuator_gain, "dynamics.actuator_gain"),
            ];
            if multipliers.iter().all(|(m, _)| m.is_none()) && dynamics.delay.is_none() {
                return Err(empty("dynamics"));
            }
            for (magnitude, field) in multipliers {
                check_opt(magnitude, field, Magnitude::check_positive)?;
            }
            if let Some(delay) = &dynamics.delay {
                let (lo, hi) = delay.bounds();
                if lo > hi {
                    return Err(CsaError::InvalidRange {
                        field: "dynamics.delay".into(),
                        min: lo as f64,
                        max: hi as f64,
                    });
                }
                if lo < 0 {
                    return Err(CsaError::NegativeDelay {
                        field: "dynamics.delay".into(),
                        value: lo,
                    });
                }
            }
        }
        Ok(())
    }

    /// Whether the spec shifts `factor`: its module's table for a whole module, the
    /// family's own fields for a family.
    pub fn shifts(&self, factor: Factor) -> bool {
        let obs = self.observation.as_ref();
        let pol = self.policy.as_ref();
        let dynamics = self.dynamics.as_ref();
        match factor {
            Factor::Obs => obs.is_some(),
            Factor::Policy => pol.is_some(),
            Factor::Dynamics => dynamics.is_some(),
            Factor::Pixel => obs.is_some_and(|o| o.pixel.is_some()),
            Factor::Appearance => obs.is_some_and(|o| o.appearance.is_some()),
            Factor::Extrinsic => obs.is_some_and(|o| o.extrinsic.is_some()),
            Factor::Remap => pol.is_some_and(|p| {
                p.scale.is_some()
                    || p.matrix.is_some()
                    || p.rotation_z_deg.is_some()
                    || p.bias.is_some()
            }),
            Factor::Deadzone => pol.is_some_and(|p| p.deadzone.is_some()),
            Factor::Saturation => pol.is_some_and(|p| p.saturation.is_some()),
            Factor::Frame => pol.is_some_and(PolicyShift::turns_frame),
            Factor::Gain => dynamics.is_some_and(|d| d.actuator_gain.is_some()),
            Factor::Damping => dynamics.is_some_and(|d| d.joint_damping.is_some()),
            Factor::Mass => dynamics.is_some_and(|d| d.object_mass.is_some()),
            Factor::Friction => dynamics.is_some_and(|d| d.object_friction.is_some()),
            Factor::Delay => dynamics.is_some_and(|d| d.delay.is_some()),
        }
    }

    /// Draws the concrete magnitudes for one seed.
    ///
    /// Fields are drawn in declaration order (observation, policy, dynamics; within each,
    /// as listed in the structs), so the same spec and RNG state give the same numbers.
    pub fn sample(&self, rng: &mut dyn RngCore) -> Result<ResolvedSpec> {
        self.validate()?;
        let observation = self.observation.as_ref().map(|obs| {
            let pixel = obs.pixel.as_ref().map_or([0.0, 0.0], |p| {
                [
                    p.dx.map_or(0.0, |m| m.sample(rng)),
                    p.dy.map_or(0.0, |m| m.sample(rng)),
                ]
            });
            let appearance = obs.appearance.as_ref().map(|a| ResolvedAppearance {
                brightness: a.brightness.map_or(0.0, |m| m.sample(rng)),
                contrast: a.contrast.map_or(1.0, |m| m.sample(rng)),
                colour_gain: a
                    .colour_gain
                    .as_ref()
                    .map_or_else(|| vec![1.0], |g| g.iter().map(|m| m.sample(rng)).collect()),
            });
            // Drawn last, and only when given, so a spec without it draws what it drew
            // before it existed.
            let extrinsic = obs.extrinsic.as_ref().map(|e| {
                let [x, y, z, pan, tilt, roll] =
                    e.fields().map(|(_, m)| m.map_or(0.0, |m| m.sample(rng)));
                ResolvedExtrinsic {
                    translation: [x, y, z],
                    rotation_deg: [pan, tilt, roll],
                }
            });
            ResolvedObservation {
                pixel,
                appearance,
                extrinsic,
            }
        });
        let frame = self
            .policy
            .as_ref()
            .filter(|p| p.turns_frame())
            .map(|_| CommandFrame::Tcp);
        let (policy, actuator) = match &self.policy {
            Some(p) => {
                let remap = policy_matrix(p, |m| m.sample(rng));
                check_invertible(&remap, p)?;
                // Drawn after the remap, and only when given, so a spec without them draws
                // exactly what it drew before they existed.
                let actuator = (p.deadzone.is_some() || p.saturation.is_some()).then(|| {
                    let dim = remap.dim();
                    let mut draw = |m: &Option<Vec<Magnitude>>, none: f64| match m {
                        Some(list) => list.iter().map(|m| m.sample(rng)).collect(),
                        None => vec![none; dim],
                    };
                    let deadzone = draw(&p.deadzone, 0.0);
                    let saturation = draw(&p.saturation, f64::INFINITY);
                    Actuator {
                        deadzone,
                        saturation,
                    }
                });
                (Some(remap), actuator)
            }
            None => (None, None),
        };
        let dynamics = self.dynamics.as_ref().map(|d| ResolvedDynamics {
            object_mass: d.object_mass.map_or(1.0, |m| m.sample(rng)),
            object_friction: d.object_friction.map_or(1.0, |m| m.sample(rng)),
            joint_damping: d.joint_damping.map_or(1.0, |m| m.sample(rng)),
            actuator_gain: d.actuator_gain.map_or(1.0, |m| m.sample(rng)),
            // Validation guarantees a non-negative delay.
            delay: d.delay.map_or(0, |m| m.sample(rng).max(0) as usize),
        });
        Ok(ResolvedSpec {
            observation,
            policy,
            actuator,
            frame,
            dynamics,
        })
    }
}

fn empty(field: &str) -> CsaError {
    CsaError::EmptyFactor {
        field: field.to_owned(),
    }
}

fn check_opt(
    magnitude: &Option<Magnitude>,
    field: &str,
    check: fn(&Magnitude, &str) -> Result<()>,
) -> Result<()> {
    magnitude.as_ref().map_or(Ok(()), |m| check(m, field))
}

fn validate_policy(policy: &PolicyShift) -> Result<()> {
    if policy.scale.is_none()
        && policy.bias.is_none()
        && policy.matrix.is_none()
        && policy.rotation_z_deg.is_none()
        && policy.deadzone.is_none()
        && policy.saturation.is_none()
        && !policy.turns_frame()
    {
        return Err(empty("policy"));
    }
    let set = [
        policy.matrix.is_some(),
        policy.scale.is_some(),
        policy.rotation_z_deg.is_some(),
    ];
    let mut given = POLICY_MATRIX_FIELDS
        .iter()
        .zip(set)
        .filter_map(|(f, s)| s.then_some(*f));
    if let (Some(first), Some(second)) = (given.next(), given.next()) {
        return Err(CsaError::ConflictingFields {
            field: format!("policy.{first}"),
            other: format!("policy.{second}"),
        });
    }
    if let Some(angle) = &policy.rotation_z_deg {
        angle.check_finite_range("policy.rotation_z_deg")?;
    }
    let dim = policy.dim();
    if dim == 0 {
        return Err(CsaError::InvalidField {
            field: "policy".into(),
            reason: "the remap needs at least one command dimension".into(),
        });
    }
    if let Some(bias) = &policy.bias {
        if bias.len() != dim {
            return Err(CsaError::DimensionMismatch {
                field: "policy.bias".into(),
                expected: dim,
                found: bias.len(),
            });
        }
        for (i, b) in bias.iter().enumerate() {
            b.check_finite_range(&format!("policy.bias[{i}]"))?;
        }
    }
    if let Some(scale) = &policy.scale {
        for (i, s) in scale.iter().enumerate() {
            let field = format!("policy.scale[{i}]");
            s.check_finite_range(&field)?;
            let (lo, hi) = s.bounds();
            // A scale range that reaches zero can be sampled singular.
            if lo <= 0.0 && hi >= 0.0 {
                return Err(CsaError::NotInvertible {
                    field,
                    reason: format!("scale range [{lo}, {hi}] contains zero"),
                });
            }
        }
    }
    if let Some(matrix) = &policy.matrix {
        for (r, row) in matrix.iter().enumerate() {
            if row.len() != dim {
                return Err(CsaError::DimensionMismatch {
                    field: format!("policy.matrix[{r}]"),
                    expected: dim,
                    found: row.len(),
                });
            }
            for (c, m) in row.iter().enumerate() {
                m.check_finite_range(&format!("policy.matrix[{r}][{c}]"))?;
            }
        }
    }
    for (field, list) in [
        ("deadzone", &policy.deadzone),
        ("saturation", &policy.saturation),
    ] {
        let Some(list) = list else { continue };
        if list.len() != dim {
            return Err(CsaError::DimensionMismatch {
                field: format!("policy.{field}"),
                expected: dim,
                found: list.len(),
            });
        }
        for (i, m) in list.iter().enumerate() {
            let field = format!("policy.{field}[{i}]");
            m.check_finite_range(&field)?;
            let (lo, hi) = m.bounds();
            // Commands are normalized to [-1, 1]: a deadzone of 1 ignores every command, a
            // saturation of 0 executes none.
            let fine = if field.contains("deadzone") {
                lo >= 0.0 && hi < 1.0
            } else {
                lo > 0.0
            };
            if !fine {
                return Err(CsaError::InvalidField {
                    field,
                    reason: format!(
                        "[{lo}, {hi}] is outside the normalized command range: a deadzone \
                         must lie in [0, 1), a saturation above 0"
                    ),
                });
            }
        }
    }
    if let (Some(deadzone), Some(saturation)) = (&policy.deadzone, &policy.saturation) {
        for (i, (d, s)) in deadzone.iter().zip(saturation).enumerate() {
            if d.bounds().1 >= s.bounds().0 {
                return Err(CsaError::InvalidField {
                    field: format!("policy.saturation[{i}]"),
                    reason: format!(
                        "a saturation of {} at or below the deadzone {} executes nothing",
                        s.bounds().0,
                        d.bounds().1
                    ),
                });
            }
        }
    }
    // Ranges are re-checked after sampling; the nominal remap catches typos early.
    let nominal = policy_matrix(policy, |m| m.nominal());
    check_invertible(&nominal, policy)
}

/// Builds `A`, `b` from a validated policy shift, evaluating each magnitude with `value`.
fn policy_matrix(policy: &PolicyShift, mut value: impl FnMut(&Magnitude) -> f64) -> PolicyRemap {
    let (a, dim) = if let Some(matrix) = &policy.matrix {
        let dim = matrix.len();
        let mut a = DMatrix::zeros(dim, dim);
        for (r, row) in matrix.iter().enumerate() {
            for (c, m) in row.iter().enumerate() {
                a[(r, c)] = value(m);
            }
        }
        (a, dim)
    } else if let Some(angle) = &policy.rotation_z_deg {
        let (s, c) = value(angle).to_radians().sin_cos();
        (
            DMatrix::from_row_slice(3, 3, &[c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0]),
            3,
        )
    } else if let Some(scale) = &policy.scale {
        let diag: Vec<f64> = scale.iter().map(&mut value).collect();
        (
            DMatrix::from_diagonal(&DVector::from_vec(diag)),
            scale.len(),
        )
    } else {
        // Bias only, or the actuator family alone: the matrix is the identity.
        let dim = policy.dim();
        (DMatrix::identity(dim, dim), dim)
    };
    let b = policy.bias.as_ref().map_or_else(
        || DVector::zeros(dim),
        |bias| DVector::from_iterator(dim, bias.iter().map(value)),
    );
    PolicyRemap { a, b }
}

fn check_invertible(remap: &PolicyRemap, policy: &PolicyShift) -> Result<()> {
    let field = if policy.matrix.is_some() {
        "policy.matrix"
    } else if policy.scale.is_some() {
        "policy.scale"
    } else if policy.rotation_z_deg.is_some() {
        // A rotation is always invertible.
        return Ok(());
    } else {
        // Bias only: the matrix is the identity.
        return Ok(());
    };
    let condition = remap.condition_number();
    if condition.is_finite() && condition <= SPEC_CONDITION_LIMIT {
        Ok(())
    } else {
        Err(CsaError::NotInvertible {
            field: field.to_owned(),
            reason: format!("condition number {condition:.3e} exceeds {SPEC_CONDITION_LIMIT:e}"),
        })
    }
}

/// One seed's concrete shift: what `tasks` applies to a simulation.
///
/// A factor that the spec does not name is `None`; use [`ResolvedSpec::masked`] to switch
/// factors off for a deployment mask.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResolvedSpec {
    pub observation: Option<ResolvedObservation>,
    pub policy: Option<PolicyRemap>,
    /// The actuator family of the policy factor, applied after `policy` (the identity
    /// remap when the spec gives only a deadzone or saturation).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuator: Option<Actuator>,
    /// The frame of the policy factor, after the actuator: `Some(Tcp)` when the TCP
    /// translation is read in the TCP's frame ([`crate::ident::frame`]), else `None`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<CommandFrame>,
    pub dynamics: Option<ResolvedDynamics>,
}

/// Concrete perception shift.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResolvedObservation {
    /// Content translation `(dx, dy)` in pixels.
    pub pixel: [f64; 2],
    pub appearance: Option<ResolvedAppearance>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub extrinsic: Option<ResolvedExtrinsic>,
}

/// Concrete camera extrinsics ([`ExtrinsicShift`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ResolvedExtrinsic {
    /// Where the camera moved, metres in the world frame.
    pub translation: [f64; 3],
    /// `(pan, tilt, roll)` in degrees, about the camera's up, right and optical axes.
    pub rotation_deg: [f64; 3],
}

impl ResolvedExtrinsic {
    /// The turn in the camera's own frame (MuJoCo's: x right, y up, looking along −z):
    /// `R = R_y(pan) · R_x(tilt) · R_z(−roll)`, so the moved camera's axes are the nominal
    /// axes times `R` (row-major).
    pub fn local_rotation(&self) -> [[f64; 3]; 3] {
        let [pan, tilt, roll] = self.rotation_deg.map(f64::to_radians);
        let r = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), pan)
            * nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::x_axis(), tilt)
            * nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), -roll);
        let m = r.matrix();
        std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
    }
}

/// Concrete appearance shift: `out_c = contrast · colour_gain_c · in_c + brightness`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResolvedAppearance {
    pub brightness: f64,
    pub contrast: f64,
    /// One gain per channel; a single entry applies to every channel.
    pub colour_gain: Vec<f64>,
}

impl ResolvedAppearance {
    /// The gain applied to channel `c`.
    pub fn gain(&self, c: usize) -> f64 {
        let colour = if self.colour_gain.len() == 1 {
            self.colour_gain[0]
        } else {
            self.colour_gain.get(c).copied().unwrap_or(1.0)
        };
        self.contrast * colour
    }
}

/// Concrete dynamics shift: multipliers (1 = unchanged) and a delay in control steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResolvedDynamics {
    pub object_mass: f64,
    pub object_friction: f64,
    pub joint_damping: f64,
    pub actuator_gain: f64,
    pub delay: usize,
}

impl ResolvedSpec {
    /// The same shift with the factors outside `mask` switched off: a whole module's factor
    /// keeps everything of its module, a family keeps its own fields and leaves the rest of
    /// its module at the source's values (no pixel shift, the identity remap, no dead zone,
    /// multipliers of 1, no delay).
    pub fn masked(&self, mask: Mask) -> ResolvedSpec {
        let on = |f: Factor| mask.contains(f) || mask.contains(f.module().factor());
        let observation = self
            .observation
            .as_ref()
            .filter(|_| mask.touches(Module::Obs))
            .map(|o| ResolvedObservation {
                pixel: if on(Factor::Pixel) {
                    o.pixel
                } else {
                    [0.0, 0.0]
                },
                appearance: o.appearance.clone().filter(|_| on(Factor::Appearance)),
                extrinsic: o.extrinsic.filter(|_| on(Factor::Extrinsic)),
            });
        let policy = self
            .policy
            .as_ref()
            .filter(|_| mask.touches(Module::Policy))
            .map(|p| {
                if on(Factor::Remap) {
                    p.clone()
                } else {
                    PolicyRemap::identity(p.dim())
                }
            });
        let actuator = self
            .actuator
            .as_ref()
            .filter(|_| mask.touches(Module::Policy))
            .and_then(|a| {
                let deadzone = on(Factor::Deadzone);
                let saturation = on(Factor::Saturation);
                (deadzone || saturation).then(|| Actuator {
                    deadzone: if deadzone {
                        a.deadzone.clone()
                    } else {
                        vec![0.0; a.deadzone.len()]
                    },
                    saturation: if saturation {
                        a.saturation.clone()
                    } else {
                        vec![f64::INFINITY; a.saturation.len()]
                    },
                })
            });
        let dynamics = self
            .dynamics
            .as_ref()
            .filter(|_| mask.touches(Module::Dynamics))
            .map(|d| {
                let pick = |f: Factor, v: f64| if on(f) { v } else { 1.0 };
                ResolvedDynamics {
                    object_mass: pick(Factor::Mass, d.object_mass),
                    object_friction: pick(Factor::Friction, d.object_friction),
                    joint_damping: pick(Factor::Damping, d.joint_damping),
                    actuator_gain: pick(Factor::Gain, d.actuator_gain),
                    delay: if on(Factor::Delay) { d.delay } else { 0 },
                }
            });
        let frame = self
            .frame
            .filter(|_| mask.touches(Module::Policy) && on(Factor::Frame));
        ResolvedSpec {
            observation,
            policy,
            actuator,
            frame,
            dynamics,
        }
    }

    /// The factors this resolved spec shifts.
    pub fn mask(&self) -> Mask {
        Mask::from_bits([
            self.observation.is_some(),
            self.policy.is_some(),
            self.dynamics.is_some(),
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pixel_shift_of_the_image_size_is_refused_naming_the_field() {
        let spec = ShiftSpec::from_toml_str(
            "[observation.pixel]\ndx = 6.0\ndy = { min = -130.0, max = 4.0 }\n",
        )
        .unwrap();
        let err = spec.check_image_size(128, 128).unwrap_err();
        assert_eq!(err.field(), Some("observation.pixel.dy"));
        assert!(err.to_string().contains("130"), "{err}");
        assert!(spec.check_image_size(256, 256).is_ok());
        let dx = ShiftSpec::from_toml_str("[observation.pixel]\ndx = 128.0\n").unwrap();
        assert_eq!(
            dx.check_image_size(128, 128).unwrap_err().field(),
            Some("observation.pixel.dx")
        );
    }
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const FULL: &str = r#"
name = "full"

[observation.pixel]
dx = 6.5
dy = { min = -3.0, max = -2.0 }

[observation.appearance]
brightness = 0.05
contrast = 1.2
colour_gain = [1.0, 0.9, { min = 1.0, max = 1.1 }]

[policy]
matrix = [[1.2, 0.1, 0.0], [0.0, 0.8, 0.0], [0.0, 0.0, 1.0]]
bias = [0.01, 0.0, -0.02]

[dynamics]
object_mass = 2.0
object_friction = { min = 0.5, max = 0.7 }
joint_damping = 3
actuator_gain = 0.8
delay = { min = 1, max = 2 }
"#;

    fn parse_err(text: &str) -> CsaError {
        ShiftSpec::from_toml_str(text).expect_err("spec should be rejected")
    }

    #[test]
    fn with_value_sets_one_magnitude_and_revalidates() {
        let spec = ShiftSpec::from_toml_str(FULL).unwrap();
        let set = spec.with_value("dynamics.actuator_gain", 0.95).unwrap();
        let d = set.dynamics.as_ref().unwrap();
        assert_eq!(d.actuator_gain, Some(Magnitude::Value(0.95)));
        assert_eq!(d.object_mass, spec.dynamics.as_ref().unwrap().object_mass);
        assert_eq!(set.observation, spec.observation);
        // A range becomes the one value; a missing factor table is created.
        let fixed = spec.with_value("observation.pixel.dy", 4.0).unwrap();
        assert_eq!(
            fixed.observation.unwrap().pixel.unwrap().dy,
            Some(Magnitude::Value(4.0))
        );
        let only_obs = ShiftSpec::from_toml_str("[observation.pixel]\ndx = 1.0\n").unwrap();
        let added = only_obs.with_value("dynamics.joint_damping", 2.0).unwrap();
        assert!(added.mask().contains(Factor::Dynamics));
        let delay = spec.with_value("dynamics.delay", 3.0).unwrap();
        assert_eq!(delay.dynamics.unwrap().delay, Some(StepMagnitude::Value(3)));
    }

    #[test]
    fn a_rotation_about_z_is_a_policy_matrix_and_a_swept_one_replaces_the_matrix() {
        let spec = ShiftSpec::from_toml_str("[policy]\nrotation_z_deg = 90.0\n").unwrap();
        let remap = spec
            .sample(&mut ChaCha8Rng::seed_from_u64(0))
            .unwrap()
            .policy
            .unwrap();
        // +x turns into +y, +y into -x, z stays.
        let expected = DMatrix::from_row_slice(3, 3, &[0., -1., 0., 1., 0., 0., 0., 0., 1.]);
        assert!((remap.a - expected).abs().max() < 1e-15);
        assert_eq!(remap.b, DVector::zeros(3));
        let both = ShiftSpec::from_toml_str(
            "[policy]\nrotation_z_deg = 90.0\nmatrix = [[1.0, 0.0], [0.0, 1.0]]\n",
        )
        .unwrap_err();
        assert_eq!(both.field(), Some("policy.matrix"));
        let bias = ShiftSpec::from_toml_str("[policy]\nrotation_z_deg = 9.0\nbias = [0.0]\n");
        assert_eq!(bias.unwrap_err().field(), Some("policy.bias"));
        let full = ShiftSpec::from_toml_str(FULL).unwrap();
        assert!(full.policy.as_ref().unwrap().matrix.is_some());
        let turned = full.with_value("policy.rotation_z_deg", 45.0).unwrap();
        let p = turned.policy.as_ref().unwrap();
        assert_eq!(p.rotation_z_deg, Some(Magnitude::Value(45.0)));
        assert!(p.matrix.is_none() && p.scale.is_none());
        assert_eq!(p.bias, full.policy.as_ref().unwrap().bias);
        let err = full
            .with_value("policy.rotation_z_deg", f64::NAN)
            .unwrap_err();
        assert_eq!(err.field(), Some("policy.rotation_z_deg"));
    }

    #[test]
    fn with_value_names_the_field_it_refuses() {
        let spec = ShiftSpec::from_toml_str(FULL).unwrap();
        for (path, value, expect) in [
            ("dynamics.actuator_gainn", 0.9, "dynamics.actuator_gainn"),
            ("dynamic.actuator_gain", 0.9, "dynamic"),
            ("dynamics", 0.9, "dynamics"),
            ("policy.matrix", 1.0, "policy.matrix"),
            ("dynamics.actuator_gain", -1.0, "dynamics.actuator_gain"),
            ("dynamics.delay", 1.5, "dynamics.delay"),
        ] {
            let err = spec.with_value(path, value).unwrap_err();
            assert_eq!(err.field(), Some(expect), "{path}={value}: {err}");
        }
    }

    #[test]
    fn full_spec_parses_and_round_trips() {
        let spec = ShiftSpec::from_toml_str(FULL).unwrap();
        assert_eq!(spec.mask(), Mask::ALL);
        let again = ShiftSpec::from_toml_str(&spec.to_toml_string().unwrap()).unwrap();
        assert_eq!(again, spec);
        assert_eq!(
            spec.dynamics.as_ref().unwrap().joint_damping,
            Some(Magnitude::Value(3.0))
        );
    }

    #[test]
    fn sampling_is_seeded_and_within_ranges() {
        let spec = ShiftSpec::from_toml_str(FULL).unwrap();
        let a = spec.sample(&mut ChaCha8Rng::seed_from_u64(7)).unwrap();
        let b = spec.sample(&mut ChaCha8Rng::seed_from_u64(7)).unwrap();
        assert_eq!(a, b);
        let obs = a.observation.as_ref().unwrap();
        assert_eq!(obs.pixel[0], 6.5);
        assert!((-3.0..=-2.0).contains(&obs.pixel[1]));
        let dynamics = a.dynamics.as_ref().unwrap();
        assert!((0.5..=0.7).contains(&dynamics.object_friction));
        assert!((1..=2).contains(&dynamics.delay));
        let remap = a.policy.as_ref().unwrap();
        assert_eq!(remap.a[(0, 1)], 0.1);
        assert_eq!(remap.b[2], -0.02);
        let seeds: Vec<f64> = (0..20)
            .map(|s| {
                spec.sample(&mut ChaCha8Rng::seed_from_u64(s))
                    .unwrap()
                    .observation
                    .unwrap()
                    .pixel[1]
            })
            .collect();
        assert!(
            seeds.iter().any(|v| *v != seeds[0]),
            "ranges must vary by seed"
        );
    }

    #[test]
    fn masked_switches_factors_off() {
        let spec = ShiftSpec::from_toml_str(FULL).unwrap();
        let resolved = spec.sample(&mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        let only_dyn = resolved.masked(Mask::DYNAMICS);
        assert_eq!(only_dyn.mask(), Mask::DYNAMICS);
        assert_eq!(only_dyn.dynamics, resolved.dynamics);
    }

    #[test]
    fn scale_only_policy_is_diagonal() {
        let spec = ShiftSpec::from_toml_str("[policy]\nscale = [2.0, -0.5]\n").unwrap();
        let remap = spec
            .sample(&mut ChaCha8Rng::seed_from_u64(0))
            .unwrap()
            .policy
            .unwrap();
        assert_eq!(
            remap.a,
            DMatrix::from_diagonal(&DVector::from_vec(vec![2.0, -0.5]))
        );
        assert_eq!(remap.b, DVector::zeros(2));
    }

    // One test per error variant, each asserting the field it names.

    #[test]
    fn error_toml_syntax() {
        match parse_err("[dynamics\nobject_mass = 2") {
            CsaError::Toml { reason } => assert!(!reason.is_empty()),
            other => panic!("expected Toml, got {other:?}"),
        }
    }

    #[test]
    fn error_toml_wrong_type() {
        match parse_err("[dynamics]\ndelay = 1.5\n") {
            CsaError::Toml { reason } => assert!(reason.contains("integer"), "{reason}"),
            other => panic!("expected Toml, got {other:?}"),
        }
    }

    #[test]
    fn error_unknown_factor() {
        let err = parse_err("[camera]\nfovy = 40\n");
        assert!(matches!(err, CsaError::UnknownFactor { .. }), "{err:?}");
        assert_eq!(err.field(), Some("camera"));
    }

    #[test]
    fn error_unknown_field_names_full_path() {
        let err = parse_err("[observation.pixel]\ndx = 1\ndz = 2\n");
        assert!(matches!(err, CsaError::UnknownField { .. }), "{err:?}");
        assert_eq!(err.field(), Some("observation.pixel.dz"));
        let err = parse_err("[observation.blur]\nsigma = 1\n");
        assert_eq!(err.field(), Some("observation.blur"));
        let err = parse_err("[policy]\nbias = [0.0, { min = 0.0, mx = 1.0 }]\n");
        assert_eq!(err.field(), Some("policy.bias[1].mx"));
    }

    #[test]
    fn error_empty_factor() {
        let err = parse_err("[dynamics]\n");
        assert!(matches!(err, CsaError::EmptyFactor { .. }), "{err:?}");
        assert_eq!(err.field(), Some("dynamics"));
        assert_eq!(
            parse_err("[observation.pixel]\n").field(),
            Some("observation.pixel")
        );
    }

    #[test]
    fn error_non_finite() {
        let err = parse_err("[observation.pixel]\ndx = nan\n");
        assert!(matches!(err, CsaError::NonFinite { .. }), "{err:?}");
        assert_eq!(err.field(), Some("observation.pixel.dx"));
    }

    #[test]
    fn error_non_positive_multiplier() {
        let err = parse_err("[dynamics]\nobject_mass = { min = 0.0, max = 2.0 }\n");
        assert!(matches!(err, CsaError::NonPositive { .. }), "{err:?}");
        assert_eq!(err.field(), Some("dynamics.object_mass"));
        let err = parse_err("[observation.appearance]\ncolour_gain = [1.0, -1.0]\n");
        assert_eq!(err.field(), Some("observation.appearance.colour_gain[1]"));
    }

    #[test]
    fn error_invalid_range() {
        let err = parse_err("[dynamics]\nobject_friction = { min = 2.0, max = 1.0 }\n");
        assert!(matches!(err, CsaError::InvalidRange { .. }), "{err:?}");
        assert_eq!(err.field(), Some("dynamics.object_friction"));
    }

    #[test]
    fn error_negative_delay() {
        let err = parse_err("[dynamics]\ndelay = -1\n");
        assert!(
            matches!(err, CsaError::NegativeDelay { value: -1, .. }),
            "{err:?}"
        );
        assert_eq!(err.field(), Some("dynamics.delay"));
    }

    #[test]
    fn error_dimension_mismatch() {
        let err = parse_err("[policy]\nscale = [1.0, 2.0]\nbias = [0.0]\n");
        assert!(matches!(
            err,
            CsaError::DimensionMismatch {
                expected: 2,
                found: 1,
                ..
            }
        ));
        assert_eq!(err.field(), Some("policy.bias"));
        let err = parse_err("[policy]\nmatrix = [[1.0, 0.0], [0.0]]\n");
        assert_eq!(err.field(), Some("policy.matrix[1]"));
    }

    #[test]
    fn error_conflicting_fields() {
        let err = parse_err("[policy]\nscale = [1.0]\nmatrix = [[1.0]]\n");
        assert!(matches!(err, CsaError::ConflictingFields { .. }), "{err:?}");
        assert_eq!(err.field(), Some("policy.matrix"));
    }

    #[test]
    fn error_not_invertible() {
        let err = parse_err("[policy]\nmatrix = [[1.0, 2.0], [2.0, 4.0]]\n");
        assert!(matches!(err, CsaError::NotInvertible { .. }), "{err:?}");
        assert_eq!(err.field(), Some("policy.matrix"));
        let err = parse_err("[policy]\nscale = [1.0, { min = -0.5, max = 0.5 }]\n");
        assert_eq!(err.field(), Some("policy.scale[1]"));
    }

    #[test]
    fn error_invalid_field() {
        let err = parse_err("[observation.appearance]\ncolour_gain = []\n");
        assert!(matches!(err, CsaError::InvalidField { .. }), "{err:?}");
        assert_eq!(err.field(), Some("observation.appearance.colour_gain"));
    }

    #[test]
    fn an_actuator_dead_zone_is_drawn_after_the_remap_and_masked_with_the_policy() {
        let spec = ShiftSpec::from_toml_str(
            "[policy]\ndeadzone = [0.2, { min = 0.1, max = 0.3 }, 0.0]\n\
             saturation = [0.9, 0.9, 0.9]\n[dynamics]\nactuator_gain = 0.97\n",
        )
        .unwrap();
        assert_eq!(spec.policy.as_ref().unwrap().dim(), 3);
        let resolved = spec.sample(&mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        let actuator = resolved.actuator.clone().unwrap();
        assert_eq!(actuator.deadzone[0], 0.2);
        assert!((0.1..=0.3).contains(&actuator.deadzone[1]));
        assert_eq!(actuator.saturation, vec![0.9; 3]);
        // The remap of a dead zone alone is the identity on its entries.
        assert_eq!(resolved.policy.as_ref().unwrap(), &PolicyRemap::identity(3));
        assert!(resolved.masked(Mask::DYNAMICS).actuator.is_none());
        assert!(resolved.masked(Mask::POLICY).actuator.is_some());
        // A spec without them draws what it drew before they existed: no actuator, and the
        // dynamics draws unmoved.
        let plain = ShiftSpec::from_toml_str(FULL).unwrap();
        assert!(
            plain
                .sample(&mut ChaCha8Rng::seed_from_u64(3))
                .unwrap()
                .actuator
                .is_none()
        );
        // A sweep sets every entry of the list.
        let swept = spec.with_value("policy.deadzone", 0.15).unwrap();
        let list = swept.policy.unwrap().deadzone.unwrap();
        assert_eq!(list, vec![Magnitude::Value(0.15); 3]);
    }

    #[test]
    fn a_dead_zone_or_saturation_outside_the_command_range_is_refused_by_field() {
        for (text, field) in [
            (
                "[policy]\ndeadzone = [1.0, 0.1, 0.1]\n",
                "policy.deadzone[0]",
            ),
            (
                "[policy]\ndeadzone = [0.1, -0.1, 0.1]\n",
                "policy.deadzone[1]",
            ),
            (
                "[policy]\nsaturation = [0.5, 0.0]\n",
                "policy.saturation[1]",
            ),
            (
                "[policy]\ndeadzone = [0.3, 0.3]\nsaturation = [0.5, 0.2]\n",
                "policy.saturation[1]",
            ),
            (
                "[policy]\nscale = [1.0, 1.0, 1.0]\ndeadzone = [0.1]\n",
                "policy.deadzone",
            ),
        ] {
            let err = parse_err(text);
            assert_eq!(err.field(), Some(field), "{text}: {err}");
        }
    }

    #[test]
    fn a_camera_shift_is_drawn_last_masked_as_its_family_and_refused_when_empty_or_turned_away() {
        let spec = ShiftSpec::from_toml_str(
            "[observation.pixel]\ndx = 6.0\n[observation.extrinsic]\nx = 0.03\n\
             roll_deg = { min = 4.0, max = 8.0 }\n[dynamics]\nactuator_gain = 0.97\n",
        )
        .unwrap();
        assert!(spec.shifts(Factor::Extrinsic) && spec.shifts(Factor::Pixel));
        let resolved = spec.sample(&mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        let e = resolved.observation.as_ref().unwrap().extrinsic.unwrap();
        assert_eq!(e.translation, [0.03, 0.0, 0.0]);
        assert!((4.0..=8.0).contains(&e.rotation_deg[2]) && e.rotation_deg[..2] == [0.0; 2]);
        // The pixel family keeps its shift and drops the camera's, and the other way round.
        let pixel = resolved.masked(Factor::Pixel.mask());
        assert!(pixel.observation.as_ref().unwrap().extrinsic.is_none());
        let camera = resolved.masked(Factor::Extrinsic.mask());
        assert_eq!(camera.observation.as_ref().unwrap().pixel, [0.0; 2]);
        assert_eq!(camera.observation.unwrap().extrinsic, Some(e));
        // A roll alone turns the camera's axes about its optical axis (z, backwards).
        let roll = ResolvedExtrinsic {
            translation: [0.0; 3],
            rotation_deg: [0.0, 0.0, 90.0],
        };
        let r = roll.local_rotation();
        assert!((r[2][2] - 1.0).abs() < 1e-12 && r[0][0].abs() < 1e-12);
        // Drawn last: the pixel shift draws what it drew without a camera shift.
        let without =
            ShiftSpec::from_toml_str("[observation.pixel]\ndx = { min = 1.0, max = 9.0 }\n")
                .unwrap();
        let mut with = without.clone();
        with.observation.as_mut().unwrap().extrinsic = Some(ExtrinsicShift {
            z: Some(Magnitude::Value(0.01)),
            ..ExtrinsicShift::default()
        });
        let draw = |s: &ShiftSpec| {
            s.sample(&mut ChaCha8Rng::seed_from_u64(9))
                .unwrap()
                .observation
                .unwrap()
                .pixel
        };
        assert_eq!(draw(&without), draw(&with));
        for (text, field) in [
            ("[observation.extrinsic]\n", "observation.extrinsic"),
            (
                "[observation.extrinsic]\npan_deg = 60.0\n",
                "observation.extrinsic.pan_deg",
            ),
            (
                "[observation.extrinsic]\ntilt_deg = { min = -50.0, max = 0.0 }\n",
                "observation.extrinsic.tilt_deg",
            ),
            (
                "[observation.extrinsic]\nyaw = 3.0\n",
                "observation.extrinsic.yaw",
            ),
        ] {
            let err = parse_err(text);
            assert_eq!(err.field(), Some(field), "{text}: {err}");
        }
        // A sweep sets one of its scalars.
        let swept = spec
            .with_value("observation.extrinsic.roll_deg", 2.0)
            .unwrap();
        assert_eq!(
            swept.observation.unwrap().extrinsic.unwrap().roll_deg,
            Some(Magnitude::Value(2.0))
        );
    }
}
