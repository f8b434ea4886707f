//! The LLM-reply parser on arbitrary bytes: never a panic, and whatever it
//! accepts is consistent with the prompt it was given.
#![no_main]

use ctrail_core::parse::{ParseConfig, Reply, parse_reply};
use libfuzzer_sys::fuzz_target;

const EGO: u32 = 659;
const NEIGHBOURS: [u32; 4] = [992, 712, 3, 40];

fuzz_target!(|data: &[u8]| {
    let config = ParseConfig::default();
    let Ok(reply) = parse_reply::<32>(data, EGO, &NEIGHBOURS, &config) else {
        return;
    };
    check(&reply);
    // A smaller capacity changes what fits, never whether it is safe.
    if let Ok(small) = parse_reply::<2>(data, EGO, &NEIGHBOURS, &config) {
        assert!(small.pairs().len() <= 2);
        assert_eq!(small.action, reply.action);
    }
});

fn check<const T: usize>(reply: &Reply<T>) {
    let pairs = reply.pairs();
    assert!(pairs.len() <= T);
    for (k, p) in pairs.iter().enumerate() {
        assert!(
            NEIGHBOURS.contains(&p.vehicle),
            "pair for an unprompted vehicle"
        );
        assert!(
            pairs.iter().skip(k + 1).all(|q| q.vehicle != p.vehicle),
            "one vehicle in two pairs"
        );
        assert_eq!(reply.relation_of(p.vehicle), Some(p.relation));
    }
}
