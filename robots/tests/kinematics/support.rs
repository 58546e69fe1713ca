//! Shared helpers: a seeded generator, random configurations and Rust-side evaluation.

use nalgebra::{Matrix3xX, Matrix6xX};
use robots::{CenterOfMass, Centroidal, Data, Jacobians, Model, ReferenceFrame};

/// SplitMix64: a seeded source of uniform samples so every run checks the same configurations.
pub struct Rng(pub u64);

impl Rng {
    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `n` random configurations and tangents of `model`, seeded.
pub fn random_pairs(model: &Model, seed: u64, n: usize) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut rng = Rng(seed);
    (0..n)
        .map(|_| {
            let mut q = vec![0.0; model.nq];
            robots::config::random(model, &mut || rng.uniform(), &mut q);
            let v = (0..model.nv).map(|_| 2.0 * rng.uniform() - 1.0).collect();
            (q, v)
        })
        .collect()
}

/// Every workspace, evaluated at one configuration.
pub struct Eval {
    pub data: Data,
    pub jac: Jacobians,
    pub com: CenterOfMass,
    pub cen: Centroidal,
}

impl Eval {
    pub fn new(model: &Model) -> Self {
        Eval {
            data: Data::new(model),
            jac: Jacobians::new(model),
            com: CenterOfMass::new(model),
            cen: Centroidal::new(model),
        }
    }

    pub fn at(&mut self, model: &Model, q: &[f64]) {
        robots::forward_kinematics(model, &mut self.data, q);
        robots::compute_joint_jacobians(model, &self.data, &mut self.jac);
        robots::com_jacobian(model, &self.data, &mut self.com);
        robots::centroidal_map(model, &self.data, &mut self.cen);
    }

    pub fn frame_jacobian(
        &self,
        model: &Model,
        frame: usize,
        rf: ReferenceFrame,
    ) -> Matrix6xX<f64> {
        let mut out = Matrix6xX::zeros(model.nv);
        robots::frame_jacobian(model, &self.data, &self.jac, frame, rf, &mut out);
        out
    }

    pub fn point_jacobian(
        &self,
        model: &Model,
        body: usize,
        p: &robots::spatial::Vec3,
    ) -> Matrix3xX<f64> {
        let mut out = Matrix3xX::zeros(model.nv);
        robots::point_jacobian(model, &self.jac, body, p, &mut out);
        out
    }
}

/// Largest absolute difference between a row-major nested list and a matrix.
pub fn max_diff_rows(
    rows: &serde_json::Value,
    m: &dyn Fn(usize, usize) -> f64,
    nrows: usize,
    ncols: usize,
) -> f64 {
    let mut worst: f64 = 0.0;
    let rows = rows.as_array().expect("rows");
    assert_eq!(rows.len(), nrows, "row count");
    for (i, row) in rows.iter().enumerate() {
        let row = row.as_array().expect("row");
        assert_eq!(row.len(), ncols, "column count");
        for (j, x) in row.iter().enumerate() {
            worst = worst.max((x.as_f64().expect("number") - m(i, j)).abs());
        }
    }
    worst
}
