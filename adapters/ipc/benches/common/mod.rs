//! What the round-trip benches share: their command line, the machine's
//! load and percentiles of round-trip times.

use std::time::Instant;

/// The value after `name` on the command line, if given.
pub fn arg(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .cloned()
}

/// The load average over 1, 5 and 15 minutes, as `/proc/loadavg` says.
pub fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".to_owned())
}

/// Percentiles of round-trip times, µs.
pub struct Summary {
    /// The median.
    pub p50: f64,
    /// The 99th percentile.
    pub p99: f64,
    /// The mean.
    pub mean: f64,
}

/// Percentiles of round-trip times given in ns.
pub fn summarise(mut ns: Vec<u64>) -> Summary {
    ns.sort_unstable();
    let at = |q: f64| {
        let k = ((ns.len() as f64 - 1.0) * q).round() as usize;
        ns.get(k).copied().unwrap_or(0) as f64 / 1e3
    };
    let mean = ns.iter().sum::<u64>() as f64 / ns.len().max(1) as f64 / 1e3;
    Summary {
        p50: at(0.50),
        p99: at(0.99),
        mean,
    }
}

/// ns since `t`.
pub fn elapsed_ns(t: Instant) -> u64 {
    u64::try_from(t.elapsed().as_nanos()).unwrap_or(u64::MAX)
}
