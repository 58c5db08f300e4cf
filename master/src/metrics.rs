//! Prometheus metrics (`master serve --metrics ADDR`): evaluations,
//! robot-steps, live leases, requeues, stale and duplicate results, workers
//! and each run's generation, refreshed from the scheduler twice a second;
//! the lease round-trip histogram (`mbh_lease_rtt_seconds`, a summary with
//! quantiles) is recorded by the scheduler as results arrive.

use std::net::SocketAddr;

use crate::scheduler::Scheduler;

/// Installs the Prometheus exporter on `addr` (text format at any path).
pub fn install(addr: SocketAddr) -> Result<(), String> {
    metrics_exporter_prometheus::PrometheusBuilder::new()
        .with_http_listener(addr)
        .install()
        .map_err(|e| e.to_string())
}

/// Publishes the scheduler's state.
pub fn record(s: &Scheduler) {
    let c = &s.counters;
    metrics::counter!("mbh_evaluations_total").absolute(c.evaluations);
    metrics::counter!("mbh_robot_steps_total").absolute(c.robot_steps);
    metrics::counter!("mbh_requeues_total").absolute(c.requeues);
    metrics::counter!("mbh_stale_results_total").absolute(c.stale_results);
    metrics::counter!("mbh_rejects_total").absolute(c.rejects);
    metrics::counter!("mbh_invalid_results_total").absolute(c.invalid_results);
    metrics::counter!("mbh_duplicate_evaluations_total").absolute(c.duplicate_evaluations);
    metrics::counter!("mbh_audits_sent_total").absolute(c.audits_sent);
    metrics::counter!("mbh_audits_agreed_total").absolute(c.audits_agreed);
    metrics::counter!("mbh_audits_disagreed_total").absolute(c.audits_disagreed);
    metrics::counter!("mbh_audits_skipped_total").absolute(c.audits_skipped);
    metrics::counter!("mbh_quarantines_total").absolute(c.quarantines);
    metrics::counter!("mbh_reevaluations_total").absolute(c.reevaluations);
    metrics::counter!("mbh_generations_total").absolute(c.generations_applied);
    metrics::gauge!("mbh_quarantined_workers").set(s.quarantined().count() as f64);
    metrics::gauge!("mbh_live_leases").set(s.live_leases() as f64);
    metrics::gauge!("mbh_workers").set(s.workers().count() as f64);
    let (mut running, mut paused) = (0, 0);
    for id in s.run_ids() {
        if let Some(r) = s.run(id) {
            metrics::gauge!("mbh_run_generation", "run" => id.to_string())
                .set(r.generation() as f64);
            if r.paused.is_some() {
                paused += 1
            } else {
                running += 1
            }
        }
    }
    metrics::gauge!("mbh_runs", "state" => "running").set(running as f64);
    metrics::gauge!("mbh_runs", "state" => "paused").set(paused as f64);
}
