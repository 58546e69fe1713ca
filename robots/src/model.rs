//! The immutable robot model: a floating base and a tree of 1-DoF joints in flat arrays.
//!
//! Body 0 is the root link (the floating base); body `i >= 1` is moved by joint `i - 1`.
//! Links joined by fixed joints are merged into the body they hang from and remain as
//! [`Frame`]s. Configuration `q = [base position (3), base quaternion w x y z (4), joints]`,
//! tangent `v = [base linear velocity (3), base angular velocity (3), joint rates]` with the
//! base twist in the base frame (Pinocchio's free-flyer convention).

use crate::spatial::{Mat3, Se3, Vec3};

/// Index of the floating base's body.
pub const BASE_BODY: usize = 0;
/// Number of configuration entries of the floating base (position + unit quaternion).
pub const BASE_NQ: usize = 7;
/// Number of tangent entries of the floating base (linear + angular velocity).
pub const BASE_NV: usize = 6;

/// Kind of a 1-DoF joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about `axis` (URDF revolute or continuous).
    Revolute,
    /// Translation along `axis`.
    Prismatic,
}

/// Mass properties of a body, in the body frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the body frame.
    pub com: Vec3,
    /// Rotational inertia about the centre of mass, body axes.
    pub rot: Mat3,
}

impl Inertia {
    /// A body without mass.
    pub const ZERO: Inertia = Inertia {
        mass: 0.0,
        com: Vec3::new(0.0, 0.0, 0.0),
        rot: Mat3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// This inertia seen from a parent frame in which its frame sits at `placement`.
    pub fn transformed(&self, placement: &Se3) -> Inertia {
        Inertia {
            mass: self.mass,
            com: placement.act_point(&self.com),
            rot: placement.rot * self.rot * placement.rot.transpose(),
        }
    }

    /// The combined inertia of two bodies expressed in the same frame (parallel-axis theorem).
    pub fn add(&self, other: &Inertia) -> Inertia {
        let m = self.mass + other.mass;
        if m <= 0.0 {
            return Inertia::ZERO;
        }
        let com = (self.com * self.mass + other.com * other.mass) / m;
        let shift = |i: &Inertia| {
            let d = i.com - com;
            i.rot + (Mat3::identity() * d.norm_squared() - d * d.transpose()) * i.mass
        };
        Inertia {
            mass: m,
            com,
            rot: shift(self) + shift(other),
        }
    }
}

/// A named frame rigidly attached to a body: every URDF link is one.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// The URDF link name.
    pub name: String,
    /// The body the frame moves with.
    pub body: usize,
    /// Pose of the frame in the body frame.
    pub placement: Se3,
}

/// A collision primitive. Shapes carry no pose; [`Collider::placement`] does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Sphere centred at the origin.
    Sphere {
        /// Radius, m.
        radius: f64,
    },
    /// Capsule whose segment runs along local z from `-half_length` to `+half_length`.
    Capsule {
        /// Half the segment length, m.
        half_length: f64,
        /// Radius, m.
        radius: f64,
    },
    /// Cylinder along local z.
    Cylinder {
        /// Half the height, m.
        half_length: f64,
        /// Radius, m.
        radius: f64,
    },
    /// Box centred at the origin.
    Cuboid {
        /// Half extents along x, y, z, m.
        half_extents: Vec3,
    },
}

/// A collision primitive attached to a body.
#[derive(Clone, Debug, PartialEq)]
pub struct Collider {
    /// The URDF `<collision name>` (or `link#index` when unnamed).
    pub name: String,
    /// The link that declares it.
    pub frame: usize,
    /// The body it moves with.
    pub body: usize,
    /// Pose of the shape in the body frame.
    pub placement: Se3,
    /// The shape.
    pub shape: Shape,
}

/// A contact surface on the robot (a sole or a palm), from the side file.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactFrame {
    /// Name, e.g. `left_sole`.
    pub name: String,
    /// The plan channel it serves (`left_sole`, `right_sole`, `left_ee`, `right_ee`).
    pub channel: String,
    /// The link it is declared on.
    pub frame: usize,
    /// The body it moves with.
    pub body: usize,
    /// Pose in the body frame; its columns are tangent, bitangent and the outward normal.
    pub placement: Se3,
    /// Half size of the contact rectangle along tangent and bitangent, m.
    pub half_extents: [f64; 2],
}

impl ContactFrame {
    /// World pose of the contact frame when its body is at `body_pose`.
    pub fn world_pose(&self, body_pose: &Se3) -> Se3 {
        body_pose.compose(&self.placement)
    }

    /// World corners of the contact rectangle when its body is at `body_pose`, in the order
    /// (-,-), (-,+), (+,-), (+,+) along tangent and bitangent.
    pub fn corners(&self, body_pose: &Se3) -> [Vec3; 4] {
        let pose = self.world_pose(body_pose);
        let [hx, hy] = self.half_extents;
        [(-hx, -hy), (-hx, hy), (hx, -hy), (hx, hy)]
            .map(|(x, y)| pose.act_point(&Vec3::new(x, y, 0.0)))
    }
}

/// The robot model. Built by [`crate::load`]; immutable afterwards.
#[derive(Clone, Debug)]
pub struct Model {
    /// The URDF robot name.
    pub name: String,
    /// Configuration size: 7 + number of joints.
    pub nq: usize,
    /// Tangent size: 6 + number of joints.
    pub nv: usize,
    /// Joint names, in depth-first order of the URDF file (the G1's SDK order).
    pub joint_names: Vec<String>,
    /// Joint kinds.
    pub joint_kind: Vec<JointKind>,
    /// Unit joint axes in the joint (= child body) frame.
    pub joint_axis: Vec<Vec3>,
    /// Pose of each joint frame in its parent body's frame at zero joint position.
    pub joint_placement: Vec<Se3>,
    /// Derived for the FK fast paths: `Some(k)` when the axis is the unit vector e_k.
    pub joint_axis_unit: Vec<Option<usize>>,
    /// Derived for the FK fast paths: whether the joint placement has no rotation.
    pub joint_placement_pure_translation: Vec<bool>,
    /// Lower position limits (rad or m; `-inf` when unlimited).
    pub lower: Vec<f64>,
    /// Upper position limits.
    pub upper: Vec<f64>,
    /// Velocity limits (rad/s or m/s; `inf` when not given).
    pub velocity_limit: Vec<f64>,
    /// Effort limits (N·m or N; `inf` when not given).
    pub effort_limit: Vec<f64>,
    /// Parent body of each body (`usize::MAX` for the base).
    pub body_parent: Vec<usize>,
    /// The link whose frame is each body's frame.
    pub body_name: Vec<String>,
    /// Mass properties of each body, fixed children merged in.
    pub body_inertia: Vec<Inertia>,
    /// Every URDF link as a frame.
    pub frames: Vec<Frame>,
    /// Collision primitives.
    pub colliders: Vec<Collider>,
    /// Collider index pairs to test for self-collision (filter applied, i < j).
    pub collision_pairs: Vec<(usize, usize)>,
    /// Contact surfaces.
    pub contacts: Vec<ContactFrame>,
    /// Nominal joint positions (standing posture); zeros when the side file gives none.
    pub nominal: Vec<f64>,
    /// Total mass, kg.
    pub total_mass: f64,
    /// Things the loader skipped (mesh colliders, unused side-file entries).
    pub warnings: Vec<String>,
}

impl Model {
    /// Number of 1-DoF joints.
    pub fn njoints(&self) -> usize {
        self.joint_names.len()
    }

    /// Number of bodies (joints + the base).
    pub fn nbodies(&self) -> usize {
        self.body_parent.len()
    }

    /// Index of a joint by name.
    pub fn joint_id(&self, name: &str) -> Option<usize> {
        self.joint_names.iter().position(|n| n == name)
    }

    /// Index of a frame (URDF link) by name.
    pub fn frame_id(&self, name: &str) -> Option<usize> {
        self.frames.iter().position(|f| f.name == name)
    }

    /// Index of a contact frame by name.
    pub fn contact_id(&self, name: &str) -> Option<usize> {
        self.contacts.iter().position(|c| c.name == name)
    }

    /// The contact frame serving a plan channel.
    pub fn contact_for_channel(&self, channel: &str) -> Option<&ContactFrame> {
        self.contacts.iter().find(|c| c.channel == channel)
    }

    /// Configuration index of joint `j`.
    #[inline]
    pub fn idx_q(&self, j: usize) -> usize {
        BASE_NQ + j
    }

    /// Tangent index of joint `j`.
    #[inline]
    pub fn idx_v(&self, j: usize) -> usize {
        BASE_NV + j
    }
}
