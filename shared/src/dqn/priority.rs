//! Sum tree over replay slots for proportional prioritised experience replay
//! (Schaul et al. 2016, as used by Ape-X): slot i is drawn with probability
//! p_i / sum(p), at O(log n) per draw and per priority update.
//!
//! Leaves hold the slot priorities, padded with zeros up to a power of two so
//! every leaf sits at the same depth and a descent from the root visits
//! contiguous slot ranges. Each internal node is recomputed from its two
//! children on every update, never adjusted by a delta, so the total is always
//! exactly what a fresh build from the leaves gives and cannot drift.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::DqnError;

/// Sum tree (with a parallel max tree) over the priorities of `capacity` replay slots.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(try_from = "SumTreeData<Vec<f64>>")]
pub struct SumTree {
    capacity: usize,
    /// Leaves in the tree: `capacity` rounded up to a power of two.
    width: usize,
    /// Node i has children 2i and 2i + 1; the root is 1 and slot s is leaf `width + s`.
    sums: Vec<f64>,
    /// Same layout as `sums` but holding maxima, so the priority a new
    /// transition gets (the largest so far) costs O(1).
    maxs: Vec<f64>,
}

/// Wire form of [`SumTree`]: only the leaves, as every internal node follows
/// from them. Serialised from a borrowed slice, so saving copies no leaf.
#[derive(Serialize, Deserialize)]
struct SumTreeData<P> {
    capacity: usize,
    priorities: P,
}

impl Serialize for SumTree {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let priorities = &self.sums[self.width..self.width + self.capacity];
        SumTreeData {
            capacity: self.capacity,
            priorities,
        }
        .serialize(s)
    }
}

impl TryFrom<SumTreeData<Vec<f64>>> for SumTree {
    type Error = DqnError;

    fn try_from(d: SumTreeData<Vec<f64>>) -> Result<Self, DqnError> {
        let p = &d.priorities;
        // Checked before `new` so a forged capacity cannot force a huge allocation.
        let bad = p.iter().position(|x| !(x.is_finite() && *x >= 0.0));
        if d.capacity == 0 || p.len() != d.capacity || bad.is_some() {
            return Err(DqnError::Corrupt(format!(
                "sum tree: capacity {} with {} priorities, first invalid slot {bad:?}",
                d.capacity,
                p.len()
            )));
        }
        let mut t = Self::new(d.capacity)?;
        let w = t.width;
        t.sums[w..w + d.capacity].copy_from_slice(p);
        t.maxs[w..w + d.capacity].copy_from_slice(p);
        (1..w).rev().for_each(|i| t.pull(i));
        if !t.total().is_finite() {
            return Err(DqnError::Corrupt(
                "sum tree: priorities sum to infinity".into(),
            ));
        }
        Ok(t)
    }
}

impl SumTree {
    /// A tree of `capacity` slots, all at priority 0 (so none can be drawn yet).
    pub fn new(capacity: usize) -> Result<Self, DqnError> {
        let width = match capacity.checked_next_power_of_two() {
            Some(w) if capacity > 0 && w <= usize::MAX / 2 => w,
            _ => {
                return Err(DqnError::Config(format!(
                    "sum tree capacity {capacity} must be positive and addressable"
                )));
            }
        };
        let sums = vec![0.0; 2 * width];
        Ok(Self {
            capacity,
            width,
            maxs: sums.clone(),
            sums,
        })
    }

    /// Number of slots.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    fn check_slot(&self, slot: usize) -> Result<(), DqnError> {
        if slot < self.capacity {
            Ok(())
        } else {
            Err(DqnError::IndexOutOfRange {
                index: slot,
                len: self.capacity,
            })
        }
    }

    /// Sets slot `slot`'s priority; rejects an out-of-range slot, a negative
    /// or non-finite priority, and one that would make the total infinite.
    pub fn set(&mut self, slot: usize, priority: f64) -> Result<(), DqnError> {
        self.check_slot(slot)?;
        if !priority.is_finite() {
            return Err(DqnError::NonFinite { what: "priority" });
        }
        if priority < 0.0 {
            return Err(DqnError::Config(format!(
                "priority {priority} of slot {slot} is negative"
            )));
        }
        let old = self.get(slot);
        self.write(slot, priority);
        if !self.total().is_finite() {
            // Undo, so the tree stays usable: an infinite total would send
            // every draw to the same place.
            self.write(slot, old);
            return Err(DqnError::NonFinite {
                what: "priority total",
            });
        }
        Ok(())
    }

    fn write(&mut self, slot: usize, priority: f64) {
        let mut i = self.width + slot;
        self.sums[i] = priority;
        self.maxs[i] = priority;
        while i > 1 {
            i /= 2;
            self.pull(i);
        }
    }

    /// Recomputes node i from its children (never by delta, so nothing drifts).
    fn pull(&mut self, i: usize) {
        self.sums[i] = self.sums[2 * i] + self.sums[2 * i + 1];
        self.maxs[i] = self.maxs[2 * i].max(self.maxs[2 * i + 1]);
    }

    /// Priority of slot `slot`; panics if `slot >= capacity`.
    pub fn get(&self, slot: usize) -> f64 {
        // Without this a slot past the end would silently read a padded leaf.
        assert!(
            slot < self.capacity,
            "slot {slot} out of range for {} slots",
            self.capacity
        );
        self.sums[self.width + slot]
    }

    /// Sum of all priorities.
    pub fn total(&self) -> f64 {
        self.sums[1]
    }

    /// Largest priority stored (0 when all are 0).
    pub fn max(&self) -> f64 {
        self.maxs[1]
    }

    /// The slot whose cumulative range contains `mass` in [0, total). A mass
    /// outside that range (rounding, NaN) is clamped, so the slot returned
    /// always has a positive priority. Panics if the total is 0.
    pub fn find(&self, mass: f64) -> usize {
        assert!(self.total() > 0.0, "find on a sum tree of zero priorities");
        // `!(mass > 0)` also maps NaN to 0.
        let mut mass = if mass > 0.0 { mass } else { 0.0 };
        let mut i = 1;
        // Invariant: node i has a positive sum, so one child does too.
        while i < self.width {
            let left = self.sums[2 * i];
            // Enter the right child only if it holds mass, so a mass that
            // rounding pushed past this subtree's end lands on its last
            // positive leaf instead of a zero or padded one.
            if mass < left || self.sums[2 * i + 1] <= 0.0 {
                i *= 2;
            } else {
                mass -= left;
                i = 2 * i + 1;
            }
        }
        i - self.width
    }

    /// Replaces `slots` with `n` draws, the k-th uniform in [k T/n, (k+1) T/n)
    /// with T the total (lower variance than independent draws). Fails with
    /// `EmptyReplay` if the total is 0.
    pub fn sample_stratified<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        n: usize,
        slots: &mut Vec<usize>,
    ) -> Result<(), DqnError> {
        slots.clear();
        if self.total() <= 0.0 {
            return Err(DqnError::EmptyReplay);
        }
        let stratum = self.total() / n as f64;
        slots.extend((0..n).map(|k| self.find((k as f64 + rng.random::<f64>()) * stratum)));
        Ok(())
    }

    /// Replaces `out` with the importance-sampling weights of `slots`,
    /// w_i = (N P(i))^-beta / max_j w_j with P(i) = p_i / total, in (0, 1].
    /// The batch normalisation cancels N and the total, leaving
    /// (p_min / p_i)^beta, which is computed instead so that tiny
    /// probabilities cannot overflow. Fails on a slot out of range, a
    /// zero-priority slot (never drawn; its weight would be infinite) and a
    /// beta outside [0, 1].
    pub fn importance_weights(
        &self,
        slots: &[usize],
        beta: f64,
        out: &mut Vec<f32>,
    ) -> Result<(), DqnError> {
        out.clear();
        if !(0.0..=1.0).contains(&beta) {
            return Err(DqnError::Config(format!(
                "importance-sampling beta {beta} not in [0, 1]"
            )));
        }
        let mut p_min = f64::INFINITY;
        for &s in slots {
            self.check_slot(s)?;
            if self.get(s) <= 0.0 {
                return Err(DqnError::NonFinite {
                    what: "importance weight",
                });
            }
            p_min = p_min.min(self.get(s));
        }
        // The floor keeps a weight that underflows f32 inside (0, 1].
        let floor = f64::from(f32::MIN_POSITIVE);
        out.extend(
            slots
                .iter()
                .map(|&s| (p_min / self.get(s)).powf(beta).max(floor) as f32),
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const EXAMPLE: [f64; 5] = [1.0, 0.0, 3.0, 2.0, 4.0];

    fn tree(priorities: &[f64]) -> SumTree {
        let mut t = SumTree::new(priorities.len()).unwrap();
        for (s, &p) in priorities.iter().enumerate() {
            t.set(s, p).unwrap();
        }
        t
    }

    #[test]
    fn find_walks_cumulative_ranges_of_a_padded_tree() {
        let t = tree(&EXAMPLE);
        assert_eq!(
            (t.capacity(), t.total(), t.max(), t.get(2)),
            (5, 10.0, 4.0, 3.0)
        );
        let masses = [0.0, 0.5, 1.0, 3.99, 4.0, 5.99, 6.0, 9.9];
        assert_eq!(masses.map(|m| t.find(m)), [0, 0, 2, 2, 3, 3, 4, 4]);
        // Masses outside [0, total) clamp to the first or last positive slot,
        // never to one of the three padded leaves.
        let just_past = f64::from_bits(10f64.to_bits() + 1);
        assert_eq!(
            [10.0, just_past, 1e300, f64::INFINITY].map(|m| t.find(m)),
            [4; 4]
        );
        assert_eq!(
            [-1.0, -0.0, f64::NAN, f64::NEG_INFINITY].map(|m| t.find(m)),
            [0; 4]
        );
        assert!((0..=1100).all(|k| t.find(k as f64 * 0.01) != 1));
        // Zero-priority slots at either end are skipped too.
        let t = tree(&[1.0, 2.0, 0.0, 0.0, 0.0]);
        assert_eq!([2.9999, 3.0, 4.0].map(|m| t.find(m)), [1; 3]);
        assert_eq!(tree(&[0.0, 0.0, 0.0, 0.0, 7.0]).find(0.0), 4);
        assert_eq!(tree(&[2.5]).find(1.0), 0);
    }

    #[test]
    fn draws_are_proportional_to_priority() {
        let t = tree(&EXAMPLE);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = 100_000;
        let mut counts = [0usize; 5];
        for _ in 0..n {
            counts[t.find(rng.random::<f64>() * t.total())] += 1;
        }
        assert_eq!(counts[1], 0);
        // Chi-square over the 4 positive slots (3 degrees of freedom);
        // 16.27 is the 0.1% critical value.
        let expected = |s: usize| n as f64 * EXAMPLE[s] / t.total();
        let chi2: f64 = [0, 2, 3, 4]
            .map(|s| (counts[s] as f64 - expected(s)).powi(2) / expected(s))
            .iter()
            .sum();
        assert!(chi2 < 16.27, "chi2 {chi2}, counts {counts:?}");
        // One draw per stratum: each slot gets its share to within 2.
        let mut slots = Vec::new();
        t.sample_stratified(&mut rng, n, &mut slots).unwrap();
        assert_eq!(slots.len(), n);
        for s in 0..5 {
            let got = slots.iter().filter(|&&x| x == s).count() as f64;
            assert!((got - expected(s)).abs() <= 2.0, "slot {s}: {got}");
        }
        t.sample_stratified(&mut rng, 8, &mut slots).unwrap();
        assert_eq!(slots.len(), 8);
        assert!(
            slots.iter().all(|&s| t.get(s) > 0.0) && slots.is_sorted(),
            "{slots:?}"
        );
        let empty = SumTree::new(3).unwrap();
        assert_eq!(
            empty.sample_stratified(&mut rng, 4, &mut slots),
            Err(DqnError::EmptyReplay)
        );
        assert!(slots.is_empty());
    }

    #[test]
    fn many_updates_leave_no_drift() {
        let cap = 1000;
        let mut t = SumTree::new(cap).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..1_000_000 {
            // Some zeros and priorities over nine decades, as |TD error| spans.
            let p = 10f64.powf(rng.random_range(-6.0..3.0)) * f64::from(rng.random_bool(0.95));
            t.set(rng.random_range(0..cap), p).unwrap();
        }
        let leaves: Vec<f64> = (0..cap).map(|s| t.get(s)).collect();
        let exact: f64 = leaves.iter().sum();
        assert!(((t.total() - exact) / exact).abs() < 1e-9);
        // Bit for bit what a fresh build gives, which delta updates would not.
        assert_eq!(t, tree(&leaves));
        assert_eq!(t.max(), leaves.iter().copied().fold(0.0, f64::max));
    }

    #[test]
    fn max_follows_sets_that_lower_it() {
        let mut t = tree(&[5.0, 1.0, 3.0]);
        assert_eq!(t.max(), 5.0);
        for (slot, p, max) in [
            (0, 0.5, 3.0),
            (2, 0.0, 1.0),
            (1, 0.0, 0.5),
            (0, 0.0, 0.0),
            (2, 9.0, 9.0),
        ] {
            t.set(slot, p).unwrap();
            assert_eq!(t.max(), max, "after setting slot {slot} to {p}");
        }
    }

    #[test]
    fn importance_weights_match_the_formula() {
        let t = tree(&EXAMPLE);
        let mut w = Vec::new();
        let close = |w: &[f32], e: &[f32]| {
            w.len() == e.len() && w.iter().zip(e).all(|(a, b)| (a - b).abs() < 1e-6)
        };
        // N = 5, P = 0.1, 0.3, 0.4: (N P)^-0.5 = sqrt(2), sqrt(2/3), sqrt(1/2),
        // divided by the largest, sqrt(2).
        t.importance_weights(&[0, 2, 4, 0], 0.5, &mut w).unwrap();
        assert!(close(&w, &[1.0, 1.0 / 3f32.sqrt(), 0.5, 1.0]), "{w:?}");
        // Beta 1 gives p_min / p_i; beta 0 gives all ones.
        t.importance_weights(&[2, 4, 3], 1.0, &mut w).unwrap();
        assert!(close(&w, &[2.0 / 3.0, 0.5, 1.0]), "{w:?}");
        t.importance_weights(&[2, 4, 3], 0.0, &mut w).unwrap();
        assert_eq!(w, [1.0; 3]);
        assert!(t.importance_weights(&[1], 0.5, &mut w).is_err());
        let out_of_range = Err(DqnError::IndexOutOfRange { index: 5, len: 5 });
        assert_eq!(t.importance_weights(&[5], 0.5, &mut w), out_of_range);
        for beta in [-0.1, 1.5, f64::NAN] {
            assert!(t.importance_weights(&[0], beta, &mut w).is_err());
        }
    }

    #[test]
    fn bad_arguments_are_errors_and_leave_the_tree_alone() {
        assert!(SumTree::new(0).is_err() && SumTree::new(usize::MAX).is_err());
        let mut t = tree(&EXAMPLE);
        assert_eq!(
            t.set(5, 1.0),
            Err(DqnError::IndexOutOfRange { index: 5, len: 5 })
        );
        assert!(
            [-1.0, f64::NAN, f64::INFINITY]
                .iter()
                .all(|&p| t.set(0, p).is_err())
        );
        assert_eq!(t, tree(&EXAMPLE));
        t.set(0, f64::MAX).unwrap();
        assert!(t.set(2, f64::MAX).is_err(), "total would overflow");
        assert_eq!(t, tree(&[f64::MAX, 0.0, 3.0, 2.0, 4.0]));
    }

    #[test]
    fn serde_round_trip_and_tampered_wire_forms() {
        let cfg = bincode::config::standard();
        let t = tree(&EXAMPLE);
        let bytes = bincode::serde::encode_to_vec(&t, cfg).unwrap();
        let (back, _): (SumTree, _) = bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
        assert_eq!(back, t);
        let wire = |capacity, priorities: Vec<f64>| {
            bincode::serde::encode_to_vec(
                SumTreeData {
                    capacity,
                    priorities,
                },
                cfg,
            )
            .unwrap()
        };
        // Only the capacity and the leaves go on the wire.
        assert_eq!(bytes, wire(5, EXAMPLE.to_vec()));
        let tampered = [
            (5, vec![1.0, -1.0, 3.0, 2.0, 4.0]),
            (5, vec![1.0, f64::NAN, 3.0, 2.0, 4.0]),
            (5, vec![1.0, f64::INFINITY, 3.0, 2.0, 4.0]),
            (5, vec![1.0; 4]),
            (4, vec![1.0; 5]),
            (usize::MAX, vec![]),
            (0, vec![]),
            (2, vec![f64::MAX, f64::MAX]),
        ];
        for (cap, p) in tampered {
            let bytes = wire(cap, p.clone());
            let err = bincode::serde::decode_from_slice::<SumTree, _>(&bytes, cfg).unwrap_err();
            assert!(err.to_string().contains("sum tree"), "{cap} {p:?}: {err}");
        }
    }
}
