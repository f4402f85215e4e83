//! Age of Information, paper eqs. (1) and (2).
//!
//! Eq. (1): `A_v(t) = 0` if v held an RB in slot t−1, else `A_v(t−1) + 1`. Rather than
//! incrementing every vehicle's age every slot, a vehicle stores the slot `s_v` from which its
//! age counts (`A_v(t) = t − s_v`): a grant in slot t sets `s_v = t + 1`, and the initial age
//! A_v(0) = a₀ is `s_v = −a₀`. Sums of ages over any set of vehicles are then
//! `count·t − Σ s_v`, which the BS view maintains incrementally, so no per-slot O(V) pass exists.
//! Eq. (2), the road AoI, is the sum of the ages of the CVs on the road.

/// The AoI of a vehicle whose age counts from `since`, at slot `t`, in slots (never negative).
#[inline]
pub fn age(t: u64, since: i64) -> u64 {
    (t as i64 - since).max(0) as u64
}

/// `s_v` after a grant in slot `t` (eq. 1: the age is 0 at slot t + 1).
#[inline]
pub fn since_after_grant(t: u64) -> i64 {
    t as i64 + 1
}

/// `s_v` for the initial age `a0` at slot `t0` (the vehicle's first slot).
#[inline]
pub fn since_initial(t0: u64, a0: u64) -> i64 {
    t0 as i64 - a0 as i64
}

/// The least mean AoI (slots) any scheduler can hold with `vehicles` active CVs and `rbs` RBs:
/// `(V/N − 1)/2`, reached by round-robin and max-age-first; 0 when every CV gets an RB each slot.
pub fn aoi_bound_slots(vehicles: usize, rbs: usize) -> f64 {
    if rbs == 0 {
        return f64::INFINITY;
    }
    ((vehicles as f64 / rbs as f64 - 1.0) / 2.0).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Replays eq. (1) literally next to the `since` form, for any grant pattern.
        #[test]
        fn the_since_form_follows_eq_1_exactly(a0 in 0u64..20, grants in proptest::collection::vec(any::<bool>(), 1..200)) {
            let mut literal = a0;
            let mut since = since_initial(0, a0);
            prop_assert_eq!(age(0, since), literal);
            for (t, &g) in grants.iter().enumerate() {
                let t = t as u64;
                if g { since = since_after_grant(t); }
                literal = if g { 0 } else { literal + 1 };
                prop_assert_eq!(age(t + 1, since), literal);
            }
        }
    }

    #[test]
    fn the_bound_for_the_paper_is_one_and_a_half_slots() {
        assert_eq!(aoi_bound_slots(40, 10), 1.5);
        assert_eq!(aoi_bound_slots(5, 10), 0.0);
    }
}
