//! The paper's analysis: statistics (and, as they land, figures, tables and replay).

pub mod stats;
