//! The knot sequence and contact phases of an expanded plan.
//!
//! Mode `k` has an interior knot; every boundary `k-1 → k` has a switching knot whose contacts
//! are those of both modes (a lifted contact is still in place, a made one is already in
//! place). A phase is a run of knots over which one channel keeps one non-free value; it
//! becomes one set of decision variables (DESIGN.md section 5).

use scenes::{ContactValue, Mode};

/// Where a knot sits in the plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KnotKind {
    /// Inside mode `mode`.
    Interior,
    /// At the switch from mode `mode - 1` into mode `mode`.
    Switch,
}

/// One knot: its mode, kind and the contact value of every channel there.
#[derive(Clone, Debug)]
pub struct Knot {
    /// The mode (for a switch: the mode being entered).
    pub mode: usize,
    /// Interior or switch.
    pub kind: KnotKind,
    /// Effective value per channel.
    pub values: Vec<ContactValue>,
}

/// A run of knots over which `channel` holds `value`.
#[derive(Clone, Debug)]
pub struct Phase {
    /// Channel index.
    pub channel: usize,
    /// The contact value.
    pub value: ContactValue,
    /// Knot indices, increasing.
    pub knots: Vec<usize>,
}

/// Knots and phases of a plan prefix.
#[derive(Clone, Debug)]
pub struct Layout {
    /// Knots in time order.
    pub knots: Vec<Knot>,
    /// Contact phases.
    pub phases: Vec<Phase>,
    /// `knot_phase[k][c]`: the phase of channel `c` at knot `k`.
    pub knot_phase: Vec<Vec<Option<usize>>>,
}

impl Layout {
    /// Whether `channel`'s value at knot `k` differs from its value inside the mode before
    /// (the contact is made, changed or lifted in knot `k`'s mode); false in mode 0.
    pub fn changes_at(&self, k: usize, channel: usize) -> bool {
        let knot = &self.knots[k];
        if knot.mode == 0 {
            return false;
        }
        self.knots
            .iter()
            .rev()
            .find(|b| b.mode == knot.mode - 1 && b.kind == KnotKind::Interior)
            .is_some_and(|b| b.values[channel] != knot.values[channel])
    }
}

/// The value of a channel at the switch between two modes.
fn switch_value(a: ContactValue, b: ContactValue) -> ContactValue {
    match (a.is_free(), b.is_free()) {
        (_, true) => a,
        _ => b,
    }
}

/// Builds the layout of `modes` (the plan prefix to solve): one interior knot per mode.
pub fn layout(modes: &[Mode]) -> Layout {
    layout_with(modes, &vec![1; modes.len()])
}

/// Builds the layout of `modes` with `interior[k]` interior knots after mode `k`'s switch.
pub fn layout_with(modes: &[Mode], interior: &[usize]) -> Layout {
    let nc = modes.first().map_or(0, |m| m.values.len());
    let mut knots = Vec::new();
    for (k, m) in modes.iter().enumerate() {
        if k > 0 {
            let prev = &modes[k - 1];
            let values = prev
                .values
                .iter()
                .zip(&m.values)
                .map(|(a, b)| switch_value(*a, *b))
                .collect();
            knots.push(Knot {
                mode: k,
                kind: KnotKind::Switch,
                values,
            });
        }
        for _ in 0..interior.get(k).copied().unwrap_or(1) {
            knots.push(Knot {
                mode: k,
                kind: KnotKind::Interior,
                values: m.values.clone(),
            });
        }
    }
    let mut phases: Vec<Phase> = Vec::new();
    let mut knot_phase = vec![vec![None; nc]; knots.len()];
    let mut open: Vec<Option<usize>> = vec![None; nc];
    for (ki, knot) in knots.iter().enumerate() {
        for c in 0..nc {
            let v = knot.values[c];
            if v.is_free() {
                open[c] = None;
                continue;
            }
            let p = match open[c] {
                Some(p) if phases[p].value == v => p,
                _ => {
                    phases.push(Phase {
                        channel: c,
                        value: v,
                        knots: Vec::new(),
                    });
                    phases.len() - 1
                }
            };
            phases[p].knots.push(ki);
            open[c] = Some(p);
            knot_phase[ki][c] = Some(p);
        }
    }
    Layout {
        knots,
        phases,
        knot_phase,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mode(v: &[ContactValue]) -> Mode {
        Mode { values: v.to_vec() }
    }

    #[test]
    fn a_step_keeps_the_standing_foot_in_one_phase() {
        let floor = ContactValue::Env { env_id: 1 };
        let free = ContactValue::Free;
        let modes = [
            mode(&[floor, floor]),
            mode(&[floor, free]),
            mode(&[floor, floor]),
        ];
        let l = layout(&modes);
        assert_eq!(l.knots.len(), 5);
        assert_eq!(l.knots[1].kind, KnotKind::Switch);
        // Left foot: one phase over all five knots. Right: lifted at the first switch (still
        // in place there), placed anew at the second switch (already in place there).
        let left: Vec<_> = l.phases.iter().filter(|p| p.channel == 0).collect();
        let right: Vec<_> = l.phases.iter().filter(|p| p.channel == 1).collect();
        assert_eq!(left.len(), 1);
        assert_eq!(left[0].knots, [0, 1, 2, 3, 4]);
        assert_eq!(
            right.iter().map(|p| p.knots.clone()).collect::<Vec<_>>(),
            [vec![0, 1], vec![3, 4]]
        );
    }

    #[test]
    fn a_direct_change_of_contact_starts_a_new_phase_at_the_switch() {
        let a = ContactValue::Env { env_id: 1 };
        let b = ContactValue::Env { env_id: 2 };
        let l = layout(&[mode(&[a]), mode(&[b])]);
        assert_eq!(l.phases.len(), 2);
        assert_eq!(l.phases[1].knots, [1, 2]);
    }
}
