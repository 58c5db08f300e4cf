//! The evaluation fingerprint: a hash of the evaluations of a fixed genome set in both profiles.
//!
//! Workers send it in Hello and the master refuses a mismatch, so a cluster
//! whose machines compute different bits (another libm, another compiler's
//! float code) can never fork a run's history (`docs/design.md`, "Determinism").

use sha2::{Digest, Sha256};

use crate::evaluate::{Evaluation, evaluate};
use crate::names::{Domain, Method, ProfileKind};
use crate::sample::sample_genome;

/// Seed of the fingerprint's genome set.
pub const FINGERPRINT_SEED: u64 = 0x4D42_4E45_4154; // "MBNEAT"
/// Hidden neurons in the fingerprint genomes (exercises every activation over the set).
pub const FINGERPRINT_HIDDEN: usize = 3;

/// Feeds every bit of an evaluation into the hash.
pub fn hash_evaluation(h: &mut Sha256, e: &Evaluation) {
    h.update(e.fitness.to_bits().to_le_bytes());
    for env in &e.envs {
        h.update(env.score.to_bits().to_le_bytes());
        h.update(env.steps.to_le_bytes());
        for r in &env.robots {
            for &s in &r.brain_steps {
                h.update(s.to_le_bytes());
            }
            h.update(r.collisions.to_le_bytes());
            for v in r.final_pose {
                h.update(v.to_bits().to_le_bytes());
            }
        }
    }
}

/// The fingerprint: the first 16 hex digits of SHA-256 over the evaluations
/// of one sample genome per domain and method, in both profiles.
pub fn fingerprint() -> String {
    let mut h = Sha256::new();
    for &profile in ProfileKind::ALL {
        for &domain in Domain::ALL {
            for &method in Method::ALL {
                let g = sample_genome(domain, method, FINGERPRINT_SEED, FINGERPRINT_HIDDEN);
                let e =
                    evaluate(&g, domain, method, profile, false).expect("sample genomes are valid");
                hash_evaluation(&mut h, &e);
            }
        }
    }
    let digest = h.finalize();
    digest[..8].iter().map(|b| format!("{b:02x}")).collect()
}
