//! Master-side cost of one generation of a paper-size run (reproduce,
//! checkpoint encode), the work the master does per generation besides
//! bookkeeping. cargo run --release -p master --example costs
use std::time::Instant;

use common::{Domain, Method, ProfileKind};
use master::evolve::evaluate_pending;
use master::neat::config::NeatConfig;
use master::run::Run;

fn main() -> anyhow::Result<()> {
    let (d, m) = (Domain::DualTask, Method::TwoModules);
    let mut run = Run::new(d, m, NeatConfig::paper(d), 1)?;
    for _ in 0..30 {
        let r = evaluate_pending(&run, ProfileKind::Corrected, 2);
        run.next_generation(r)?;
    }
    let r = evaluate_pending(&run, ProfileKind::Corrected, 2);
    let t = Instant::now();
    run.next_generation(r)?;
    let reproduce = t.elapsed();
    let t = Instant::now();
    let bytes = run.checkpoint_bytes();
    let encode = t.elapsed();
    let t = Instant::now();
    let _ = Run::restore_bytes(&bytes)?;
    let decode = t.elapsed();
    println!(
        "reproduce {reproduce:?}, checkpoint {} bytes encoded in {encode:?}, decoded in {decode:?}",
        bytes.len()
    );
    Ok(())
}
