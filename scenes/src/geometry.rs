//! Axis-aligned boxes, floors and their contact features (SCENES.md conventions).

use serde::{Deserialize, Serialize};

/// A 3-vector in world coordinates (metres).
pub type Vec3 = [f64; 3];

/// The six faces of a box, in the binding feature order of SCENES.md.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Face {
    /// +z
    Top,
    /// +y
    Left,
    /// -x (the face a robot standing at -x sees)
    Front,
    /// -y
    Right,
    /// +x
    Back,
    /// -z
    Bottom,
}

impl Face {
    /// All faces in feature order (self_id = index + 1).
    pub const ALL: [Face; 6] = [
        Face::Top,
        Face::Left,
        Face::Front,
        Face::Right,
        Face::Back,
        Face::Bottom,
    ];

    /// The face's tag as printed in the ID table.
    pub fn tag(self) -> &'static str {
        match self {
            Face::Top => "top",
            Face::Left => "left",
            Face::Front => "front",
            Face::Right => "right",
            Face::Back => "back",
            Face::Bottom => "bottom",
        }
    }

    /// Parses a face tag.
    pub fn from_tag(tag: &str) -> Option<Face> {
        Face::ALL.into_iter().find(|f| f.tag() == tag)
    }

    /// Outward unit normal in the box's body frame (= world frame: boxes are axis-aligned).
    pub fn normal(self) -> Vec3 {
        match self {
            Face::Top => [0.0, 0.0, 1.0],
            Face::Left => [0.0, 1.0, 0.0],
            Face::Front => [-1.0, 0.0, 0.0],
            Face::Right => [0.0, -1.0, 0.0],
            Face::Back => [1.0, 0.0, 0.0],
            Face::Bottom => [0.0, 0.0, -1.0],
        }
    }

    /// The opposite face.
    pub fn opposite(self) -> Face {
        match self {
            Face::Top => Face::Bottom,
            Face::Bottom => Face::Top,
            Face::Left => Face::Right,
            Face::Right => Face::Left,
            Face::Front => Face::Back,
            Face::Back => Face::Front,
        }
    }

    /// The face after mirroring the world in y (left and right swap).
    pub fn mirrored_y(self) -> Face {
        match self {
            Face::Left => Face::Right,
            Face::Right => Face::Left,
            other => other,
        }
    }
}

/// The shape of a scene object. Shapes carry no pose; the object's `xyz` places them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Shape {
    /// A horizontal rectangle with its top at the object's z; `half` = (x, y) half-extents.
    Floor {
        /// Half-extents in x and y.
        half: [f64; 2],
    },
    /// An axis-aligned box centred at the object's xyz; `half` = half-extents.
    Box {
        /// Half-extents in x, y and z.
        half: Vec3,
    },
}

impl Shape {
    /// The faces this shape exposes as contact features, in feature order.
    pub fn faces(&self) -> &'static [Face] {
        match self {
            Shape::Floor { .. } => &[Face::Top],
            Shape::Box { .. } => &Face::ALL,
        }
    }

    /// Half-extents as a 3-vector (a floor has zero thickness).
    pub fn half_extents(&self) -> Vec3 {
        match *self {
            Shape::Floor { half } => [half[0], half[1], 0.0],
            Shape::Box { half } => half,
        }
    }
}

/// A rectangular contact patch: centre, outward normal and the two in-plane axes with half-lengths.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rect {
    /// Centre of the patch in world coordinates.
    pub center: Vec3,
    /// Outward unit normal.
    pub normal: Vec3,
    /// First in-plane unit axis.
    pub u: Vec3,
    /// Second in-plane unit axis.
    pub v: Vec3,
    /// Half-lengths along `u` and `v`.
    pub half: [f64; 2],
}

/// The rectangle of `face` of a shape placed at `xyz`.
pub fn face_rect(shape: &Shape, xyz: Vec3, face: Face) -> Rect {
    let h = shape.half_extents();
    let n = face.normal();
    let axis = |i: usize| {
        let mut a = [0.0; 3];
        a[i] = 1.0;
        a
    };
    // The normal's axis; the patch spans the other two.
    let k = n.iter().position(|c| *c != 0.0).unwrap_or(2);
    let (i, j) = match k {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let mut center = xyz;
    center[k] += n[k] * h[k];
    Rect {
        center,
        normal: n,
        u: axis(i),
        v: axis(j),
        half: [h[i], h[j]],
    }
}

/// World-frame axis-aligned bounds (min, max) of a shape placed at `xyz`.
pub fn bounds(shape: &Shape, xyz: Vec3) -> (Vec3, Vec3) {
    let h = shape.half_extents();
    (
        [xyz[0] - h[0], xyz[1] - h[1], xyz[2] - h[2]],
        [xyz[0] + h[0], xyz[1] + h[1], xyz[2] + h[2]],
    )
}

/// Depth by which two boxes' interiors overlap along the axis of least overlap
/// (negative or zero when they are apart or only touch).
pub fn overlap_depth(a: (Vec3, Vec3), b: (Vec3, Vec3)) -> f64 {
    (0..3)
        .map(|i| a.1[i].min(b.1[i]) - a.0[i].max(b.0[i]))
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn face_rects_sit_on_the_box_surface() {
        let s = Shape::Box {
            half: [0.1, 0.2, 0.3],
        };
        let top = face_rect(&s, [1.0, 2.0, 3.0], Face::Top);
        assert_eq!(top.center, [1.0, 2.0, 3.3]);
        assert_eq!(top.half, [0.1, 0.2]);
        let front = face_rect(&s, [1.0, 2.0, 3.0], Face::Front);
        assert_eq!(front.center, [0.9, 2.0, 3.0]);
        assert_eq!(front.normal, [-1.0, 0.0, 0.0]);
        assert_eq!(front.half, [0.2, 0.3]);
        let right = face_rect(&s, [0.0; 3], Face::Right);
        assert_eq!(right.center, [0.0, -0.2, 0.0]);
    }

    #[test]
    fn touching_boxes_do_not_overlap() {
        let a = bounds(&Shape::Box { half: [0.5; 3] }, [0.0; 3]);
        let b = bounds(&Shape::Box { half: [0.5; 3] }, [1.0, 0.0, 0.0]);
        assert!(overlap_depth(a, b) <= 0.0);
        let c = bounds(&Shape::Box { half: [0.5; 3] }, [0.9, 0.0, 0.0]);
        assert!((overlap_depth(a, c) - 0.1).abs() < 1e-12);
    }
}
