//! Builds a [`Model`] from a URDF and an optional side file (TOML) holding what URDF cannot say:
//! contact frames, the collision filter and the nominal posture.
//!
//! Any URDF with revolute, continuous, prismatic and fixed joints loads. Capsules may be written
//! either as urdf-rs's `<capsule>` or portably as a `<cylinder>` with a sphere of the same radius
//! on each end-cap centre; the loader fuses the latter back into one capsule. Mesh colliders are
//! skipped with a warning: the project works with primitives only.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use serde::Deserialize;

use crate::model::{
    BASE_BODY, BASE_NQ, BASE_NV, Collider, ContactFrame, Frame, Inertia, JointKind, Model, Shape,
};
use crate::spatial::{Mat3, Se3, Vec3};

/// A model file that cannot be used, with the file and the element or field at fault.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}")]
pub struct LoadError {
    /// The URDF or side file.
    pub file: String,
    /// What is wrong, naming the link, joint or field.
    pub message: String,
}

fn err(file: &str, message: impl Into<String>) -> LoadError {
    LoadError {
        file: file.to_string(),
        message: message.into(),
    }
}

/// The side file's layout (see `robots/g1/g1_29dof.toml`).
#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct SideFile {
    urdf: Option<String>,
    #[serde(default)]
    contact: Vec<ContactSpec>,
    collision: Option<CollisionSpec>,
    nominal: Option<NominalSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ContactSpec {
    name: String,
    channel: String,
    link: String,
    origin: [f64; 3],
    normal: [f64; 3],
    tangent: [f64; 3],
    half_extents: [f64; 2],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CollisionSpec {
    #[serde(default)]
    exclude: Vec<[String; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NominalSpec {
    #[serde(default)]
    joint_pos: BTreeMap<String, f64>,
}

/// Loads a model from a `.urdf` file (with `<stem>.toml` beside it when present) or from a side
/// file `.toml` whose `urdf` key names the URDF relative to it.
pub fn from_path(path: &Path) -> Result<Model, LoadError> {
    let shown = path.display().to_string();
    let read = |p: &Path| {
        std::fs::read_to_string(p)
            .map_err(|e| err(&p.display().to_string(), format!("cannot read: {e}")))
    };
    if path.extension().is_some_and(|e| e == "toml") {
        let side_text = read(path)?;
        let side: SideFile = toml::from_str(&side_text).map_err(|e| err(&shown, e.to_string()))?;
        let Some(urdf) = side.urdf.as_deref() else {
            return Err(err(
                &shown,
                "field `urdf` is missing: a side file given alone must name its URDF",
            ));
        };
        let urdf_path = path.parent().unwrap_or(Path::new(".")).join(urdf);
        let urdf_text = read(&urdf_path)?;
        return from_urdf_str(
            &urdf_text,
            &urdf_path.display().to_string(),
            Some((&side_text, &shown)),
        );
    }
    let urdf_text = read(path)?;
    let side_path = path.with_extension("toml");
    match std::fs::read_to_string(&side_path) {
        Ok(side_text) => from_urdf_str(
            &urdf_text,
            &shown,
            Some((&side_text, &side_path.display().to_string())),
        ),
        Err(_) => from_urdf_str(&urdf_text, &shown, None),
    }
}

/// Builds a model from URDF text and optional side-file text; the names are used in errors.
pub fn from_urdf_str(
    urdf: &str,
    urdf_name: &str,
    side: Option<(&str, &str)>,
) -> Result<Model, LoadError> {
    let robot = urdf_rs::read_from_string(urdf)
        .map_err(|e| err(urdf_name, format!("not a readable URDF: {e}")))?;
    let mut model = build_tree(&robot, urdf_name)?;
    let mut colliders_by_link = Vec::new();
    for link in &robot.links {
        colliders_by_link.push(link_colliders(link, urdf_name, &mut model.warnings)?);
    }
    attach_colliders(&mut model, &robot, colliders_by_link);
    let side_file = match side {
        Some((text, name)) => {
            let parsed: SideFile = toml::from_str(text).map_err(|e| err(name, e.to_string()))?;
            Some((parsed, name))
        }
        None => None,
    };
    let empty = SideFile::default();
    let (side, side_name) = match &side_file {
        Some((s, n)) => (s, *n),
        None => (&empty, ""),
    };
    apply_side(&mut model, side, side_name)?;
    model.collision_pairs = collision_pairs(&model, side, side_name)?;
    Ok(model)
}

/// The kinematic tree, frames and merged inertias.
fn build_tree(robot: &urdf_rs::Robot, file: &str) -> Result<Model, LoadError> {
    let mut link_index = HashMap::new();
    for (i, l) in robot.links.iter().enumerate() {
        if link_index.insert(l.name.as_str(), i).is_some() {
            return Err(err(file, format!("link `{}` is declared twice", l.name)));
        }
    }
    if robot.links.is_empty() {
        return Err(err(file, "the robot has no links"));
    }
    let mut joint_names = std::collections::HashSet::new();
    let mut parent_of_link: Vec<Option<usize>> = vec![None; robot.links.len()];
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
    for (ji, j) in robot.joints.iter().enumerate() {
        if !joint_names.insert(j.name.as_str()) {
            return Err(err(file, format!("joint `{}` is declared twice", j.name)));
        }
        let Some(&p) = link_index.get(j.parent.link.as_str()) else {
            return Err(err(
                file,
                format!(
                    "joint `{}`: parent link `{}` is not declared",
                    j.name, j.parent.link
                ),
            ));
        };
        let Some(&c) = link_index.get(j.child.link.as_str()) else {
            return Err(err(
                file,
                format!(
                    "joint `{}`: child link `{}` is not declared",
                    j.name, j.child.link
                ),
            ));
        };
        if parent_of_link[c].is_some() {
            return Err(err(
                file,
                format!(
                    "joint `{}`: link `{}` already has a parent joint",
                    j.name, j.child.link
                ),
            ));
        }
        if j.mimic.is_some() {
            return Err(err(
                file,
                format!("joint `{}`: mimic joints are not supported", j.name),
            ));
        }
        parent_of_link[c] = Some(ji);
        children[p].push(ji);
    }
    let roots: Vec<usize> = (0..robot.links.len())
        .filter(|&l| parent_of_link[l].is_none())
        .collect();
    let [root] = roots[..] else {
        let names: Vec<&str> = roots
            .iter()
            .map(|&l| robot.links[l].name.as_str())
            .collect();
        return Err(err(
            file,
            format!(
                "expected one root link, found {}: {}",
                names.len(),
                names.join(", ")
            ),
        ));
    };

    let mut m = Model {
        name: robot.name.clone(),
        nq: BASE_NQ,
        nv: BASE_NV,
        joint_names: Vec::new(),
        joint_kind: Vec::new(),
        joint_axis: Vec::new(),
        joint_placement: Vec::new(),
        joint_axis_unit: Vec::new(),
        joint_placement_pure_translation: Vec::new(),
        lower: Vec::new(),
        upper: Vec::new(),
        velocity_limit: Vec::new(),
        effort_limit: Vec::new(),
        body_parent: vec![usize::MAX],
        body_name: vec![robot.links[root].name.clone()],
        body_inertia: vec![Inertia::ZERO],
        frames: Vec::new(),
        colliders: Vec::new(),
        collision_pairs: Vec::new(),
        contacts: Vec::new(),
        nominal: Vec::new(),
        total_mass: 0.0,
        warnings: Vec::new(),
    };
    // Frame of every link, by link index, filled in depth-first order.
    let mut link_frame: Vec<Option<(usize, Se3)>> = vec![None; robot.links.len()];
    link_frame[root] = Some((BASE_BODY, Se3::IDENTITY));
    // Pre-order traversal with an explicit stack; children pushed reversed to keep file order.
    let mut stack: Vec<usize> = children[root].iter().rev().copied().collect();
    while let Some(ji) = stack.pop() {
        let j = &robot.joints[ji];
        let parent_link = link_index[j.parent.link.as_str()];
        let child_link = link_index[j.child.link.as_str()];
        let Some((parent_body, parent_place)) = link_frame[parent_link] else {
            return Err(err(
                file,
                format!("joint `{}` is not reachable from the root", j.name),
            ));
        };
        let origin = Se3::from_xyz_rpy(j.origin.xyz.0, j.origin.rpy.0);
        let in_body = parent_place.compose(&origin);
        let kind = match j.joint_type {
            urdf_rs::JointType::Fixed => None,
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                Some(JointKind::Revolute)
            }
            urdf_rs::JointType::Prismatic => Some(JointKind::Prismatic),
            ref other => {
                return Err(err(
                    file,
                    format!(
                        "joint `{}`: type {other:?} is not supported (revolute, continuous, prismatic or fixed)",
                        j.name
                    ),
                ));
            }
        };
        match kind {
            None => link_frame[child_link] = Some((parent_body, in_body)),
            Some(kind) => {
                let axis = Vec3::from(j.axis.xyz.0);
                let n = axis.norm();
                if !(n.is_finite() && n > 1e-12) {
                    return Err(err(
                        file,
                        format!("joint `{}`: axis must be a non-zero vector", j.name),
                    ));
                }
                let (mut lo, mut hi) = (j.limit.lower, j.limit.upper);
                if j.joint_type == urdf_rs::JointType::Continuous {
                    (lo, hi) = (f64::NEG_INFINITY, f64::INFINITY);
                } else if lo.is_nan() || hi.is_nan() || lo > hi {
                    return Err(err(
                        file,
                        format!("joint `{}`: limit lower {lo} exceeds upper {hi}", j.name),
                    ));
                }
                let positive_or_inf = |x: f64| if x > 0.0 { x } else { f64::INFINITY };
                m.joint_names.push(j.name.clone());
                m.joint_kind.push(kind);
                let unit = axis / n;
                m.joint_axis.push(unit);
                m.joint_axis_unit.push((0..3).find(|&k| unit[k] == 1.0));
                m.joint_placement_pure_translation
                    .push(in_body.rot == Mat3::identity());
                m.joint_placement.push(in_body);
                m.lower.push(lo);
                m.upper.push(hi);
                m.velocity_limit.push(positive_or_inf(j.limit.velocity));
                m.effort_limit.push(positive_or_inf(j.limit.effort));
                m.body_parent.push(parent_body);
                m.body_name.push(j.child.link.clone());
                m.body_inertia.push(Inertia::ZERO);
                link_frame[child_link] = Some((m.body_parent.len() - 1, Se3::IDENTITY));
            }
        }
        stack.extend(children[child_link].iter().rev());
    }
    for (li, link) in robot.links.iter().enumerate() {
        let Some((body, placement)) = link_frame[li] else {
            return Err(err(
                file,
                format!(
                    "link `{}` is not connected to the root `{}`",
                    link.name, robot.links[root].name
                ),
            ));
        };
        m.frames.push(Frame {
            name: link.name.clone(),
            body,
            placement,
        });
        let inertial = &link.inertial;
        let mass = inertial.mass.value;
        if !(mass.is_finite() && mass >= 0.0) {
            return Err(err(
                file,
                format!("link `{}`: mass must be finite and non-negative", link.name),
            ));
        }
        if mass > 0.0 {
            let i = &inertial.inertia;
            let rot = Mat3::new(
                i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
            );
            let local = Inertia {
                mass,
                com: Vec3::zeros(),
                rot,
            };
            let at_link = local.transformed(&Se3::from_xyz_rpy(
                inertial.origin.xyz.0,
                inertial.origin.rpy.0,
            ));
            let in_body = at_link.transformed(&placement);
            m.body_inertia[body] = m.body_inertia[body].add(&in_body);
        }
    }
    m.nq = BASE_NQ + m.joint_names.len();
    m.nv = BASE_NV + m.joint_names.len();
    m.total_mass = m.body_inertia.iter().map(|i| i.mass).sum();
    m.nominal = vec![0.0; m.joint_names.len()];
    Ok(m)
}

/// A collision primitive in its link's frame.
struct LinkCollider {
    name: String,
    placement: Se3,
    shape: Shape,
}

fn link_colliders(
    link: &urdf_rs::Link,
    file: &str,
    warnings: &mut Vec<String>,
) -> Result<Vec<LinkCollider>, LoadError> {
    let mut out = Vec::new();
    let mut used = vec![false; link.collision.len()];
    let placement = |c: &urdf_rs::Collision| Se3::from_xyz_rpy(c.origin.xyz.0, c.origin.rpy.0);
    let name = |i: usize, c: &urdf_rs::Collision| {
        c.name
            .clone()
            .unwrap_or_else(|| format!("{}#{i}", link.name))
    };
    let positive = |what: &str, x: f64, i: usize| {
        if x.is_finite() && x > 0.0 {
            Ok(x)
        } else {
            Err(err(
                file,
                format!(
                    "link `{}` collision {i}: {what} must be positive, got {x}",
                    link.name
                ),
            ))
        }
    };
    for (i, c) in link.collision.iter().enumerate() {
        if let urdf_rs::Geometry::Cylinder { radius, length } = c.geometry {
            let (radius, length) = (
                positive("radius", radius, i)?,
                positive("length", length, i)?,
            );
            let p = placement(c);
            let axis = p.rot.column(2).into_owned();
            let ends = [
                p.trans - axis * (length / 2.0),
                p.trans + axis * (length / 2.0),
            ];
            let cap = |end: &Vec3| {
                link.collision.iter().enumerate().position(|(k, s)| {
                    matches!(s.geometry, urdf_rs::Geometry::Sphere { radius: r } if (r - radius).abs() < 1e-9)
                        && (placement(s).trans - end).norm() < 1e-6
                        && k != i
                })
            };
            used[i] = true;
            let shape = match (cap(&ends[0]), cap(&ends[1])) {
                (Some(a), Some(b)) if a != b && !used[a] && !used[b] => {
                    used[a] = true;
                    used[b] = true;
                    Shape::Capsule {
                        half_length: length / 2.0,
                        radius,
                    }
                }
                _ => Shape::Cylinder {
                    half_length: length / 2.0,
                    radius,
                },
            };
            out.push(LinkCollider {
                name: name(i, c),
                placement: p,
                shape,
            });
        }
    }
    for (i, c) in link.collision.iter().enumerate() {
        if used[i] {
            continue;
        }
        let shape = match &c.geometry {
            urdf_rs::Geometry::Sphere { radius } => Shape::Sphere {
                radius: positive("radius", *radius, i)?,
            },
            urdf_rs::Geometry::Box { size } => {
                let [x, y, z] = size.0;
                Shape::Cuboid {
                    half_extents: Vec3::new(
                        positive("size x", x, i)?,
                        positive("size y", y, i)?,
                        positive("size z", z, i)?,
                    ) / 2.0,
                }
            }
            urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule {
                half_length: positive("length", *length, i)? / 2.0,
                radius: positive("radius", *radius, i)?,
            },
            urdf_rs::Geometry::Mesh { filename, .. } => {
                warnings.push(format!(
                    "link `{}`: mesh collider `{filename}` skipped (primitives only)",
                    link.name
                ));
                continue;
            }
            urdf_rs::Geometry::Cylinder { .. } => continue,
        };
        out.push(LinkCollider {
            name: name(i, c),
            placement: placement(c),
            shape,
        });
    }
    Ok(out)
}

fn attach_colliders(model: &mut Model, robot: &urdf_rs::Robot, by_link: Vec<Vec<LinkCollider>>) {
    for (li, list) in by_link.into_iter().enumerate() {
        let frame = model.frame_id(&robot.links[li].name).unwrap_or(li);
        let (body, place) = (model.frames[frame].body, model.frames[frame].placement);
        for c in list {
            model.colliders.push(Collider {
                name: c.name,
                frame,
                body,
                placement: place.compose(&c.placement),
                shape: c.shape,
            });
        }
    }
}

fn apply_side(model: &mut Model, side: &SideFile, file: &str) -> Result<(), LoadError> {
    let finite = |v: &[f64], what: &str| {
        if v.iter().all(|x| x.is_finite()) {
            Ok(())
        } else {
            Err(err(file, format!("{what} must be finite")))
        }
    };
    for (k, c) in side.contact.iter().enumerate() {
        let at = format!("contact[{k}] `{}`", c.name);
        if model.contacts.iter().any(|o| o.name == c.name) {
            return Err(err(file, format!("{at}: name is used twice")));
        }
        if model.contacts.iter().any(|o| o.channel == c.channel) {
            return Err(err(
                file,
                format!("{at}: channel `{}` already has a contact frame", c.channel),
            ));
        }
        let Some(frame) = model.frame_id(&c.link) else {
            return Err(err(
                file,
                format!("{at}: field `link`: no link `{}` in the URDF", c.link),
            ));
        };
        finite(&c.origin, &format!("{at}: field `origin`"))?;
        finite(&c.normal, &format!("{at}: field `normal`"))?;
        finite(&c.tangent, &format!("{at}: field `tangent`"))?;
        let n = Vec3::from(c.normal);
        let t = Vec3::from(c.tangent);
        if n.norm() < 1e-9 || t.norm() < 1e-9 {
            return Err(err(
                file,
                format!("{at}: fields `normal` and `tangent` must be non-zero"),
            ));
        }
        let (n, t) = (n.normalize(), t.normalize());
        if n.dot(&t).abs() > 1e-9 {
            return Err(err(
                file,
                format!(
                    "{at}: field `tangent` must be orthogonal to `normal` (dot {:.3e})",
                    n.dot(&t)
                ),
            ));
        }
        if !c.half_extents.iter().all(|h| h.is_finite() && *h > 0.0) {
            return Err(err(
                file,
                format!("{at}: field `half_extents` must be positive"),
            ));
        }
        let rot = Mat3::from_columns(&[t, n.cross(&t), n]);
        let f = &model.frames[frame];
        let placement = f.placement.compose(&Se3::new(rot, Vec3::from(c.origin)));
        let body = f.body;
        model.contacts.push(ContactFrame {
            name: c.name.clone(),
            channel: c.channel.clone(),
            frame,
            body,
            placement,
            half_extents: c.half_extents,
        });
    }
    if let Some(nominal) = &side.nominal {
        for (name, &value) in &nominal.joint_pos {
            let Some(j) = model.joint_id(name) else {
                return Err(err(
                    file,
                    format!("nominal.joint_pos: no joint `{name}` in the URDF"),
                ));
            };
            if !(value >= model.lower[j] && value <= model.upper[j]) {
                return Err(err(
                    file,
                    format!(
                        "nominal.joint_pos.{name} = {value} is outside the limits [{}, {}]",
                        model.lower[j], model.upper[j]
                    ),
                ));
            }
            model.nominal[j] = value;
        }
    }
    Ok(())
}

/// Pairs of colliders on different, non-adjacent bodies, minus the excluded link pairs. Bodies
/// joined through bodies without colliders count as adjacent (nothing between them can separate
/// them).
fn collision_pairs(
    model: &Model,
    side: &SideFile,
    file: &str,
) -> Result<Vec<(usize, usize)>, LoadError> {
    let nb = model.nbodies();
    let mut has = vec![false; nb];
    for c in &model.colliders {
        has[c.body] = true;
    }
    let geometric_parent = |b: usize| {
        if b == BASE_BODY {
            return usize::MAX;
        }
        let mut p = model.body_parent[b];
        while p != BASE_BODY && !has[p] {
            p = model.body_parent[p];
        }
        p
    };
    let mut excluded = Vec::new();
    if let Some(spec) = &side.collision {
        for (k, [a, b]) in spec.exclude.iter().enumerate() {
            let body = |name: &str| {
                model
                    .frame_id(name)
                    .map(|f| model.frames[f].body)
                    .ok_or_else(|| {
                        err(
                            file,
                            format!("collision.exclude[{k}]: no link `{name}` in the URDF"),
                        )
                    })
            };
            let (x, y) = (body(a)?, body(b)?);
            excluded.push((x.min(y), x.max(y)));
        }
    }
    let mut pairs = Vec::new();
    for i in 0..model.colliders.len() {
        for j in i + 1..model.colliders.len() {
            let (a, b) = (model.colliders[i].body, model.colliders[j].body);
            if a == b
                || geometric_parent(a) == b
                || geometric_parent(b) == a
                || excluded.contains(&(a.min(b), a.max(b)))
            {
                continue;
            }
            pairs.push((i, j));
        }
    }
    Ok(pairs)
}
