//! A room turned about z by quarter turns and shifted in x and y, with its plan's faces renamed
//! to match: the same task in another frame. Objects have no yaw of their own, so a box's
//! extents swap under an odd number of quarter turns, and each face id is renamed to the face
//! that now points where the old one pointed.

use scenes::geometry::{Face, Shape};
use scenes::scene::Target;
use scenes::{ContactPlan, ContactValue, Scene};

/// A rigid motion of the room: `quarters` quarter turns about +z (counter-clockwise seen from
/// above), then a shift in x and y, m.
#[derive(Clone, Copy, Debug)]
pub struct Turn {
    /// Quarter turns, 0..4.
    pub quarters: u8,
    /// Shift after the turn, m.
    pub shift: [f64; 2],
}

impl Turn {
    /// A point's xy turned and shifted.
    fn xy(&self, x: f64, y: f64) -> [f64; 2] {
        let (mut x, mut y) = (x, y);
        for _ in 0..self.quarters % 4 {
            (x, y) = (-y, x);
        }
        [x + self.shift[0], y + self.shift[1]]
    }

    /// The face that points, after the turn, where `f` pointed before.
    fn face(&self, f: Face) -> Face {
        let mut f = f;
        for _ in 0..self.quarters % 4 {
            // +x → +y → −x → −y → +x.
            f = match f {
                Face::Back => Face::Left,
                Face::Left => Face::Front,
                Face::Front => Face::Right,
                Face::Right => Face::Back,
                other => other,
            };
        }
        f
    }

    /// The env id that names, in the turned room, the face `env_id` named before.
    fn env_id(&self, scene: &Scene, env_id: u32) -> u32 {
        let feature = scene
            .feature(env_id)
            .expect("the plan names a feature of its scene");
        let object = &scene.objects[feature.object];
        object
            .env_id(self.face(feature.face))
            .expect("a turned face of a box is a face of the box")
    }

    fn value(&self, scene: &Scene, channel: usize, v: &ContactValue) -> ContactValue {
        match *v {
            ContactValue::Free => ContactValue::Free,
            ContactValue::Env { env_id } => ContactValue::Env {
                env_id: self.env_id(scene, env_id),
            },
            ContactValue::Object { self_id, env_id } => {
                let scenes::ChannelKind::Object(o) = scene.channels[channel].kind else {
                    panic!("an object value on a robot channel");
                };
                let own = &scene.objects[o];
                let face = own.face(self_id).expect("the object has that face");
                ContactValue::Object {
                    self_id: own
                        .self_id(self.face(face))
                        .expect("a turned face of the object"),
                    env_id: self.env_id(scene, env_id),
                }
            }
        }
    }

    /// The scene turned and shifted: objects, the robot's start, the goal's targets and faces.
    pub fn scene(&self, s: &Scene) -> Scene {
        let mut out = s.clone();
        let odd = self.quarters % 2 == 1;
        for o in &mut out.objects {
            let [x, y] = self.xy(o.xyz[0], o.xyz[1]);
            o.xyz[0] = x;
            o.xyz[1] = y;
            if odd {
                match &mut o.shape {
                    Shape::Floor { half } => half.swap(0, 1),
                    Shape::Box { half } => half.swap(0, 1),
                }
            }
        }
        let b = &mut out.robot.base_xyz;
        [b[0], b[1]] = self.xy(b[0], b[1]);
        out.robot.base_yaw += f64::from(self.quarters % 4) * std::f64::consts::FRAC_PI_2;
        for (g, goal) in out.goals.iter_mut().enumerate() {
            for t in &mut goal.targets {
                match t {
                    Target::ObjectXyz { xyz, .. } => [xyz[0], xyz[1]] = self.xy(xyz[0], xyz[1]),
                    Target::BaseXy { xy } => *xy = self.xy(xy[0], xy[1]),
                }
            }
            for (d, gc) in goal.discrete.iter_mut().enumerate() {
                gc.value = self.value(s, gc.channel, &s.goals[g].discrete[d].value);
            }
        }
        out
    }

    /// The plan for the turned scene: every face it names renamed ([`Turn::scene`]).
    pub fn plan(&self, scene: &Scene, p: &ContactPlan) -> ContactPlan {
        let mut out = p.clone();
        for m in &mut out.modes {
            for (c, v) in m.values.iter_mut().enumerate() {
                *v = self.value(scene, c, v);
            }
        }
        out
    }
}
