//! `motiondisco robot fk`: a configuration file in, the world pose of every link out.

use robots::{CenterOfMass, Data, Model};
use serde::Deserialize;
use serde_json::{Map, Value, json};

/// The configuration file: `{"base_pos": [3], "base_quat_wxyz": [4], "joint_pos": {name: rad}}`.
/// The base defaults to the origin with identity orientation; joints not listed are at zero.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigFile {
    #[serde(default)]
    base_pos: Option<Vec<f64>>,
    #[serde(default)]
    base_quat_wxyz: Option<Vec<f64>>,
    #[serde(default)]
    joint_pos: serde_json::Map<String, Value>,
}

/// A configuration read from a file, with what the reader had to assume or noticed.
pub struct Configuration {
    /// `q` in the model's layout.
    pub q: Vec<f64>,
    /// Notes for stderr: defaulted joints, joints outside their limits.
    pub notes: Vec<String>,
}

/// Parses a configuration file's text for `model`; the error names the field at fault.
pub fn parse_configuration(model: &Model, text: &str) -> Result<Configuration, String> {
    let file: ConfigFile = serde_json::from_str(text).map_err(|e| e.to_string())?;
    let mut q = robots::config::neutral(model);
    let mut notes = Vec::new();
    if let Some(p) = &file.base_pos {
        if p.len() != 3 || !p.iter().all(|x| x.is_finite()) {
            return Err(format!("base_pos must be 3 finite numbers, got {p:?}"));
        }
        q[..3].copy_from_slice(p);
    }
    if let Some(w) = &file.base_quat_wxyz {
        if w.len() != 4 || !w.iter().all(|x| x.is_finite()) {
            return Err(format!(
                "base_quat_wxyz must be 4 finite numbers (w, x, y, z), got {w:?}"
            ));
        }
        let n = w.iter().map(|x| x * x).sum::<f64>().sqrt();
        // A norm far from 1 is a wrong order or a wrong field, not rounding: refuse it.
        if (n - 1.0).abs() > 1e-3 {
            return Err(format!(
                "base_quat_wxyz has norm {n:.6}; give a unit quaternion (w, x, y, z)"
            ));
        }
        for (k, x) in w.iter().enumerate() {
            q[3 + k] = x / n;
        }
    }
    let mut outside = Vec::new();
    for (name, value) in &file.joint_pos {
        let Some(j) = model.joint_id(name) else {
            return Err(format!(
                "joint_pos: `{name}` is not a joint of {} (joints: {}, ...)",
                model.name,
                model.joint_names[..3].join(", ")
            ));
        };
        let Some(x) = value.as_f64().filter(|x| x.is_finite()) else {
            return Err(format!(
                "joint_pos.{name} must be a finite number of radians (metres for prismatic joints), got {value}"
            ));
        };
        if x < model.lower[j] || x > model.upper[j] {
            outside.push(format!(
                "{name} = {x} (limits [{}, {}])",
                model.lower[j], model.upper[j]
            ));
        }
        q[model.idx_q(j)] = x;
    }
    let missing = model.njoints() - file.joint_pos.len();
    if missing > 0 {
        notes.push(format!(
            "{missing} of {} joints not given in joint_pos; they are at 0",
            model.njoints()
        ));
    }
    if !outside.is_empty() {
        notes.push(format!("outside the joint limits: {}", outside.join(", ")));
    }
    Ok(Configuration { q, notes })
}

/// World pose of every link as `[x, y, z]` and a unit quaternion `[w, x, y, z]` with w ≥ 0.
pub fn link_poses(model: &Model, q: &[f64]) -> Vec<(String, [f64; 3], [f64; 4])> {
    let mut data = Data::new(model);
    robots::forward_kinematics(model, &mut data, q);
    model
        .frames
        .iter()
        .enumerate()
        .map(|(f, frame)| {
            let pose = data.frame(f);
            let c = pose.quaternion().into_inner();
            let s = if c.w < 0.0 { -1.0 } else { 1.0 };
            (
                frame.name.clone(),
                [pose.trans.x, pose.trans.y, pose.trans.z],
                [s * c.w, s * c.i, s * c.j, s * c.k],
            )
        })
        .collect()
}

/// The `--json` report: robot name, total mass, CoM and the links in model order.
pub fn report_json(model: &Model, q: &[f64]) -> Value {
    let mut links = Map::new();
    for (name, p, w) in link_poses(model, q) {
        links.insert(name, json!({ "pos": p, "quat_wxyz": w }));
    }
    let mut data = Data::new(model);
    robots::forward_kinematics(model, &mut data, q);
    let com = robots::center_of_mass(model, &data, &mut CenterOfMass::new(model));
    json!({ "robot": model.name, "mass": model.total_mass, "com": [com.x, com.y, com.z], "links": links })
}

/// The human-readable table.
pub fn report_text(model: &Model, q: &[f64]) -> String {
    let mut out = format!(
        "{:<28} {:>9} {:>9} {:>9}   {:>8} {:>8} {:>8} {:>8}\n",
        "link", "x", "y", "z", "qw", "qx", "qy", "qz"
    );
    for (name, p, w) in link_poses(model, q) {
        out += &format!(
            "{name:<28} {:>9.5} {:>9.5} {:>9.5}   {:>8.5} {:>8.5} {:>8.5} {:>8.5}\n",
            p[0], p[1], p[2], w[0], w[1], w[2], w[3]
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_a_partial_configuration_and_notes_the_defaults() {
        let m = robots::g1::model();
        let c = parse_configuration(
            &m,
            r#"{"base_pos": [0, 0, 0.79], "joint_pos": {"left_knee_joint": 3.0}}"#,
        )
        .expect("parses");
        assert_eq!(c.q[2], 0.79);
        assert_eq!(c.q[7 + 3], 3.0);
        assert_eq!(
            c.notes,
            [
                "28 of 29 joints not given in joint_pos; they are at 0",
                "outside the joint limits: left_knee_joint = 3 (limits [-0.087267, 2.8798])"
            ]
        );
    }

    #[test]
    fn refuses_bad_fields_by_name() {
        let m = robots::g1::model();
        let e = |t: &str| parse_configuration(&m, t).err().expect("an error");
        assert_eq!(
            e(r#"{"base_quat_wxyz": [1, 1, 0, 0]}"#),
            "base_quat_wxyz has norm 1.414214; give a unit quaternion (w, x, y, z)"
        );
        assert_eq!(
            e(r#"{"base_pos": [0, 0]}"#),
            "base_pos must be 3 finite numbers, got [0.0, 0.0]"
        );
        assert!(
            e(r#"{"joint_pos": {"left_knee": 0.1}}"#)
                .starts_with("joint_pos: `left_knee` is not a joint of g1_29dof")
        );
        assert_eq!(
            e(r#"{"joint_pos": {"left_knee_joint": "0.1"}}"#),
            "joint_pos.left_knee_joint must be a finite number of radians (metres for prismatic joints), got \"0.1\""
        );
        assert!(e(r#"{"base_position": [0, 0, 0]}"#).starts_with("unknown field `base_position`"));
        assert!(e("{").contains("line 1"));
    }
}
