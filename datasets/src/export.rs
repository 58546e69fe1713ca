//! Exports of a finalized dataset, one file per episode: BeyondMimic npz (Isaac Lab joint and
//! body order, body linear velocities at the centres of mass as Isaac Lab's `body_lin_vel_w`), mjlab npz (the dataset's Unitree SDK order, with the objects and the names),
//! LAFAN1-style CSV (36 columns: root xyz, root quaternion xyzw, 29 joints; 30 fps).

use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;

use crate::frames;
use crate::lerobot::{Dataset, RobotInfo};
use crate::npz::{self, Array};

/// An export format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// BeyondMimic (whole_body_tracking) motion npz.
    BeyondMimic,
    /// mjlab motion npz.
    Mjlab,
    /// LAFAN1 G1 retarget CSV.
    LafanCsv,
}

impl Format {
    /// Parses a `--format` value.
    pub fn parse(s: &str) -> Result<Format, String> {
        match s {
            "beyondmimic" => Ok(Format::BeyondMimic),
            "mjlab" => Ok(Format::Mjlab),
            "lafan-csv" => Ok(Format::LafanCsv),
            _ => Err(format!(
                "--format {s:?}: expected beyondmimic, mjlab or lafan-csv"
            )),
        }
    }
}

/// The LAFAN1 CSV frame rate.
pub const LAFAN_FPS: f64 = 30.0;

/// One episode's frames, gathered from its batches.
struct Frames {
    n: usize,
    root_pos: Vec<f64>,
    root_quat: Vec<f64>,
    joint_pos: Vec<f64>,
    joint_vel: Vec<f64>,
    body: [Vec<f64>; 4],
    objects: [Vec<Vec<f64>>; 2],
}

fn gather(batches: &[RecordBatch], robot: &RobotInfo) -> Result<Frames, String> {
    let cat = |name: &str| -> Result<Vec<f64>, String> {
        let mut v = Vec::new();
        for b in batches {
            v.extend(frames::f64_column(b, name)?.0);
        }
        Ok(v)
    };
    let objs = |name: &str| -> Result<Vec<Vec<f64>>, String> {
        let mut v = Vec::new();
        for b in batches {
            v.extend(frames::object_column(b, name)?);
        }
        Ok(v)
    };
    let n: usize = batches.iter().map(|b| b.num_rows()).sum();
    let f = Frames {
        n,
        root_pos: cat("root_pos_w")?,
        root_quat: cat("root_quat_w")?,
        joint_pos: cat("joint_pos")?,
        joint_vel: cat("joint_vel")?,
        body: [
            cat("body_pos_w")?,
            cat("body_quat_w")?,
            cat("body_lin_vel_w")?,
            cat("body_ang_vel_w")?,
        ],
        objects: [objs("object_pos_w")?, objs("object_quat_w")?],
    };
    // The widths the writers index by: a file that disagrees is refused, not read past.
    let (nj, nb) = (robot.joint_names.len(), robot.body_names.len());
    for (name, len, width) in [
        ("root_pos_w", f.root_pos.len(), 3),
        ("root_quat_w", f.root_quat.len(), 4),
        ("joint_pos", f.joint_pos.len(), nj),
        ("joint_vel", f.joint_vel.len(), nj),
        ("body_pos_w", f.body[0].len(), 3 * nb),
        ("body_quat_w", f.body[1].len(), 4 * nb),
        ("body_lin_vel_w", f.body[2].len(), 3 * nb),
        ("body_ang_vel_w", f.body[3].len(), 3 * nb),
    ] {
        if len != n * width {
            return Err(format!(
                "{name} holds {len} values for {n} frames, not {width} per frame (meta/robot.json)"
            ));
        }
    }
    Ok(f)
}

/// Rows of `v` (width `w`) with their columns picked in `order` groups of `k` values.
fn permute(v: &[f64], groups: usize, k: usize, order: &[usize]) -> Vec<f64> {
    v.chunks_exact(groups * k)
        .flat_map(|row| {
            order
                .iter()
                .flat_map(move |&g| row[g * k..g * k + k].iter().copied())
        })
        .collect()
}

fn position(names: &[String], name: &str, what: &str) -> Result<usize, String> {
    names
        .iter()
        .position(|n| n == name)
        .ok_or_else(|| format!("the dataset's robot has no {what} {name}"))
}

/// Joint and body permutations from the dataset's order to Isaac Lab's.
fn isaac_orders(robot: &RobotInfo) -> Result<(Vec<usize>, Vec<usize>), String> {
    let joints = robots::g1::ISAAC_JOINT_ORDER
        .iter()
        .map(|n| position(&robot.joint_names, n, "joint"))
        .collect::<Result<Vec<_>, _>>()?;
    let root = robot
        .body_names
        .first()
        .cloned()
        .ok_or("the dataset's robot has no bodies")?;
    let mut bodies = vec![0];
    for &j in &joints {
        let child = robot
            .joint_child_body
            .get(j)
            .ok_or("the robot sidecar lacks joint_child_body")?;
        bodies.push(position(&robot.body_names, child, "body")?);
    }
    if bodies.len() != robot.body_names.len() {
        return Err(format!(
            "Isaac Lab's order has {} bodies ({root} and one per joint), the dataset {}",
            bodies.len(),
            robot.body_names.len()
        ));
    }
    Ok((joints, bodies))
}

/// SHA-256 (hex) of the built-in G1 model files, as `meta/robot.json` records it.
pub fn builtin_model_sha256() -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(robots::g1::URDF.as_bytes());
    h.update(robots::g1::SIDE.as_bytes());
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// Per dataset body (in `meta/robot.json` order), its centre of mass in the body frame: the
/// built-in model's link inertials, fixed children merged in (as Isaac Lab's importer and
/// Pinocchio merge them). Refused for a dataset of another robot model.
fn body_coms(robot: &RobotInfo) -> Result<Vec<[f64; 3]>, String> {
    if robot.model_sha256 != builtin_model_sha256() {
        return Err(format!(
            "meta/robot.json: model_sha256 {} is not this build's G1 model ({}): the \
             BeyondMimic export needs the model's link inertials",
            robot.model_sha256,
            builtin_model_sha256()
        ));
    }
    let model = robots::g1::model();
    robot
        .body_names
        .iter()
        .map(|name| {
            let b = position(&model.body_name, name, "body")?;
            let c = model.body_inertia[b].com;
            Ok([c[0], c[1], c[2]])
        })
        .collect()
}

/// Isaac Lab's `body_lin_vel_w`: the world velocity of each body's centre of mass,
/// `v_origin + ω × (R c)`, from the stored link-origin velocities, orientations (wxyz) and
/// angular velocities of `n` frames of `coms.len()` bodies.
fn com_velocities(lin: &[f64], quat: &[f64], ang: &[f64], coms: &[[f64; 3]]) -> Vec<f64> {
    let nb = coms.len();
    let mut out = Vec::with_capacity(lin.len());
    for (i, v) in lin.chunks_exact(3).enumerate() {
        let (q, w, c) = (
            &quat[4 * i..4 * i + 4],
            &ang[3 * i..3 * i + 3],
            coms[i % nb],
        );
        let r = rotate([q[0], q[1], q[2], q[3]], c);
        out.extend([
            v[0] + w[1] * r[2] - w[2] * r[1],
            v[1] + w[2] * r[0] - w[0] * r[2],
            v[2] + w[0] * r[1] - w[1] * r[0],
        ]);
    }
    out
}

/// `p` rotated by the unit quaternion `q` (wxyz).
fn rotate(q: [f64; 4], p: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q;
    // p + 2 w (u × p) + 2 u × (u × p), u the vector part.
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let u = [x, y, z];
    let t = cross(u, p).map(|c| 2.0 * c);
    let ut = cross(u, t);
    [
        p[0] + w * t[0] + ut[0],
        p[1] + w * t[1] + ut[1],
        p[2] + w * t[2] + ut[2],
    ]
}

fn slerp(a: [f64; 4], b: [f64; 4], s: f64) -> [f64; 4] {
    let mut dot: f64 = (0..4).map(|i| a[i] * b[i]).sum();
    let b = if dot < 0.0 {
        dot = -dot;
        b.map(|x| -x)
    } else {
        b
    };
    let (wa, wb) = if dot > 0.9995 {
        (1.0 - s, s)
    } else {
        let th = dot.clamp(-1.0, 1.0).acos();
        ((th * (1.0 - s)).sin() / th.sin(), (th * s).sin() / th.sin())
    };
    let q: [f64; 4] = std::array::from_fn(|i| wa * a[i] + wb * b[i]);
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    q.map(|x| x / n)
}

/// The LAFAN1 CSV text of one episode: frames at [`LAFAN_FPS`], interpolated from the
/// dataset's (linear for positions and joints, slerp for the root orientation).
fn lafan_csv(f: &Frames, fps: f64) -> String {
    let mut s = String::new();
    if f.n == 0 {
        return s;
    }
    let nj = f.joint_pos.len() / f.n;
    let end = (f.n - 1) as f64 / fps;
    let count = (end * LAFAN_FPS + 1e-9).floor() as usize + 1;
    for j in 0..count {
        let t = j as f64 / LAFAN_FPS;
        let x = t * fps;
        let i0 = (x.floor() as usize).min(f.n - 1);
        let i1 = (i0 + 1).min(f.n - 1);
        let a = x - i0 as f64;
        let lerp = |v: &[f64], w: usize, k: usize| v[i0 * w + k] * (1.0 - a) + v[i1 * w + k] * a;
        let quat = |i: usize| -> [f64; 4] { std::array::from_fn(|k| f.root_quat[4 * i + k]) };
        let [qw, qx, qy, qz] = slerp(quat(i0), quat(i1), a);
        let mut row: Vec<f64> = (0..3).map(|k| lerp(&f.root_pos, 3, k)).collect();
        row.extend([qx, qy, qz, qw]);
        row.extend((0..nj).map(|k| lerp(&f.joint_pos, nj, k)));
        let line: Vec<String> = row.iter().map(|v| format!("{v:.9}")).collect();
        s.push_str(&line.join(","));
        s.push('\n');
    }
    s
}

/// Writes every episode of the dataset at `dir` to `out` in `format`; returns the files.
pub fn export(dir: &Path, format: Format, out: &Path) -> Result<Vec<PathBuf>, String> {
    let ds = Dataset::open(dir)?;
    let Some(robot) = ds.robot.clone() else {
        return Ok(Vec::new()); // no episode, nothing to export
    };
    let (nj, nb) = (robot.joint_names.len(), robot.body_names.len());
    let coms = match format {
        Format::BeyondMimic => Some(body_coms(&robot)?),
        _ => None,
    };
    let (isaac_j, isaac_b) = match format {
        Format::BeyondMimic => isaac_orders(&robot)?,
        _ => ((0..nj).collect(), (0..nb).collect()),
    };
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mut files = Vec::new();
    ds.each_episode(|e, batches| {
        let (m, p) = &ds.episodes[e];
        let f = gather(&batches, &robot)?;
        let stem = format!(
            "{:06}_{}_{}_{}",
            p.episode_index, m.scene, m.variation, m.goal
        );
        let (path, bytes) = match format {
            Format::LafanCsv => (
                out.join(format!("{stem}.csv")),
                lafan_csv(&f, robot.fps).into_bytes(),
            ),
            Format::BeyondMimic | Format::Mjlab => {
                let n = f.n;
                let names = |order: &[usize], all: &[String]| {
                    Array::Str(order.iter().map(|&i| all[i].clone()).collect())
                };
                let mut arrays: Vec<(&str, Array)> = vec![
                    ("fps", Array::I64(vec![1], vec![robot.fps.round() as i64])),
                    (
                        "joint_pos",
                        Array::F64(vec![n, nj], permute(&f.joint_pos, nj, 1, &isaac_j)),
                    ),
                    (
                        "joint_vel",
                        Array::F64(vec![n, nj], permute(&f.joint_vel, nj, 1, &isaac_j)),
                    ),
                ];
                // BeyondMimic tracks Isaac Lab's body_lin_vel_w, the centre of mass's.
                let com_vel = coms
                    .as_ref()
                    .map(|c| com_velocities(&f.body[2], &f.body[1], &f.body[3], c));
                for (key, (v, k)) in [
                    "body_pos_w",
                    "body_quat_w",
                    "body_lin_vel_w",
                    "body_ang_vel_w",
                ]
                .into_iter()
                .zip([
                    (&f.body[0], 3),
                    (&f.body[1], 4),
                    (com_vel.as_ref().unwrap_or(&f.body[2]), 3),
                    (&f.body[3], 3),
                ]) {
                    arrays.push((key, Array::F64(vec![n, nb, k], permute(v, nb, k, &isaac_b))));
                }
                arrays.push(("joint_names", names(&isaac_j, &robot.joint_names)));
                arrays.push(("body_names", names(&isaac_b, &robot.body_names)));
                if format == Format::Mjlab {
                    let no = m.objects.len();
                    for (key, (v, k)) in ["object_pos_w", "object_quat_w"]
                        .into_iter()
                        .zip([(&f.objects[0], 3), (&f.objects[1], 4)])
                    {
                        let flat: Vec<f64> = v.iter().flatten().copied().collect();
                        if flat.len() != n * no * k {
                            return Err(format!(
                                "episode {}: {key} holds {} values, not {n} frames × {no} objects × {k}",
                                p.episode_index,
                                flat.len()
                            ));
                        }
                        arrays.push((key, Array::F64(vec![n, no, k], flat)));
                    }
                    arrays.push(("object_names", Array::Str(m.objects.clone())));
                }
                (out.join(format!("{stem}.npz")), npz::archive(&arrays)?)
            }
        };
        crate::io::write_atomic(&path, &bytes)?;
        files.push(path);
        Ok(())
    })?;
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn permute_picks_groups_per_row() {
        // Two rows of three groups of two.
        let v = [
            1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0,
        ];
        assert_eq!(
            permute(&v, 3, 2, &[2, 0, 1]),
            vec![
                5.0, 6.0, 1.0, 2.0, 3.0, 4.0, 11.0, 12.0, 7.0, 8.0, 9.0, 10.0
            ]
        );
    }

    #[test]
    fn a_spinning_body_moves_its_centre_of_mass_and_not_its_origin() {
        // Body turned 90° about z, spinning at 2 rad/s about z, origin at rest, COM at 0.1 m
        // along its x axis: the COM sits at +y in the world and moves at 0.2 m/s along -x.
        let h = std::f64::consts::FRAC_PI_4;
        let q = [h.cos(), 0.0, 0.0, h.sin()];
        let r = rotate(q, [0.1, 0.0, 0.0]);
        assert!((r[0]).abs() < 1e-15 && (r[1] - 0.1).abs() < 1e-15 && r[2] == 0.0);
        let v = com_velocities(&[0.0; 3], &q, &[0.0, 0.0, 2.0], &[[0.1, 0.0, 0.0]]);
        assert!(
            (v[0] + 0.2).abs() < 1e-15 && v[1].abs() < 1e-15 && v[2] == 0.0,
            "{v:?}"
        );
        // A body whose COM is its origin keeps the origin's velocity.
        let v = com_velocities(&[1.0, 2.0, 3.0], &q, &[0.0, 0.0, 2.0], &[[0.0; 3]]);
        assert_eq!(v, vec![1.0, 2.0, 3.0]);
    }

    #[test]
    fn slerp_halfway_about_z_is_half_the_angle() {
        let a = [1.0, 0.0, 0.0, 0.0];
        let h = std::f64::consts::FRAC_PI_4; // 90° about z
        let b = [h.cos(), 0.0, 0.0, h.sin()];
        let m = slerp(a, b, 0.5);
        let q = std::f64::consts::FRAC_PI_8;
        assert!((m[0] - q.cos()).abs() < 1e-12 && (m[3] - q.sin()).abs() < 1e-12);
        // The short way round: -b is the same rotation.
        let m2 = slerp(a, b.map(|x| -x), 0.5);
        assert!((m2[0] - m[0]).abs() < 1e-12 && (m2[3] - m[3]).abs() < 1e-12);
    }
}
