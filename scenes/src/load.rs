//! Loading and validating scene files (TOML, `scenes/data/*.toml`).
//!
//! Every error names the file, the object (or goal) and the field.

use std::fmt;

use toml::{Table, Value};

use crate::contact::ContactValue;
use crate::geometry::{Face, Shape, Vec3, bounds, overlap_depth};
use crate::scene::{
    Channel, ChannelKind, Feature, Goal, GoalChannel, Motion, Object, ROBOT_CHANNELS, RobotStart,
    Scene, Target, VariationRanges, support_of,
};

/// A scene file that cannot be used, with the place that is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct SceneError {
    /// The file (path or builtin name).
    pub file: String,
    /// `object 'white_box'`, `goal 'stack_three'`, `robot`, `variations`, or empty.
    pub context: String,
    /// The field, if one is at fault.
    pub field: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:", self.file)?;
        if !self.context.is_empty() {
            write!(f, " {}:", self.context)?;
        }
        if let Some(field) = &self.field {
            write!(f, " field '{field}':")?;
        }
        write!(f, " {}", self.message)
    }
}

struct Ctx<'a> {
    file: &'a str,
}

impl Ctx<'_> {
    fn err(
        &self,
        context: impl Into<String>,
        field: Option<&str>,
        msg: impl Into<String>,
    ) -> SceneError {
        SceneError {
            file: self.file.to_string(),
            context: context.into(),
            field: field.map(str::to_string),
            message: msg.into(),
        }
    }
}

const TOP_KEYS: &[&str] = &[
    "name",
    "description",
    "robot",
    "object",
    "goal",
    "variations",
];
const ROBOT_KEYS: &[&str] = &["base_xyz", "base_yaw"];
const OBJECT_KEYS: &[&str] = &["name", "kind", "motion", "xyz", "size", "mass"];

/// Most objects a scene may have. The prompt's ID table lists every face of every object (6
/// per box: 768 lines at the cap, about 25k tokens, as much as a model is useful with), and
/// every mode of a plan carries a channel per movable object.
pub const MAX_OBJECTS: usize = 128;

/// Most goals a scene may have: each is a task of the library.
pub const MAX_GOALS: usize = 64;

/// Largest scene file read, bytes: a scene at [`MAX_OBJECTS`] is about 20 KB of TOML.
pub const MAX_SCENE_FILE_BYTES: u64 = 1 << 20;

/// Mass of a movable object whose scene file gives none, kg.
pub const DEFAULT_MASS: f64 = 2.0;
const GOAL_KEYS: &[&str] = &["name", "text", "final", "continuous"];
const CONTINUOUS_KEYS: &[&str] = &["name", "objects", "base_xy"];
const VARIATION_KEYS: &[&str] = &[
    "movable_xy",
    "fixed_xy",
    "size_rel",
    "robot_xy",
    "robot_yaw",
    "mirror_y",
];

fn check_keys(cx: &Ctx, context: &str, t: &Table, allowed: &[&str]) -> Result<(), SceneError> {
    for k in t.keys() {
        if !allowed.contains(&k.as_str()) {
            return Err(cx.err(
                context,
                Some(k),
                format!("unknown key (expected one of: {})", allowed.join(", ")),
            ));
        }
    }
    Ok(())
}

fn get<'t>(cx: &Ctx, context: &str, t: &'t Table, key: &str) -> Result<&'t Value, SceneError> {
    t.get(key)
        .ok_or_else(|| cx.err(context, Some(key), "missing"))
}

fn as_str<'v>(cx: &Ctx, context: &str, key: &str, v: &'v Value) -> Result<&'v str, SceneError> {
    v.as_str().ok_or_else(|| {
        cx.err(
            context,
            Some(key),
            format!("expected a string, found {}", v.type_str()),
        )
    })
}

fn as_f64(cx: &Ctx, context: &str, key: &str, v: &Value) -> Result<f64, SceneError> {
    let x = match v {
        Value::Float(x) => *x,
        Value::Integer(i) => *i as f64,
        other => {
            return Err(cx.err(
                context,
                Some(key),
                format!("expected a number, found {}", other.type_str()),
            ));
        }
    };
    if x.is_finite() {
        Ok(x)
    } else {
        Err(cx.err(context, Some(key), "must be finite"))
    }
}

fn as_vec(
    cx: &Ctx,
    context: &str,
    key: &str,
    v: &Value,
    lens: &[usize],
) -> Result<Vec<f64>, SceneError> {
    let arr = v.as_array().ok_or_else(|| {
        cx.err(
            context,
            Some(key),
            format!("expected an array of numbers, found {}", v.type_str()),
        )
    })?;
    if !lens.contains(&arr.len()) {
        let want: Vec<String> = lens.iter().map(|n| n.to_string()).collect();
        return Err(cx.err(
            context,
            Some(key),
            format!(
                "expected {} numbers, found {}",
                want.join(" or "),
                arr.len()
            ),
        ));
    }
    arr.iter().map(|x| as_f64(cx, context, key, x)).collect()
}

fn vec3(v: &[f64]) -> Vec3 {
    [v[0], v[1], v[2]]
}

/// True for names usable as channel keyword arguments in a plan program.
pub fn is_identifier(s: &str) -> bool {
    const KEYWORDS: &[&str] = &[
        "and", "as", "assert", "async", "await", "break", "class", "continue", "def", "del",
        "elif", "else", "except", "finally", "for", "from", "global", "if", "import", "in", "is",
        "lambda", "load", "nonlocal", "not", "or", "pass", "raise", "return", "try", "while",
        "with", "yield", "None", "True", "False", "plan", "scene",
    ];
    let mut chars = s.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_lowercase() || c == '_')
        && chars.all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        && !KEYWORDS.contains(&s)
}

/// Parses and validates a scene file. `file` names it in errors.
pub fn parse_scene(file: &str, text: &str) -> Result<Scene, SceneError> {
    let cx = Ctx { file };
    // Editors on Windows save UTF-8 with a byte-order mark, which TOML does not allow.
    let text = crate::program::without_bom(text);
    if text.len() as u64 > MAX_SCENE_FILE_BYTES {
        return Err(cx.err(
            "",
            None,
            format!(
                "{} bytes; a scene file may hold at most {MAX_SCENE_FILE_BYTES}",
                text.len()
            ),
        ));
    }
    let root: Table = text.parse().map_err(|e: toml::de::Error| {
        cx.err("", None, format!("not valid TOML: {}", e.message()))
    })?;
    check_keys(&cx, "", &root, TOP_KEYS)?;
    let name = as_str(&cx, "", "name", get(&cx, "", &root, "name")?)?.to_string();
    if !is_identifier(&name) {
        return Err(cx.err(
            "",
            Some("name"),
            format!("'{name}' is not a lowercase identifier"),
        ));
    }

    // Objects.
    let obj_values = get(&cx, "", &root, "object")?
        .as_array()
        .ok_or_else(|| cx.err("", Some("object"), "expected an array of [[object]] tables"))?;
    if obj_values.len() > MAX_OBJECTS {
        return Err(cx.err(
            "",
            Some("object"),
            format!(
                "{} objects; a scene may have at most {MAX_OBJECTS}",
                obj_values.len()
            ),
        ));
    }
    let mut objects = Vec::with_capacity(obj_values.len());
    let mut next_env = 1u32;
    for (i, ov) in obj_values.iter().enumerate() {
        let t = ov
            .as_table()
            .ok_or_else(|| cx.err(format!("object #{}", i + 1), None, "expected a table"))?;
        let oname = match t.get("name") {
            Some(v) => as_str(&cx, &format!("object #{}", i + 1), "name", v)?.to_string(),
            None => return Err(cx.err(format!("object #{}", i + 1), Some("name"), "missing")),
        };
        let c = format!("object '{oname}'");
        check_keys(&cx, &c, t, OBJECT_KEYS)?;
        if !is_identifier(&oname) || ROBOT_CHANNELS.contains(&oname.as_str()) {
            return Err(cx.err(
                &c,
                Some("name"),
                "must be a lowercase identifier other than a robot channel name or a Python keyword",
            ));
        }
        if objects.iter().any(|o: &Object| o.name == oname) {
            return Err(cx.err(&c, Some("name"), "duplicate object name"));
        }
        let kind = as_str(&cx, &c, "kind", get(&cx, &c, t, "kind")?)?;
        let motion = match as_str(&cx, &c, "motion", get(&cx, &c, t, "motion")?)? {
            "fixed" => Motion::Fixed,
            "movable" => Motion::Movable,
            other => {
                return Err(cx.err(
                    &c,
                    Some("motion"),
                    format!("'{other}' is not 'fixed' or 'movable'"),
                ));
            }
        };
        let xyz = vec3(&as_vec(&cx, &c, "xyz", get(&cx, &c, t, "xyz")?, &[3])?);
        let shape = match kind {
            "floor" => {
                let s = as_vec(&cx, &c, "size", get(&cx, &c, t, "size")?, &[2])?;
                if motion == Motion::Movable {
                    return Err(cx.err(&c, Some("motion"), "a floor cannot be movable"));
                }
                Shape::Floor { half: [s[0], s[1]] }
            }
            "box" => Shape::Box {
                half: vec3(&as_vec(&cx, &c, "size", get(&cx, &c, t, "size")?, &[3])?),
            },
            other => {
                return Err(cx.err(
                    &c,
                    Some("kind"),
                    format!("'{other}' is not 'box' or 'floor'"),
                ));
            }
        };
        let h = shape.half_extents();
        let n = if matches!(shape, Shape::Floor { .. }) {
            2
        } else {
            3
        };
        if let Some(bad) = h[..n].iter().find(|x| **x <= 0.0) {
            return Err(cx.err(
                &c,
                Some("size"),
                format!("half-extents must be positive, found {bad}"),
            ));
        }
        // Scene files may give a movable object's mass. SCENES.md gives none; the default is
        // a light box's, our choice, and the TO's object dynamics depend on it.
        let mass = match t.get("mass") {
            Some(v) => as_f64(&cx, &c, "mass", v)?,
            None => DEFAULT_MASS,
        };
        if !(mass > 0.0 && mass.is_finite()) {
            return Err(cx.err(
                &c,
                Some("mass"),
                format!("mass must be positive, found {mass}"),
            ));
        }
        let nf = shape.faces().len() as u32;
        objects.push(Object {
            name: oname,
            motion,
            xyz,
            shape,
            first_env_id: next_env,
            mass,
        });
        next_env += nf;
    }
    if objects.is_empty() {
        return Err(cx.err("", Some("object"), "a scene needs at least one object"));
    }

    // Robot.
    let rt = get(&cx, "", &root, "robot")?
        .as_table()
        .ok_or_else(|| cx.err("robot", None, "expected a [robot] table"))?;
    check_keys(&cx, "robot", rt, ROBOT_KEYS)?;
    let base_xyz = vec3(&as_vec(
        &cx,
        "robot",
        "base_xyz",
        get(&cx, "robot", rt, "base_xyz")?,
        &[3],
    )?);
    let base_yaw = match rt.get("base_yaw") {
        Some(v) => as_f64(&cx, "robot", "base_yaw", v)?,
        None => 0.0,
    };

    let variations = match root.get("variations") {
        None => VariationRanges::default(),
        Some(v) => parse_variations(&cx, v)?,
    };

    let mut scene = Scene {
        name,
        variation: "default".into(),
        source: file.to_string(),
        features: features_of(&objects),
        channels: channels_of(&objects),
        objects,
        robot: RobotStart {
            base_xyz,
            base_yaw,
            support: 0,
        },
        goals: vec![],
        ranges: variations,
    };
    scene.robot.support = validate_geometry(&scene).map_err(|(c, f, m)| cx.err(c, f, m))?;

    // Goals.
    let goal_values = get(&cx, "", &root, "goal")?
        .as_array()
        .ok_or_else(|| cx.err("", Some("goal"), "expected an array of [[goal]] tables"))?;
    if goal_values.len() > MAX_GOALS {
        return Err(cx.err(
            "",
            Some("goal"),
            format!(
                "{} goals; a scene may have at most {MAX_GOALS}",
                goal_values.len()
            ),
        ));
    }
    for (i, gv) in goal_values.iter().enumerate() {
        let g = parse_goal(&cx, &scene, i, gv)?;
        if scene.goals.iter().any(|x| x.name == g.name) {
            return Err(cx.err(
                format!("goal '{}'", g.name),
                Some("name"),
                "duplicate goal name",
            ));
        }
        scene.goals.push(g);
    }
    if scene.goals.is_empty() {
        return Err(cx.err("", Some("goal"), "a scene needs at least one goal"));
    }
    Ok(scene)
}

fn parse_variations(cx: &Ctx, v: &Value) -> Result<VariationRanges, SceneError> {
    let t = v
        .as_table()
        .ok_or_else(|| cx.err("variations", None, "expected a [variations] table"))?;
    check_keys(cx, "variations", t, VARIATION_KEYS)?;
    let num = |k: &str| -> Result<f64, SceneError> {
        match t.get(k) {
            None => Ok(0.0),
            Some(v) => {
                let x = as_f64(cx, "variations", k, v)?;
                if x < 0.0 {
                    Err(cx.err("variations", Some(k), "a range must not be negative"))
                } else {
                    Ok(x)
                }
            }
        }
    };
    let r = VariationRanges {
        movable_xy: num("movable_xy")?,
        fixed_xy: num("fixed_xy")?,
        size_rel: num("size_rel")?,
        robot_xy: num("robot_xy")?,
        robot_yaw: num("robot_yaw")?,
        mirror_y: match t.get("mirror_y") {
            None => false,
            Some(Value::Boolean(b)) => *b,
            Some(other) => {
                return Err(cx.err(
                    "variations",
                    Some("mirror_y"),
                    format!("expected true or false, found {}", other.type_str()),
                ));
            }
        },
    };
    if r.size_rel >= 0.5 {
        return Err(cx.err("variations", Some("size_rel"), "must be below 0.5"));
    }
    Ok(r)
}

/// Every feature of the objects, in env_id order.
pub(crate) fn features_of(objects: &[Object]) -> Vec<Feature> {
    let mut out = Vec::new();
    for (i, o) in objects.iter().enumerate() {
        for (k, face) in o.faces().iter().enumerate() {
            out.push(Feature {
                env_id: o.first_env_id + k as u32,
                self_id: k as u32 + 1,
                object: i,
                face: *face,
                name: format!("{}_feat{}", o.name, k + 1),
            });
        }
    }
    out
}

/// The four robot channels, then one per movable object.
pub(crate) fn channels_of(objects: &[Object]) -> Vec<Channel> {
    let kinds = [
        ChannelKind::Sole,
        ChannelKind::Sole,
        ChannelKind::Ee,
        ChannelKind::Ee,
    ];
    let mut out: Vec<Channel> = ROBOT_CHANNELS
        .iter()
        .zip(kinds)
        .map(|(n, kind)| Channel {
            name: n.to_string(),
            kind,
        })
        .collect();
    for (i, o) in objects.iter().enumerate() {
        if o.is_movable() {
            out.push(Channel {
                name: o.name.clone(),
                kind: ChannelKind::Object(i),
            });
        }
    }
    out
}

/// Bounds used for intersection tests: floors count as a slab reaching 1 m below their top.
fn solid_bounds(o: &Object) -> (Vec3, Vec3) {
    let (mut lo, hi) = bounds(&o.shape, o.xyz);
    if matches!(o.shape, Shape::Floor { .. }) {
        lo[2] -= 1.0;
    }
    (lo, hi)
}

/// Penetration depth tolerated between bodies (numerical noise only).
const INTERSECT_TOL: f64 = 1e-6;

/// Checks resting and intersection rules; returns the robot's support object.
/// Errors are (context, field, message).
pub(crate) fn validate_geometry(
    scene: &Scene,
) -> Result<usize, (String, Option<&'static str>, String)> {
    let objs = &scene.objects;
    for (i, o) in objs.iter().enumerate() {
        if !o.is_movable() {
            continue;
        }
        let c = format!("object '{}'", o.name);
        for (j, other) in objs.iter().enumerate() {
            if j == i {
                continue;
            }
            let d = overlap_depth(solid_bounds(o), solid_bounds(other));
            if d > INTERSECT_TOL {
                return Err((
                    c,
                    Some("xyz"),
                    format!("intersects '{}' by {:.4} m", other.name, d),
                ));
            }
        }
        if support_of(objs, i).is_none() {
            let bottom = o.bottom_z();
            let below = objs
                .iter()
                .enumerate()
                .filter(|(j, s)| {
                    *j != i
                        && s.top_z() <= bottom + 1e-6
                        && s.top_contains_xy(o.xyz[0], o.xyz[1], 0.0)
                })
                .max_by(|a, b| a.1.top_z().total_cmp(&b.1.top_z()));
            let detail = match below {
                Some((_, s)) => format!(
                    "its bottom is at z={:.4} and the surface below it, '{}' top, is at z={:.4}: a gap of {:.4} m (at most {} m is accepted)",
                    bottom,
                    s.name,
                    s.top_z(),
                    bottom - s.top_z(),
                    crate::scene::REST_GAP
                ),
                None => format!(
                    "no surface lies under its centre ({:.3}, {:.3})",
                    o.xyz[0], o.xyz[1]
                ),
            };
            return Err((
                c,
                Some("xyz"),
                format!("movable object is not resting on a support: {detail}"),
            ));
        }
    }
    let [x, y, z] = scene.robot.base_xyz;
    let support = objs
        .iter()
        .enumerate()
        .filter(|(_, s)| s.top_contains_xy(x, y, 0.0) && s.top_z() < z - 0.3)
        .max_by(|a, b| a.1.top_z().total_cmp(&b.1.top_z()))
        .map(|(j, _)| j)
        .ok_or_else(|| {
            (
                "robot".to_string(),
                Some("base_xyz"),
                format!("no surface at least 0.3 m below the base lies under ({x:.3}, {y:.3})"),
            )
        })?;
    Ok(support)
}

/// A feature reference `object.face`.
fn parse_feature_ref(scene: &Scene, s: &str) -> Result<(usize, Face), String> {
    let (obj, face) = s
        .split_once('.')
        .ok_or_else(|| format!("'{s}' is not of the form object.face"))?;
    let oi = scene
        .object_index(obj)
        .ok_or_else(|| format!("'{obj}' is not an object of this scene"))?;
    let f = Face::from_tag(face)
        .ok_or_else(|| format!("'{face}' is not a face (top, left, front, right, back, bottom)"))?;
    if scene.objects[oi].self_id(f).is_none() {
        return Err(format!("'{obj}' is a floor: its only feature is 'top'"));
    }
    Ok((oi, f))
}

/// Parses a goal value: `free`, `object.face` (sole/EE) or `face on object.face` (object).
pub(crate) fn parse_goal_value(
    scene: &Scene,
    channel: usize,
    s: &str,
) -> Result<ContactValue, String> {
    let s = s.trim();
    if s == "free" || s == "()" {
        return Ok(ContactValue::Free);
    }
    match scene.channels[channel].kind {
        ChannelKind::Sole | ChannelKind::Ee => {
            let (oi, f) = parse_feature_ref(scene, s)?;
            Ok(ContactValue::Env {
                env_id: scene.objects[oi].env_id(f).unwrap_or(0),
            })
        }
        ChannelKind::Object(me) => {
            let (own, target) = s.split_once(" on ").ok_or_else(|| {
                format!("'{s}' is not 'free' or of the form 'face on object.face'")
            })?;
            let own_face =
                Face::from_tag(own.trim()).ok_or_else(|| format!("'{own}' is not a face"))?;
            let (oi, f) = parse_feature_ref(scene, target.trim())?;
            if oi == me {
                return Err("an object cannot rest on itself".into());
            }
            Ok(ContactValue::Object {
                self_id: scene.objects[me].self_id(own_face).unwrap_or(0),
                env_id: scene.objects[oi].env_id(f).unwrap_or(0),
            })
        }
    }
}

fn parse_goal(cx: &Ctx, scene: &Scene, i: usize, gv: &Value) -> Result<Goal, SceneError> {
    let t = gv
        .as_table()
        .ok_or_else(|| cx.err(format!("goal #{}", i + 1), None, "expected a table"))?;
    let name = match t.get("name") {
        Some(v) => as_str(cx, &format!("goal #{}", i + 1), "name", v)?.to_string(),
        None => return Err(cx.err(format!("goal #{}", i + 1), Some("name"), "missing")),
    };
    let c = format!("goal '{name}'");
    check_keys(cx, &c, t, GOAL_KEYS)?;
    if !is_identifier(&name) {
        return Err(cx.err(&c, Some("name"), "must be a lowercase identifier"));
    }
    let text = as_str(cx, &c, "text", get(cx, &c, t, "text")?)?.to_string();
    let fin = get(cx, &c, t, "final")?
        .as_table()
        .ok_or_else(|| cx.err(&c, Some("final"), "expected a table of channel = value"))?;
    let mut discrete = Vec::new();
    for (ch, v) in fin {
        let field = format!("final.{ch}");
        let channel = scene.channel_index(ch).ok_or_else(|| {
            cx.err(
                &c,
                Some(&field),
                format!(
                    "'{ch}' is not a channel of this scene (channels: {})",
                    scene.channel_list()
                ),
            )
        })?;
        let s = as_str(cx, &c, &field, v)?;
        let value = parse_goal_value(scene, channel, s).map_err(|m| cx.err(&c, Some(&field), m))?;
        discrete.push(GoalChannel { channel, value });
    }
    discrete.sort_by_key(|g| g.channel);
    if discrete.is_empty() {
        return Err(cx.err(
            &c,
            Some("final"),
            "a goal needs at least one required channel",
        ));
    }
    let mut targets = Vec::new();
    let mut continuous_name = None;
    if let Some(cv) = t.get("continuous") {
        let ct = cv
            .as_table()
            .ok_or_else(|| cx.err(&c, Some("continuous"), "expected a table"))?;
        let cc = format!("{c} continuous");
        check_keys(cx, &cc, ct, CONTINUOUS_KEYS)?;
        continuous_name = Some(as_str(cx, &cc, "name", get(cx, &cc, ct, "name")?)?.to_string());
        if let Some(ov) = ct.get("objects") {
            let ot = ov.as_table().ok_or_else(|| {
                cx.err(
                    &cc,
                    Some("objects"),
                    "expected a table of object = [x, y, z]",
                )
            })?;
            for (oname, xyz) in ot {
                let field = format!("objects.{oname}");
                let oi = scene
                    .object_index(oname)
                    .filter(|&k| scene.objects[k].is_movable())
                    .ok_or_else(|| {
                        cx.err(
                            &cc,
                            Some(&field),
                            format!("'{oname}' is not a movable object of this scene"),
                        )
                    })?;
                let p = as_vec(cx, &cc, &field, xyz, &[3])?;
                targets.push(Target::ObjectXyz {
                    object: oi,
                    xyz: vec3(&p),
                });
            }
        }
        if let Some(b) = ct.get("base_xy") {
            let p = as_vec(cx, &cc, "base_xy", b, &[2])?;
            targets.push(Target::BaseXy { xy: [p[0], p[1]] });
        }
    }
    Ok(Goal {
        name,
        text,
        discrete,
        continuous_name,
        targets,
    })
}
