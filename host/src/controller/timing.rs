//! How promptly the controller answered the robot, counted without allocating: the
//! latency from a status's arrival to the command that answers it, as a histogram of
//! 10 µs bins, and the oldest sensor sample used. `pegctl run` prints it per run.

/// Width of a latency bin, µs.
const BIN_US: u64 = 10;
/// Bins: up to 20 ms (beyond: counted in the last).
const BINS: usize = 2_000;

/// Latency counts over a trial or a run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CycleTiming {
    counts: Box<[u32; BINS]>,
    cycles: u64,
    max_us: u64,
    late: u64,
    oldest_sample_us: u64,
    cycle_us: u64,
}

impl CycleTiming {
    /// Empty counts for a robot cycle of `cycle` s (a command answering its status
    /// more than one cycle late is counted late).
    pub fn new(cycle: f64) -> Self {
        Self {
            counts: Box::new([0; BINS]),
            cycles: 0,
            max_us: 0,
            late: 0,
            oldest_sample_us: 0,
            cycle_us: (cycle * 1e6).round() as u64,
        }
    }

    /// One cycle: the command went `latency_us` after its status; the sample it was
    /// made from was `sample_age_us` old (if there was one).
    pub fn record(&mut self, latency_us: u64, sample_age_us: Option<u64>) {
        let bin = ((latency_us / BIN_US) as usize).min(BINS - 1);
        self.counts[bin] = self.counts[bin].saturating_add(1);
        self.cycles += 1;
        self.max_us = self.max_us.max(latency_us);
        if latency_us > self.cycle_us {
            self.late += 1;
        }
        if let Some(age) = sample_age_us {
            self.oldest_sample_us = self.oldest_sample_us.max(age);
        }
    }

    /// Adds `other`'s counts (another trial of the same run).
    pub fn merge(&mut self, other: &CycleTiming) {
        for (a, b) in self.counts.iter_mut().zip(other.counts.iter()) {
            *a = a.saturating_add(*b);
        }
        self.cycles += other.cycles;
        self.max_us = self.max_us.max(other.max_us);
        self.late += other.late;
        self.oldest_sample_us = self.oldest_sample_us.max(other.oldest_sample_us);
    }

    /// Cycles counted.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Commands sent more than one cycle after their status.
    pub fn late(&self) -> u64 {
        self.late
    }

    /// The longest latency, µs.
    pub fn max_us(&self) -> u64 {
        self.max_us
    }

    /// The oldest sample a command was made from, µs.
    pub fn oldest_sample_us(&self) -> u64 {
        self.oldest_sample_us
    }

    /// The latency below which a fraction `q` of the cycles fell, µs, to the bin's upper
    /// edge (never above the maximum); 0 with no cycles.
    pub fn percentile(&self, q: f64) -> u64 {
        let want = (q.clamp(0.0, 1.0) * self.cycles as f64).ceil().max(1.0) as u64;
        let mut seen = 0u64;
        for (i, n) in self.counts.iter().enumerate() {
            seen += u64::from(*n);
            if seen >= want && self.cycles > 0 {
                return ((i as u64 + 1) * BIN_US).min(self.max_us);
            }
        }
        self.max_us
    }

    /// One line for a person.
    pub fn summary(&self) -> String {
        format!(
            "cycle latency (status → command): p50 {} µs, p99 {} µs, max {} µs over {} cycles; {} late (over one {} µs cycle); oldest sample used {} µs",
            self.percentile(0.5),
            self.percentile(0.99),
            self.max_us,
            self.cycles,
            self.late,
            self.cycle_us,
            self.oldest_sample_us
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_counts_and_merging_match_a_sorted_list() {
        let mut t = CycleTiming::new(0.008);
        let mut all = Vec::new();
        for i in 0..1000u64 {
            // A spread with a long tail, and two beyond the cycle.
            let us = match i {
                0 => 9_500,
                1 => 30_000,
                _ => 50 + (i * 37) % 400,
            };
            t.record(us, Some(i % 7 * 100));
            all.push(us);
        }
        all.sort_unstable();
        for q in [0.5, 0.9, 0.99] {
            let exact = all[(q * 1000.0) as usize - 1];
            let got = t.percentile(q);
            assert!(
                got >= exact && got <= exact + BIN_US,
                "q {q}: {got} vs {exact}"
            );
        }
        assert_eq!((t.cycles(), t.late(), t.max_us()), (1000, 2, 30_000));
        assert_eq!(t.oldest_sample_us(), 600);
        let mut merged = CycleTiming::new(0.008);
        merged.merge(&t);
        merged.merge(&t);
        assert_eq!((merged.cycles(), merged.late()), (2000, 4));
        assert_eq!(merged.percentile(0.5), t.percentile(0.5));
        assert_eq!(CycleTiming::new(0.008).percentile(0.5), 0);
    }
}
