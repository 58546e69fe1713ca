//! What makes two episodes the same: a hash of the quantised root and joint trajectory, and a
//! joint-space distance between episodes for the diversity summary of `inspect`.

use arrow_array::RecordBatch;
use sha2::{Digest, Sha256};

use crate::frames;

/// Quantisation step of the hash, in rad (joints), m (root position) and unit quaternion
/// components: a thousandth of a milliradian, far below anything a tracking policy resolves.
/// Copies found by two seeds are bit-identical here; motions a fraction of a step apart
/// usually hash the same too, but not when a value straddles a rounding boundary (a hash
/// has no tolerance), so the hash merges copies, not near neighbours.
pub const HASH_QUANTUM: f64 = 1e-6;

/// The columns the hash covers, in order.
const HASHED: [&str; 3] = ["root_pos_w", "root_quat_w", "joint_pos"];

/// SHA-256 (hex) of an episode's frames (its batches, in order): the frame count, then per
/// frame the root position, root quaternion and joint positions, each rounded to
/// [`HASH_QUANTUM`] steps.
pub fn trajectory_hash(batches: &[RecordBatch]) -> Result<String, String> {
    let mut h = Sha256::new();
    let frames: usize = batches.iter().map(|b| b.num_rows()).sum();
    h.update((frames as u64).to_le_bytes());
    for b in batches {
        let cols = HASHED
            .iter()
            .map(|c| frames::f64_column(b, c))
            .collect::<Result<Vec<_>, _>>()?;
        for row in 0..b.num_rows() {
            for (v, w) in &cols {
                for x in &v[row * w..(row + 1) * w] {
                    // `as` saturates and maps NaN to 0: no panic on any stored value.
                    h.update(((x / HASH_QUANTUM).round() as i64).to_le_bytes());
                }
            }
        }
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// Samples per episode of [`joint_distance`]'s common time base.
pub const DISTANCE_SAMPLES: usize = 64;

/// An episode's joint positions resampled (linear interpolation) at [`DISTANCE_SAMPLES`]
/// instants evenly spread over its duration, row-major; `None` for an episode with no frame.
pub fn resampled_joints(joint_pos: &[f64], joints: usize) -> Option<Vec<f64>> {
    if joints == 0 || joint_pos.len() < joints {
        return None;
    }
    let n = joint_pos.len() / joints;
    let mut out = Vec::with_capacity(DISTANCE_SAMPLES * joints);
    for s in 0..DISTANCE_SAMPLES {
        let x = s as f64 * (n - 1) as f64 / (DISTANCE_SAMPLES - 1) as f64;
        let i0 = (x.floor() as usize).min(n - 1);
        let i1 = (i0 + 1).min(n - 1);
        let a = x - i0 as f64;
        for j in 0..joints {
            out.push(joint_pos[i0 * joints + j] * (1.0 - a) + joint_pos[i1 * joints + j] * a);
        }
    }
    Some(out)
}

/// The distance of two episodes in joint space: the root mean square, over the common time
/// base (each episode's duration mapped onto [0, 1]) and the joints, of the difference of their
/// resampled joint positions, rad. Zero for the same motion played at any speed.
pub fn joint_distance(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len()).max(1);
    let ss: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
    (ss / n as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_keeps_the_ends_and_interpolates_between() {
        // One joint moving 0, 1, 2 over three frames: the samples run evenly from 0 to 2.
        let r = resampled_joints(&[0.0, 1.0, 2.0], 1).expect("frames");
        assert_eq!(r.len(), DISTANCE_SAMPLES);
        assert_eq!((r[0], r[DISTANCE_SAMPLES - 1]), (0.0, 2.0));
        let step = 2.0 / (DISTANCE_SAMPLES - 1) as f64;
        assert!(r.windows(2).all(|w| (w[1] - w[0] - step).abs() < 1e-12));
        // A constant offset of 0.1 rad on every joint and sample is a distance of 0.1.
        let b: Vec<f64> = r.iter().map(|x| x + 0.1).collect();
        assert!((joint_distance(&r, &b) - 0.1).abs() < 1e-12);
        assert!(resampled_joints(&[], 1).is_none());
    }
}
