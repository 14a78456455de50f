//! The ranking's keys against the order they stand for, and the counted ranks against a
//! sort, on every route the CPU runs.

use super::*;

#[test]
fn the_rank_key_orders_as_the_chained_comparison() {
    // Closing before diverging, then time to CPA in total_cmp's order (-0 before +0),
    // then distance: the order the rows were sorted in before the key existed.
    let ts: [f64; 8] = [-0.0, 0.0, 1e-300, 0.5, 3.0, 80.0, 300.0, f64::MAX];
    let ds: [f64; 6] = [0.0, 1e-12, 1.0, 5_000.0, 55_560.0, 1e300];
    let mut all = Vec::new();
    for &t in &ts {
        for &d in &ds {
            for diverging in [false, true] {
                all.push((diverging, t, d));
            }
        }
    }
    for a in &all {
        for b in &all {
            let chained =
                a.0.cmp(&b.0)
                    .then(a.1.total_cmp(&b.1))
                    .then(a.2.total_cmp(&b.2));
            let keyed = rank_key(a.0, a.1, a.2).cmp(&rank_key(b.0, b.1, b.2));
            assert_eq!(chained, keyed, "{a:?} against {b:?}");
        }
    }
}

#[test]
fn count_keys_never_order_against_the_rank_key() {
    // Times as `cpa` gives them (+0 diverging, up to the cap), and -0, which has none.
    let cap = 600.0;
    let ts = [-0.0, 0.0, 1e-300, 0.5, 80.0, 80.0 + 1e-13, 599.9, cap];
    let ds = [0.0, 1e-12, 1.0, 5_000.0, 5_000.0 + 1e-12, 55_560.0];
    let mut all = Vec::new();
    for &t in &ts {
        for &d in &ds {
            all.push((t, d));
        }
    }
    let mut distinct = 0;
    for &(ta, da) in &all {
        for &(tb, db) in &all {
            let ((ka, ok_a), (kb, ok_b)) = (count_key(ta, da, cap), count_key(tb, db, cap));
            assert_eq!(ok_a, ta.to_bits() != (-0.0f64).to_bits());
            if !(ok_a && ok_b) || ka == kb {
                continue;
            }
            distinct += 1;
            let ranked = rank_key(ta <= 0.0, ta, da).cmp(&rank_key(tb <= 0.0, tb, db));
            assert_eq!(ka.cmp(&kb), ranked, "({ta}, {da}) against ({tb}, {db})");
        }
    }
    assert!(distinct > 1000, "{distinct}");
    // At the cap, by distance; the cap before the diverging.
    assert!(count_key(cap, 1.0, cap).0 < count_key(cap, 2.0, cap).0);
    assert!(count_key(cap, 9e9, cap).0 < count_key(0.0, 0.0, cap).0);
}

#[test]
fn counted_ranks_are_the_sorted_places_and_ties_are_refused() {
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(9);
    for n in 0..=RANK_BY_COUNT_MAX {
        let keys: Vec<u64> = (0..n).map(|_| rand::Rng::random(&mut rng)).collect();
        let mut sorted = keys.clone();
        sorted.sort_unstable();
        let (mut scalar, mut wide) = (ranks(), ranks());
        assert!(counted_scalar(&keys, &mut scalar).is_some());
        for (k, &r) in keys.iter().zip(&scalar) {
            assert_eq!(sorted[usize::from(r)], *k);
        }
        // Every route the CPU runs counts the same ranks.
        for lanes in Lanes::all() {
            let r = Ranking {
                counts: keys.clone(),
                n,
                ..Ranking::with_routes(true, lanes)
            };
            assert!(r.counted(&mut wide).is_some(), "{lanes:?}");
            assert_eq!(wide[..n], scalar[..n], "{lanes:?}");
        }
        if n >= 2 {
            let mut tied = keys.clone();
            tied[n - 1] = tied[0];
            assert!(counted_scalar(&tied, &mut scalar).is_none());
            for lanes in Lanes::all() {
                let r = Ranking {
                    counts: tied.clone(),
                    n,
                    ..Ranking::with_routes(true, lanes)
                };
                assert!(r.counted(&mut wide).is_none(), "{lanes:?}");
            }
        }
    }
}
