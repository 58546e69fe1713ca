//! A resolved scene: objects, their features and the two ID spaces, channels and goals.

use serde::{Deserialize, Serialize};

use crate::contact::{ContactValue, Mode};
use crate::geometry::{Face, Rect, Shape, Vec3, bounds, face_rect};

/// Whether an object can be moved by the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Motion {
    /// Part of the environment.
    Fixed,
    /// Can be grasped, lifted and placed.
    Movable,
}

/// One object of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Object {
    /// Unique name (also the channel name of a movable object).
    pub name: String,
    /// Fixed or movable.
    pub motion: Motion,
    /// Centre (box) or top-centre (floor), metres.
    pub xyz: Vec3,
    /// The shape (half-extents).
    pub shape: Shape,
    /// env_id of this object's first feature.
    pub first_env_id: u32,
    /// Mass, kg (the TO's object dynamics; fixed objects never move).
    pub mass: f64,
}

impl Object {
    /// True for movable objects.
    pub fn is_movable(&self) -> bool {
        self.motion == Motion::Movable
    }

    /// Faces in feature order (self_id = position + 1).
    pub fn faces(&self) -> &'static [Face] {
        self.shape.faces()
    }

    /// The self_id of `face`, if this object has it.
    pub fn self_id(&self, face: Face) -> Option<u32> {
        self.faces()
            .iter()
            .position(|f| *f == face)
            .map(|i| i as u32 + 1)
    }

    /// The env_id of `face`, if this object has it.
    pub fn env_id(&self, face: Face) -> Option<u32> {
        self.self_id(face).map(|s| self.first_env_id + s - 1)
    }

    /// The face with this self_id.
    pub fn face(&self, self_id: u32) -> Option<Face> {
        self.faces()
            .get((self_id as usize).checked_sub(1)?)
            .copied()
    }

    /// Height of the top surface.
    pub fn top_z(&self) -> f64 {
        bounds(&self.shape, self.xyz).1[2]
    }

    /// Height of the bottom surface.
    pub fn bottom_z(&self) -> f64 {
        bounds(&self.shape, self.xyz).0[2]
    }

    /// World rectangle of a face.
    pub fn rect(&self, face: Face) -> Rect {
        face_rect(&self.shape, self.xyz, face)
    }

    /// True when the xy point lies inside the top rectangle (with `margin` allowed outside).
    pub fn top_contains_xy(&self, x: f64, y: f64, margin: f64) -> bool {
        let (lo, hi) = bounds(&self.shape, self.xyz);
        x >= lo[0] - margin && x <= hi[0] + margin && y >= lo[1] - margin && y <= hi[1] + margin
    }
}

/// A contact feature: one face of one object, with its global and local IDs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Feature {
    /// Global 1-based index in scene order.
    pub env_id: u32,
    /// Index within its object (1..6 for a box, 1 for a floor).
    pub self_id: u32,
    /// Index of the owning object in `Scene::objects`.
    pub object: usize,
    /// The face.
    pub face: Face,
    /// `{object}_feat{self_id}`, as in the paper's ID table.
    pub name: String,
}

/// The robot's start pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotStart {
    /// Base (pelvis) position.
    pub base_xyz: Vec3,
    /// Heading about +z, radians (0 faces +x).
    pub base_yaw: f64,
    /// Index of the object whose top carries both soles at the start.
    pub support: usize,
}

/// What kind of channel a contact channel is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChannelKind {
    /// A foot sole: `()` or `(env_id, 1)`.
    Sole,
    /// A palm end-effector: `()` or `(env_id, 1)`.
    Ee,
    /// A movable object (index into `Scene::objects`): `()` or `(self_id, env_id, 1)`.
    Object(usize),
}

/// Index of `left_sole` in every scene's channel list.
pub const LEFT_SOLE: usize = 0;
/// Index of `right_sole`.
pub const RIGHT_SOLE: usize = 1;
/// Index of `left_ee`.
pub const LEFT_EE: usize = 2;
/// Index of `right_ee`.
pub const RIGHT_EE: usize = 3;
/// Names of the four robot channels, in channel order.
pub const ROBOT_CHANNELS: [&str; 4] = ["left_sole", "right_sole", "left_ee", "right_ee"];

/// A contact channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Channel {
    /// Name as used in plan programs.
    pub name: String,
    /// What it is.
    pub kind: ChannelKind,
}

/// A required final value of one channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalChannel {
    /// Channel index.
    pub channel: usize,
    /// Required final value.
    pub value: ContactValue,
}

/// A continuous target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Target {
    /// An object's final centre should be near this point.
    ObjectXyz {
        /// Object index.
        object: usize,
        /// Target centre.
        xyz: Vec3,
    },
    /// The robot base's final xy should be near this point.
    BaseXy {
        /// Target xy.
        xy: [f64; 2],
    },
}

/// A goal of a scene: a discrete part and an optional continuous part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Goal {
    /// Name (the third part of a task id).
    pub name: String,
    /// One-line task text shown in the prompt.
    pub text: String,
    /// Required final channel values.
    pub discrete: Vec<GoalChannel>,
    /// Name of the continuous term (the prompt's `(goal: NAME)` line).
    pub continuous_name: Option<String>,
    /// Continuous targets (terminal cost of the TO).
    pub targets: Vec<Target>,
}

impl Goal {
    /// Goal progress of a final mode: (matched, required).
    pub fn progress(&self, last: &Mode) -> (usize, usize) {
        let matched = self
            .discrete
            .iter()
            .filter(|g| last.values.get(g.channel) == Some(&g.value))
            .count();
        (matched, self.discrete.len())
    }
}

/// Uniform jitter ranges a scene allows for seeded variations (SCENES.md "Variations").
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct VariationRanges {
    /// ± metres added to each movable object's x and y.
    pub movable_xy: f64,
    /// ± metres added to each fixed box's x and y.
    pub fixed_xy: f64,
    /// ± relative change of every box's half-extents.
    pub size_rel: f64,
    /// ± metres added to the robot's start x and y.
    pub robot_xy: f64,
    /// ± radians added to the robot's start yaw.
    pub robot_yaw: f64,
    /// Whether seeded variations may mirror the scene in y (with probability 1/2).
    pub mirror_y: bool,
}

/// A scene, resolved and validated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Scene name (the first part of a task id).
    pub name: String,
    /// The variation this geometry belongs to (`default` for the file as written).
    pub variation: String,
    /// Where the scene came from (file path), for messages.
    pub source: String,
    /// Objects in file order.
    pub objects: Vec<Object>,
    /// Every feature, indexed by env_id - 1.
    pub features: Vec<Feature>,
    /// The robot's start pose.
    pub robot: RobotStart,
    /// Channels: the four robot channels, then one per movable object in scene order.
    pub channels: Vec<Channel>,
    /// Goals of this scene.
    pub goals: Vec<Goal>,
    /// Variation ranges.
    pub ranges: VariationRanges,
}

impl Scene {
    /// The feature with this env_id.
    pub fn feature(&self, env_id: u32) -> Option<&Feature> {
        self.features.get((env_id as usize).checked_sub(1)?)
    }

    /// The object with this name.
    pub fn object_index(&self, name: &str) -> Option<usize> {
        self.objects.iter().position(|o| o.name == name)
    }

    /// Index of the channel with this name.
    pub fn channel_index(&self, name: &str) -> Option<usize> {
        self.channels.iter().position(|c| c.name == name)
    }

    /// The channel of object `o`, when it is movable (fixed objects have none).
    pub fn object_channel(&self, o: usize) -> Option<usize> {
        self.channels
            .iter()
            .position(|c| c.kind == ChannelKind::Object(o))
    }

    /// The goal with this name.
    pub fn goal(&self, name: &str) -> Option<&Goal> {
        self.goals.iter().find(|g| g.name == name)
    }

    /// Channel names joined for messages.
    pub fn channel_list(&self) -> String {
        self.channels
            .iter()
            .map(|c| c.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Index of the object that `object` rests on in the scene as loaded.
    pub fn initial_support(&self, object: usize) -> Option<usize> {
        support_of(&self.objects, object)
    }

    /// The scene's compiled initial mode (mode 0 of every plan).
    pub fn initial_mode(&self) -> Mode {
        let sole = ContactValue::Env {
            env_id: self.objects[self.robot.support].first_env_id,
        };
        let values = self
            .channels
            .iter()
            .map(|c| match c.kind {
                ChannelKind::Sole => sole,
                ChannelKind::Ee => ContactValue::Free,
                ChannelKind::Object(i) => match self.initial_support(i) {
                    Some(s) => ContactValue::Object {
                        self_id: self.objects[i].self_id(Face::Bottom).unwrap_or(6),
                        env_id: self.objects[s].first_env_id,
                    },
                    None => ContactValue::Free,
                },
            })
            .collect();
        Mode { values }
    }

    /// A human description of an env_id for messages: `table_tall top (env_id 8)`.
    pub fn describe_env(&self, env_id: u32) -> String {
        match self.feature(env_id) {
            Some(f) => format!(
                "{} {} (env_id {})",
                self.objects[f.object].name,
                f.face.tag(),
                env_id
            ),
            None => format!("env_id {env_id} (not in this scene)"),
        }
    }
}

/// Gap accepted between a resting object's bottom and its support's top (SCENES.md: 5 mm).
pub const REST_GAP: f64 = 0.005;
const TOL: f64 = 1e-6;

/// The object `i` rests on: the highest top surface within the accepted gap below its
/// bottom whose rectangle contains its centre.
pub fn support_of(objects: &[Object], i: usize) -> Option<usize> {
    let o = &objects[i];
    let bottom = o.bottom_z();
    objects
        .iter()
        .enumerate()
        .filter(|(j, s)| {
            *j != i && {
                let gap = bottom - s.top_z();
                (-TOL..=REST_GAP + TOL).contains(&gap) && s.top_contains_xy(o.xyz[0], o.xyz[1], 0.0)
            }
        })
        .max_by(|a, b| a.1.top_z().total_cmp(&b.1.top_z()))
        .map(|(j, _)| j)
}
