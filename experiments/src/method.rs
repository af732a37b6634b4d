//! What was trained or evaluated, as a type rather than a string.

use mahppo::Algo;

/// The policies the report knows, in the report's order: the paper's three, then ours.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Kind {
    /// MAHPPO-AM, trained.
    Mahppo,
    /// HPPO, trained.
    Hppo,
    /// MAHPPO-AM's networks, never trained.
    Exploration,
    /// Uniformly random valid actions.
    Random,
    /// swarm-env's k-means heuristic.
    Heuristic,
    /// The k-means heuristic circling its centroids instead of hovering.
    HeuristicLoiter,
}

impl Kind {
    /// Every kind, in report order.
    pub const ALL: [Kind; 6] = [
        Kind::Mahppo,
        Kind::Hppo,
        Kind::Exploration,
        Kind::Random,
        Kind::Heuristic,
        Kind::HeuristicLoiter,
    ];

    /// The name in files (`summary.json`'s `method`, `[mahppo] algo`).
    pub fn name(self) -> &'static str {
        match self {
            Kind::Mahppo => "mahppo",
            Kind::Hppo => "hppo",
            Kind::Exploration => "exploration",
            Kind::Random => "random",
            Kind::Heuristic => "heuristic",
            Kind::HeuristicLoiter => "heuristic-loiter",
        }
    }

    /// The paper's name.
    pub fn display_name(self) -> &'static str {
        match self {
            Kind::Mahppo => "MAHPPO-AM",
            Kind::Hppo => "HPPO",
            Kind::Exploration => "Exploration",
            Kind::Random => "Random",
            Kind::Heuristic => "Heuristic",
            Kind::HeuristicLoiter => "Heuristic-loiter",
        }
    }

    /// Whether it is one of the learning methods' networks (trained or not).
    pub fn is_learned(self) -> bool {
        matches!(self, Kind::Mahppo | Kind::Hppo | Kind::Exploration)
    }
}

impl From<Algo> for Kind {
    fn from(algo: Algo) -> Self {
        match algo {
            Algo::Mahppo => Kind::Mahppo,
            Algo::Hppo => Kind::Hppo,
            Algo::Exploration => Kind::Exploration,
        }
    }
}

/// A policy and how its actions were taken. Ordered as the report lists them: by kind, the
/// sampled evaluation right after the deterministic one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Method {
    /// Which policy.
    pub kind: Kind,
    /// Actions sampled from the policy's distributions (as in training) rather than their mode.
    pub sampled: bool,
}

impl Method {
    /// The deterministic evaluation (or training run) of `kind`.
    pub const fn of(kind: Kind) -> Self {
        Self {
            kind,
            sampled: false,
        }
    }

    /// `summary.json`'s `method` name with its `stochastic` flag; `None` for a name this build
    /// does not know.
    pub fn parse(name: &str, sampled: bool) -> Option<Self> {
        let kind = Kind::ALL.into_iter().find(|k| k.name() == name)?;
        Some(Self { kind, sampled })
    }

    /// `MAHPPO-AM`, `MAHPPO-AM (sampled)`, ...
    pub fn display_name(&self) -> String {
        if self.sampled {
            format!("{} (sampled)", self.kind.display_name())
        } else {
            self.kind.display_name().to_string()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn methods_sort_in_report_order_with_sampling_after_the_mode() {
        let mut all: Vec<Method> = Kind::ALL
            .into_iter()
            .flat_map(|k| {
                [
                    Method {
                        kind: k,
                        sampled: true,
                    },
                    Method::of(k),
                ]
            })
            .collect();
        all.reverse();
        all.sort();
        let names: Vec<String> = all.iter().map(Method::display_name).collect();
        assert_eq!(names[..3], ["MAHPPO-AM", "MAHPPO-AM (sampled)", "HPPO"]);
        assert_eq!(names.last().unwrap(), "Heuristic-loiter (sampled)");
        assert_eq!(
            Method::parse("hppo", true).unwrap().display_name(),
            "HPPO (sampled)"
        );
        assert_eq!(Method::parse("ppo", false), None);
        assert_eq!(Kind::from(Algo::Exploration), Kind::Exploration);
    }
}
