//! Feature statistics as LeRobot computes them (`lerobot.datasets.compute_stats`): per episode
//! min, max, mean, std, count and the quantiles q01, q10, q50, q90, q99 of every channel of the
//! feature's last axis (all other axes, frames included, are reduced), stored in the episodes
//! table as `stats/<feature>/<stat>`; over the dataset, the same aggregation as LeRobot's
//! `aggregate_stats` (count-weighted means, the parallel variance, count-weighted quantiles),
//! stored in `meta/stats.json`.

use serde_json::{Value, json};

/// LeRobot's quantile keys and levels (`DEFAULT_QUANTILES`).
pub const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// The statistics of one feature, one value per channel.
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureStats {
    /// Frames.
    pub count: u64,
    /// Per channel, the smallest value.
    pub min: Vec<f64>,
    /// Per channel, the largest value.
    pub max: Vec<f64>,
    /// Per channel, the mean.
    pub mean: Vec<f64>,
    /// Per channel, the population standard deviation.
    pub std: Vec<f64>,
    /// Per channel, the quantiles of [`QUANTILES`], in that order.
    pub quantiles: [Vec<f64>; 5],
}

impl FeatureStats {
    /// The statistics of one episode's `values` (row-major, `channels` per row) over `frames`
    /// frames. The quantiles are exact inverse-CDF values (the smallest value whose share of
    /// samples at or below it reaches the level), the quantity LeRobot's 5000-bin histograms
    /// approximate. `None` when there are no values or `channels` does not divide them.
    pub fn of(values: &[f64], channels: usize, frames: u64) -> Option<FeatureStats> {
        if channels == 0 || values.is_empty() || values.len() % channels != 0 {
            return None;
        }
        let rows = values.len() / channels;
        let mut column = Vec::with_capacity(rows);
        let mut s = FeatureStats {
            count: frames,
            min: Vec::with_capacity(channels),
            max: Vec::with_capacity(channels),
            mean: Vec::with_capacity(channels),
            std: Vec::with_capacity(channels),
            quantiles: Default::default(),
        };
        for c in 0..channels {
            column.clear();
            column.extend(values.iter().skip(c).step_by(channels).copied());
            let n = column.len() as f64;
            let mean = column.iter().sum::<f64>() / n;
            let var = column.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
            column.sort_by(f64::total_cmp);
            s.min.push(column[0]);
            s.max.push(column[column.len() - 1]);
            s.mean.push(mean);
            s.std.push(var.sqrt());
            for (k, &(_, q)) in QUANTILES.iter().enumerate() {
                let rank = (q * n).ceil() as usize;
                s.quantiles[k].push(column[rank.clamp(1, column.len()) - 1]);
            }
        }
        Some(s)
    }

    /// The named statistics in LeRobot's key order, each a vector (count as a float).
    pub fn named(&self) -> Vec<(&'static str, Vec<f64>)> {
        let mut v = vec![
            ("min", self.min.clone()),
            ("max", self.max.clone()),
            ("mean", self.mean.clone()),
            ("std", self.std.clone()),
            ("count", vec![self.count as f64]),
        ];
        for (k, &(name, _)) in QUANTILES.iter().enumerate() {
            v.push((name, self.quantiles[k].clone()));
        }
        v
    }

    /// The `meta/stats.json` entry.
    pub fn json(&self) -> Value {
        let mut m = serde_json::Map::new();
        for (name, v) in self.named() {
            let value = if name == "count" {
                json!([self.count])
            } else {
                json!(v)
            };
            m.insert(name.to_string(), value);
        }
        Value::Object(m)
    }
}

/// LeRobot's `aggregate_stats` of one feature over episodes, kept as running sums so that a
/// dataset of any size aggregates in constant memory.
#[derive(Clone, Debug, Default)]
pub struct Aggregate {
    count: u64,
    min: Vec<f64>,
    max: Vec<f64>,
    /// Σ count · mean.
    sum: Vec<f64>,
    /// Σ count · (std² + mean²): the variance of the union follows from it and the mean.
    sum_sq: Vec<f64>,
    /// Σ count · quantile.
    sum_q: [Vec<f64>; 5],
}

impl Aggregate {
    /// Adds one episode's statistics (of the same channels as the earlier ones; others are
    /// refused with a message).
    pub fn add(&mut self, s: &FeatureStats) -> Result<(), String> {
        let k = s.mean.len();
        if self.count == 0 {
            *self = Aggregate {
                count: 0,
                min: vec![f64::INFINITY; k],
                max: vec![f64::NEG_INFINITY; k],
                sum: vec![0.0; k],
                sum_sq: vec![0.0; k],
                sum_q: std::array::from_fn(|_| vec![0.0; k]),
            };
        } else if k != self.sum.len() {
            return Err(format!(
                "statistics of {k} channels added to ones of {}",
                self.sum.len()
            ));
        }
        let c = s.count as f64;
        self.count += s.count;
        for j in 0..k {
            self.min[j] = self.min[j].min(s.min[j]);
            self.max[j] = self.max[j].max(s.max[j]);
            self.sum[j] += c * s.mean[j];
            self.sum_sq[j] += c * (s.std[j] * s.std[j] + s.mean[j] * s.mean[j]);
            for (q, sq) in self.sum_q.iter_mut().enumerate() {
                sq[j] += c * s.quantiles[q][j];
            }
        }
        Ok(())
    }

    /// The aggregate, `None` before the first episode.
    pub fn stats(&self) -> Option<FeatureStats> {
        if self.count == 0 {
            return None;
        }
        let n = self.count as f64;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std = self
            .sum_sq
            .iter()
            .zip(&mean)
            .map(|(q, m)| (q / n - m * m).max(0.0).sqrt())
            .collect();
        Some(FeatureStats {
            count: self.count,
            min: self.min.clone(),
            max: self.max.clone(),
            mean,
            std,
            quantiles: std::array::from_fn(|q| self.sum_q[q].iter().map(|s| s / n).collect()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_inverse_cdf_values_per_channel() {
        // Channel 0 is 1..=100, channel 1 its negation: the q-quantile of 1..=100 is the
        // smallest k with k / 100 >= q.
        let values: Vec<f64> = (1..=100).flat_map(|k| [k as f64, -(k as f64)]).collect();
        let s = FeatureStats::of(&values, 2, 100).expect("stats");
        assert_eq!(s.min, vec![1.0, -100.0]);
        assert_eq!(s.max, vec![100.0, -1.0]);
        assert_eq!(s.mean, vec![50.5, -50.5]);
        assert_eq!(
            s.quantiles.iter().map(|q| q[0]).collect::<Vec<_>>(),
            vec![1.0, 10.0, 50.0, 90.0, 99.0]
        );
        // For the negation the k-th smallest is -(101 - k).
        assert_eq!(s.quantiles[1][1], -91.0);
        // The population std of 1..=100 is sqrt((100² - 1) / 12).
        assert!((s.std[0] - (9999.0f64 / 12.0).sqrt()).abs() < 1e-12);
        assert!(FeatureStats::of(&values, 3, 100).is_none());
    }

    #[test]
    fn the_aggregate_of_two_halves_has_the_whole_mean_and_std() {
        let all: Vec<f64> = (0..10).map(|k| (k * k) as f64).collect();
        let whole = FeatureStats::of(&all, 1, 10).expect("stats");
        let mut a = Aggregate::default();
        a.add(&FeatureStats::of(&all[..4], 1, 4).expect("stats"))
            .expect("add");
        a.add(&FeatureStats::of(&all[4..], 1, 6).expect("stats"))
            .expect("add");
        let agg = a.stats().expect("aggregate");
        assert_eq!((agg.count, agg.min[0], agg.max[0]), (10, 0.0, 81.0));
        assert!((agg.mean[0] - whole.mean[0]).abs() < 1e-12);
        assert!((agg.std[0] - whole.std[0]).abs() < 1e-12);
        // Quantiles aggregate as LeRobot's do: count-weighted means of the parts'.
        let q50 = (4.0 * 1.0 + 6.0 * 36.0) / 10.0;
        assert!((agg.quantiles[2][0] - q50).abs() < 1e-12);
        assert!(
            a.add(&FeatureStats::of(&[1.0, 2.0], 2, 1).expect("stats"))
                .is_err()
        );
    }
}
