//! Invariants of the trust core under arbitrary input (proptest): trust
//! stays in [0, 1] for every finite input, non-finite input is an error and
//! never a NaN, the parser never panics, and a seed fixes a Dirichlet draw.

use ctrail_core::config::Profile;
use ctrail_core::parse::{ParseConfig, Reply, parse_reply};
use ctrail_core::policy::{DirichletPolicy, PolicyConfig, sample_dirichlet};
use ctrail_core::rng::Pcg32;
use ctrail_core::trust::{
    self, FreshTrust, KinematicState, RelationVotes, TrustConfig, TrustError, TrustPair,
    TrustTable, UpdateMode,
};
use proptest::prelude::*;
use rand_core::SeedableRng;

fn unit(x: f32) -> bool {
    (0.0..=1.0).contains(&x)
}

fn finite() -> impl Strategy<Value = f32> + Clone {
    prop_oneof![
        -1.0e3f32..1.0e3,
        any::<f32>().prop_filter("finite", |x| x.is_finite())
    ]
}

fn non_finite() -> impl Strategy<Value = f32> {
    prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY)]
}

fn state(v: impl Strategy<Value = f32> + Clone) -> impl Strategy<Value = KinematicState> {
    (v.clone(), v.clone(), v, -8i32..8).prop_map(|(speed, accel, heading, lane)| KinematicState {
        speed,
        accel,
        heading,
        lane,
    })
}

proptest! {
    #[test]
    fn commonsense_trust_is_a_unit_value(counts in prop::array::uniform8(0u16..6), extra in 0u16..6, alpha in finite()) {
        let votes = RelationVotes::from_counts(counts);
        let m = counts.iter().sum::<u16>() + extra;
        let config = TrustConfig { alpha_llm: alpha, ..TrustConfig::default() };
        match trust::commonsense_trust(&votes, m, &config) {
            Ok(c) => prop_assert!(unit(c), "{c}"),
            Err(e) => prop_assert_eq!(e, TrustError::NoQueries),
        }
    }

    #[test]
    fn kinematic_trust_is_a_unit_value(p in state(finite()), o in state(finite())) {
        let c = trust::kinematic_trust(&p, &o, &TrustConfig::default());
        prop_assert!(c.is_ok_and(unit), "{c:?}");
    }

    #[test]
    fn kinematic_trust_refuses_non_finite(p in state(finite()), bad in non_finite(), which in 0usize..3) {
        let mut o = p;
        match which { 0 => o.speed = bad, 1 => o.accel = bad, _ => o.heading = bad }
        prop_assert_eq!(trust::kinematic_trust(&p, &o, &TrustConfig::default()), Err(TrustError::NonFinite));
    }

    #[test]
    fn gate_decay_and_scalar_trust_are_unit_values(a in finite(), b in finite(), kappa in finite(), eta in finite(), r in finite()) {
        let config = TrustConfig { kappa, eta, ..TrustConfig::default() };
        prop_assert!(trust::gate(a, b, &config).is_ok_and(unit));
        prop_assert!(trust::decay(r, &TrustConfig::default()).is_ok_and(unit));
        prop_assert!(trust::scalar_trust(&[a, b], r, &config).is_ok_and(unit));
    }

    #[test]
    fn gate_refuses_non_finite(a in finite(), bad in non_finite()) {
        let config = TrustConfig::default();
        prop_assert_eq!(trust::gate(a, bad, &config), Err(TrustError::NonFinite));
        prop_assert_eq!(trust::gate(bad, a, &config), Err(TrustError::NonFinite));
        prop_assert_eq!(trust::decay(bad, &config), Err(TrustError::NonFinite));
        prop_assert_eq!(trust::scalar_trust(&[a, bad], 1.0, &config), Err(TrustError::NonFinite));
    }

    #[test]
    fn the_table_holds_unit_values(cycles in prop::collection::vec((prop::collection::vec((0u32..12, finite(), finite()), 0..10), finite()), 1..8)) {
        let config = TrustConfig::default();
        let mut table: TrustTable<8> = TrustTable::new();
        for (observed, reward) in cycles {
            let mut fresh: Vec<FreshTrust> = Vec::new();
            for (id, llm, kin) in observed {
                if !fresh.iter().any(|f| f.id == id) {
                    fresh.push(FreshTrust { id, trust: TrustPair { llm, kin } });
                }
            }
            let before = table.clone();
            match table.update(&fresh, reward, UpdateMode::Adaptive, &config) {
                Ok(g) => prop_assert!(unit(g)),
                Err(e) => {
                    prop_assert_eq!(e, TrustError::TableFull);
                    prop_assert_eq!(&table, &before);
                }
            }
            for entry in table.iter() {
                prop_assert!(unit(entry.trust.llm) && unit(entry.trust.kin), "{entry:?}");
                prop_assert!(table.relation_trust(entry.id, &config).is_some_and(|c| c.is_ok_and(unit)));
            }
        }
    }

    #[test]
    fn the_table_refuses_non_finite(bad in non_finite()) {
        let mut table: TrustTable<4> = TrustTable::new();
        let fresh = [FreshTrust { id: 1, trust: TrustPair { llm: bad, kin: 0.5 } }];
        prop_assert_eq!(table.update(&fresh, 1.0, UpdateMode::Adaptive, &TrustConfig::default()), Err(TrustError::NonFinite));
        prop_assert!(table.is_empty());
    }

    #[test]
    fn the_parser_never_panics_on_bytes(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        let _ = parse_reply::<8>(&bytes, 659, &[992, 712], &ParseConfig::default());
    }

    #[test]
    fn the_parser_never_panics_on_reply_shaped_text(pieces in prop::collection::vec(prop_oneof![
        Just("Action:"), Just("**Relation:**"), Just("Relations :"), Just("action"), Just("\n"), Just("\r\n"),
        Just("```"), Just("("), Just(")"), Just("["), Just("]"), Just(","), Just("659"), Just("992"), Just("712"),
        Just("4294967296"), Just("ego"), Just("Vehicle "), Just("RightAhead"), Just("TopLeft"), Just("Faster"),
        Just("Turn-Left"), Just(" or "), Just(" and "), Just("- "), Just("1) "), Just("none"), Just("•"), Just(" "),
    ], 0..80)) {
        let text: String = pieces.concat();
        let reply: Result<Reply<4>, _> = parse_reply(text.as_bytes(), 659, &[992, 712], &ParseConfig::default());
        if let Ok(reply) = reply {
            prop_assert!(reply.pairs().len() <= 4);
            for pair in reply.pairs() {
                prop_assert!([992, 712].contains(&pair.vehicle));
            }
        }
    }

    #[test]
    fn a_seed_fixes_the_dirichlet_draw(alpha in prop::array::uniform5(0.01f32..20.0), seed in any::<u64>()) {
        let a = sample_dirichlet(&alpha, &mut Pcg32::seed_from_u64(seed));
        let b = sample_dirichlet(&alpha, &mut Pcg32::seed_from_u64(seed));
        prop_assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits));
        prop_assert!((a.iter().sum::<f32>() - 1.0).abs() < 1e-4);
        prop_assert!(a.iter().all(|x| unit(*x)));
        let policy = DirichletPolicy::with_alpha(alpha);
        let c = policy.pi(&mut Pcg32::seed_from_u64(seed), &PolicyConfig::for_profile(Profile::Paper));
        prop_assert_eq!(c.map(f32::to_bits), a.map(f32::to_bits));
    }
}
