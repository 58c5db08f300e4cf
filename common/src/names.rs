//! The names users type for domains, methods and profiles, and their parsing.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// A name that is not one of the known domains, methods or profiles.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} '{given}' (expected one of: {expected})")]
pub struct UnknownName {
    /// "domain", "method" or "profile".
    pub what: &'static str,
    /// What was given.
    pub given: String,
    /// The accepted names, comma separated.
    pub expected: &'static str,
}

macro_rules! named_enum {
    ($(#[$m:meta])* $name:ident, $what:literal, $expected:literal,
     { $($(#[$vm:meta])* $var:ident => $s:literal $(| $alias:literal)*),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        pub enum $name {
            $($(#[$vm])* #[serde(rename = $s)] $var),+
        }

        impl $name {
            /// Every value, in the canonical order.
            pub const ALL: &'static [$name] = &[$($name::$var),+];

            /// The canonical name, as used on the command line and in TOML.
            pub fn as_str(self) -> &'static str {
                match self { $($name::$var => $s),+ }
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.as_str())
            }
        }

        impl FromStr for $name {
            type Err = UnknownName;
            fn from_str(s: &str) -> Result<Self, Self::Err> {
                match s {
                    $($s $(| $alias)* => Ok($name::$var),)+
                    _ => Err(UnknownName { what: $what, given: s.to_string(), expected: $expected }),
                }
            }
        }
    };
}

named_enum!(
    /// The four evaluation domains (`docs/spec/domains.md` sections 2 and 3).
    Domain, "domain", "team_patrol, lone_patrol, dual_task, two_rooms", {
        /// Three patrol robots in the plus maze, with a return signal (2a).
        TeamPatrol => "team_patrol",
        /// One patrol robot visiting W, E, N and home (2b).
        LonePatrol => "lone_patrol",
        /// Hallway navigation and foraging, averaged (3a).
        DualTask => "dual_task",
        /// Waypoints through two rooms joined by a hallway (3b).
        TwoRooms => "two_rooms",
    }
);

named_enum!(
    /// The eight methods (`docs/spec/evolution.md` section 3).
    Method, "method", "1M, SPG, MT, 2M, 3M, MMP, MMR, MMD", {
        /// One module, one brain.
        OneModule => "1M",
        /// Situational policy geometry: one module, extra CPPN input S.
        Spg => "SPG",
        /// Multitask: one module per task, chosen by the task division.
        Mt => "MT",
        /// Two modules with preference arbitration.
        TwoModules => "2M",
        /// Three modules with preference arbitration.
        ThreeModules => "3M",
        /// Module mutation, previous-output links (MM(P)).
        MmP => "MMP" | "MM(P)",
        /// Module mutation, random links (MM(R)).
        MmR => "MMR" | "MM(R)",
        /// Module mutation, duplicate links (MM(D)).
        MmD => "MMD" | "MM(D)",
    }
);

named_enum!(
    /// Evaluation fidelity profile (`docs/spec/domains.md` section 7).
    ProfileKind, "profile", "corrected, original", {
        /// f64 arithmetic, true pi, the original's bugs fixed (the default).
        Corrected => "corrected",
        /// Bit for bit the original experiment code, f32 where it used float.
        Original => "original",
    }
);

// Not derived: the macro above serves enums without a default too.
#[allow(clippy::derivable_impls)]
impl Default for ProfileKind {
    fn default() -> Self {
        ProfileKind::Corrected
    }
}

impl Domain {
    /// Whether the CPPN has the z input (robot index - 1): team patrol only
    /// (`docs/spec/evolution.md` section 1).
    pub fn has_z_input(self) -> bool {
        self == Domain::TeamPatrol
    }

    /// Whether the domain runs in the plus maze with patrol robots.
    pub fn is_patrol(self) -> bool {
        matches!(self, Domain::TeamPatrol | Domain::LonePatrol)
    }

    /// The S values of SPG's brains, one brain per value
    /// (`docs/spec/evolution.md` section 3, "Task divisions").
    pub fn spg_s_values(self) -> &'static [f64] {
        match self {
            Domain::TeamPatrol => &[-1.0, 1.0],
            Domain::LonePatrol => &[-1.0, 0.0, 1.0],
            Domain::DualTask | Domain::TwoRooms => &[0.0, 1.0],
        }
    }

    /// The number of tasks of the domain's task division, which is MT's
    /// module count: 3 legs' brains in lone patrol, 2 elsewhere
    /// (`docs/spec/evolution.md` section 3).
    pub fn mt_modules(self) -> usize {
        match self {
            Domain::LonePatrol => 3,
            _ => 2,
        }
    }

    /// Robots in the team (`docs/spec/domains.md` section 5).
    pub fn robots(self) -> usize {
        match self {
            Domain::TeamPatrol => 3,
            _ => 1,
        }
    }
}

/// How a robot's brains are chosen each step (`docs/spec/evolution.md` section 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arbitration {
    /// One brain, always acting (1M).
    Single,
    /// The domain's task division picks the acting brain; only it is activated (MT, SPG).
    TaskDivision,
    /// Every brain is activated; the highest preference output acts (2M, 3M, MM).
    Preference,
}

impl Method {
    /// Whether the method's modules have a preference output P.
    pub fn has_preference(self) -> bool {
        self.arbitration() == Arbitration::Preference
    }

    /// CPPN outputs per module, K: W, B (2) or W, B, P (3).
    pub fn outputs_per_module(self) -> usize {
        if self.has_preference() { 3 } else { 2 }
    }

    /// Whether the CPPN has the S input (SPG only).
    pub fn has_s_input(self) -> bool {
        self == Method::Spg
    }

    /// Whether module mutation can add modules (the MM methods).
    pub fn is_module_mutation(self) -> bool {
        matches!(self, Method::MmP | Method::MmR | Method::MmD)
    }

    /// How the acting brain is chosen.
    pub fn arbitration(self) -> Arbitration {
        match self {
            Method::OneModule => Arbitration::Single,
            Method::Spg | Method::Mt => Arbitration::TaskDivision,
            _ => Arbitration::Preference,
        }
    }

    /// Modules of an initial genome (`docs/spec/neat.md` 5.3): 1M/SPG 1, MT 2
    /// (lone patrol 3), 2M 2, 3M 3, MM 1.
    pub fn initial_modules(self, domain: Domain) -> usize {
        match self {
            Method::OneModule | Method::Spg => 1,
            Method::Mt => domain.mt_modules(),
            Method::TwoModules => 2,
            Method::ThreeModules => 3,
            Method::MmP | Method::MmR | Method::MmD => 1,
        }
    }

    /// The module count every genome of this method must have, or None when
    /// any count of at least one is allowed (MM).
    pub fn fixed_modules(self, domain: Domain) -> Option<usize> {
        if self.is_module_mutation() {
            None
        } else {
            Some(self.initial_modules(domain))
        }
    }
}
