//! Leases, batches, fair share across runs, fencing and retries, with no
//! networking: the Work service feeds it messages and forwards what it sends.
//!
//! A lease is one batch of one generation of one run, given to one worker
//! with a deadline. It ends by a Result (accepted only if its (lease,
//! attempt) is the live one: fencing), by the worker going away, or by the
//! deadline; the last two requeue the batch (infrastructure failures retry
//! without limit). A batch that workers Reject or answer invalidly on 3
//! different workers pauses its run. Results are stored by genome index, so
//! a generation is applied in genome order whatever the arrival order, and
//! only once every genome has exactly one accepted result.

use std::collections::{BTreeMap, BTreeSet, HashMap, VecDeque};
use std::time::{Duration, Instant};

use common::evaluate::MIN_FITNESS;
use common::{Domain, Method, ProfileKind};
use proto::{encoded, v1};
use tokio::sync::mpsc;

use crate::neat::population::EvalResult;
use crate::run::Run;

/// A batch failing on this many different workers pauses its run (docs/design.md).
pub const FAILURES_TO_PAUSE: usize = 3;
/// A worker silent for this many heartbeat intervals is gone (docs/design.md).
pub const MISSED_HEARTBEATS: u32 = 3;

/// The scheduler's knobs.
#[derive(Debug, Clone)]
pub struct SchedulerConfig {
    /// Heartbeat interval announced to workers.
    pub heartbeat: Duration,
    /// Shortest lease deadline (docs/design.md: at least 30 s).
    pub min_deadline: Duration,
    /// Deadline as a multiple of the batch's expected time.
    pub deadline_factor: f64,
    /// Seconds of work one batch should hold, once a worker's speed is known.
    pub batch_seconds: f64,
    /// Largest batch.
    pub max_batch: usize,
    /// Genomes in flight per worker slot (pipelining).
    pub in_flight_per_slot: usize,
}

impl Default for SchedulerConfig {
    fn default() -> Self {
        SchedulerConfig {
            heartbeat: Duration::from_secs(2),
            min_deadline: Duration::from_secs(30),
            deadline_factor: 4.0,
            batch_seconds: 0.25,
            max_batch: 64,
            in_flight_per_slot: 128,
        }
    }
}

/// What the scheduler sends a worker.
pub type Outbox = mpsc::Sender<Result<encoded::MasterMessage, tonic::Status>>;

#[derive(Debug, Clone)]
struct Batch {
    start: usize,
    end: usize,
    attempt: u32,
    failed_on: BTreeSet<u64>,
}

#[derive(Debug)]
struct Lease {
    run: u64,
    generation: u32,
    batch: Batch,
    worker: u64,
    deadline: Instant,
    issued: Instant,
}

/// One connected worker.
#[derive(Debug)]
pub struct WorkerEntry {
    /// Id given in Welcome.
    pub id: u64,
    /// Its name.
    pub name: String,
    /// Genomes it evaluates at once.
    pub slots: usize,
    /// Its code version.
    pub code_version: String,
    /// Connection time, Unix ms.
    pub connected_ms: i64,
    /// Evaluations it returned.
    pub evaluations: u64,
    /// Measured genomes per second per slot.
    pub rate: Option<f64>,
    outbox: Outbox,
    in_flight: usize,
    leases: BTreeSet<u64>,
    last_seen: Instant,
}

/// A run's evaluation state.
#[derive(Debug)]
pub struct RunSlot {
    /// Run id.
    pub id: u64,
    /// Domain, method and profile of every evaluation.
    pub domain: Domain,
    /// Method.
    pub method: Method,
    /// Profile.
    pub profile: ProfileKind,
    /// The run; None while its generation is being applied.
    pub run: Option<Run>,
    /// Paused with this reason.
    pub paused: Option<String>,
    generation: u32,
    genomes: Vec<prost::bytes::Bytes>,
    results: Vec<Option<EvalResult>>,
    received: usize,
    queue: VecDeque<Batch>,
}

impl RunSlot {
    /// The generation being evaluated (1 while the initial population is).
    pub fn generation(&self) -> u32 {
        self.generation
    }
}

/// Counters for metrics.
#[derive(Debug, Default, Clone)]
pub struct Counters {
    /// Accepted evaluations.
    pub evaluations: u64,
    /// Robot-steps of the accepted evaluations.
    pub robot_steps: u64,
    /// Results for a lease or attempt that is not live.
    pub stale_results: u64,
    /// Batches requeued (worker gone, deadline, reject, invalid).
    pub requeues: u64,
    /// Rejects.
    pub rejects: u64,
    /// Invalid results.
    pub invalid_results: u64,
    /// Evaluations that arrived for a genome already evaluated (never
    /// expected: a requeued batch's old lease is no longer live).
    pub duplicate_evaluations: u64,
}

/// What became of a Result.
#[derive(Debug, PartialEq)]
pub enum ResultOutcome {
    /// Stored; the generation is not complete yet.
    Accepted,
    /// Stored, and it completed the generation of this run.
    Completed(u64),
    /// Not the live (lease, attempt): ignored.
    Stale,
    /// Malformed: the batch is requeued and the worker must be closed.
    Invalid(String),
}

/// The scheduler.
#[derive(Debug, Default)]
pub struct Scheduler {
    /// Its knobs.
    pub config: SchedulerConfig,
    runs: BTreeMap<u64, RunSlot>,
    workers: BTreeMap<u64, WorkerEntry>,
    leases: HashMap<u64, Lease>,
    next_lease: u64,
    next_worker: u64,
    cursor: Option<u64>,
    /// Counters.
    pub counters: Counters,
}

impl Scheduler {
    /// A scheduler with the given knobs.
    pub fn new(config: SchedulerConfig) -> Scheduler {
        Scheduler {
            config,
            next_lease: 1,
            next_worker: 1,
            ..Scheduler::default()
        }
    }

    /// Starts scheduling a run's pending genomes.
    pub fn add_run(&mut self, id: u64, run: Run, profile: ProfileKind) {
        let mut slot = RunSlot {
            id,
            domain: run.domain(),
            method: run.method(),
            profile,
            run: None,
            paused: None,
            generation: 0,
            genomes: Vec::new(),
            results: Vec::new(),
            received: 0,
            queue: VecDeque::new(),
        };
        let genomes = Self::wire_pending(&run);
        Self::prepare(&mut slot, run, genomes);
        self.runs.insert(id, slot);
    }

    /// A run's pending genomes encoded for the wire, once, in pending order
    /// (what [`Scheduler::install`] takes; the caller encodes them off the
    /// lock, and every lease of them shares the bytes).
    pub fn wire_pending(run: &Run) -> Vec<prost::bytes::Bytes> {
        run.pending()
            .into_iter()
            .map(|(_, g)| encoded::encode_core_genome(g))
            .collect()
    }

    fn prepare(slot: &mut RunSlot, run: Run, genomes: Vec<prost::bytes::Bytes>) {
        slot.genomes = genomes;
        let n = slot.genomes.len();
        slot.generation = run.generation() + 1;
        slot.results = vec![None; n];
        slot.received = 0;
        slot.queue = VecDeque::from([Batch {
            start: 0,
            end: n,
            attempt: 0,
            failed_on: BTreeSet::new(),
        }]);
        slot.run = Some(run);
    }

    /// The run's slot.
    pub fn run(&self, id: u64) -> Option<&RunSlot> {
        self.runs.get(&id)
    }

    /// Ids of the runs being scheduled.
    pub fn run_ids(&self) -> Vec<u64> {
        self.runs.keys().copied().collect()
    }

    /// Stops scheduling a run; its live leases are revoked.
    pub fn remove_run(&mut self, id: u64) -> Option<RunSlot> {
        let gone: Vec<u64> = self
            .leases
            .iter()
            .filter(|(_, l)| l.run == id)
            .map(|(&k, _)| k)
            .collect();
        for lease_id in gone {
            if let Some(l) = self.leases.remove(&lease_id)
                && let Some(w) = self.workers.get_mut(&l.worker)
            {
                w.in_flight -= l.batch.end - l.batch.start;
                w.leases.remove(&lease_id);
                let _ = w
                    .outbox
                    .try_send(Ok(master_message(encoded::Body::Revoke(v1::Revoke {
                        lease_id,
                    }))));
            }
        }
        self.runs.remove(&id)
    }

    /// Pauses a run (no new leases) with a reason.
    pub fn pause(&mut self, id: u64, reason: String) {
        if let Some(s) = self.runs.get_mut(&id) {
            s.paused = Some(reason);
        }
    }

    /// Resumes a paused run: failure counts start afresh.
    pub fn resume(&mut self, id: u64) {
        if let Some(s) = self.runs.get_mut(&id) {
            s.paused = None;
            for b in s.queue.iter_mut() {
                b.failed_on.clear();
            }
        }
    }

    /// Registers a worker that said Hello.
    pub fn connect(
        &mut self,
        name: String,
        slots: usize,
        code_version: String,
        outbox: Outbox,
        now: Instant,
    ) -> u64 {
        let id = self.next_worker;
        self.next_worker += 1;
        let connected_ms = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as i64);
        self.workers.insert(
            id,
            WorkerEntry {
                id,
                name,
                slots,
                code_version,
                connected_ms,
                evaluations: 0,
                rate: None,
                outbox,
                in_flight: 0,
                leases: BTreeSet::new(),
                last_seen: now,
            },
        );
        id
    }

    /// The connected workers.
    pub fn workers(&self) -> impl Iterator<Item = &WorkerEntry> {
        self.workers.values()
    }

    /// Live leases of a worker.
    pub fn worker_leases(&self, id: u64) -> usize {
        self.workers.get(&id).map_or(0, |w| w.leases.len())
    }

    /// Workers holding leases of a run.
    pub fn workers_busy(&self, run: u64) -> usize {
        self.leases
            .values()
            .filter(|l| l.run == run)
            .map(|l| l.worker)
            .collect::<BTreeSet<_>>()
            .len()
    }

    /// Live leases in total.
    pub fn live_leases(&self) -> usize {
        self.leases.len()
    }

    /// A worker's stream ended: its leases are requeued at once.
    pub fn disconnect(&mut self, id: u64) {
        if let Some(w) = self.workers.remove(&id) {
            for lease_id in w.leases {
                self.requeue(lease_id, None);
            }
        }
    }

    /// A message arrived from a worker (it is alive).
    pub fn seen(&mut self, id: u64, now: Instant) {
        if let Some(w) = self.workers.get_mut(&id) {
            w.last_seen = now;
        }
    }

    fn requeue(&mut self, lease_id: u64, failed_on: Option<u64>) -> Option<u64> {
        let l = self.leases.remove(&lease_id)?;
        if let Some(w) = self.workers.get_mut(&l.worker) {
            w.in_flight -= l.batch.end - l.batch.start;
            w.leases.remove(&lease_id);
        }
        self.counters.requeues += 1;
        let slot = self.runs.get_mut(&l.run)?;
        if slot.generation != l.generation {
            return None;
        }
        let mut batch = l.batch;
        batch.attempt += 1;
        if let Some(w) = failed_on {
            batch.failed_on.insert(w);
        }
        let failures = batch.failed_on.len();
        slot.queue.push_front(batch);
        (failures >= FAILURES_TO_PAUSE).then_some(l.run)
    }

    /// Requeues leases past their deadline and returns workers silent for too
    /// long (the caller closes their streams).
    pub fn expire(&mut self, now: Instant) -> Vec<u64> {
        let late: Vec<u64> = self
            .leases
            .iter()
            .filter(|(_, l)| l.deadline <= now)
            .map(|(&k, _)| k)
            .collect();
        for lease_id in late {
            self.requeue(lease_id, None);
        }
        let silence = self.config.heartbeat * MISSED_HEARTBEATS;
        let gone: Vec<u64> = self
            .workers
            .values()
            .filter(|w| now.duration_since(w.last_seen) > silence)
            .map(|w| w.id)
            .collect();
        for &id in &gone {
            // End its stream too: a worker that was only cut off (not dead)
            // then notices, reconnects and gets work again.
            if let Some(w) = self.workers.get(&id) {
                let _ = w.outbox.try_send(Err(tonic::Status::unavailable(
                    "no message for 3 heartbeat intervals",
                )));
            }
            self.disconnect(id);
        }
        gone
    }

    fn batch_size(&self, w: &WorkerEntry, available: usize) -> usize {
        let wanted = match w.rate {
            Some(rate) => (rate * w.slots as f64 * self.config.batch_seconds).ceil() as usize,
            None => w.slots,
        };
        wanted
            .clamp(w.slots.max(1), self.config.max_batch.max(1))
            .min(available)
            .max(1)
    }

    /// Hands out leases to every worker with spare capacity, taking runs in
    /// round robin. Returns the number of leases issued.
    pub fn pump(&mut self, now: Instant) -> usize {
        let mut issued = 0;
        let worker_ids: Vec<u64> = self.workers.keys().copied().collect();
        for wid in worker_ids {
            loop {
                let w = &self.workers[&wid];
                let capacity = w.slots * self.config.in_flight_per_slot;
                if w.in_flight >= capacity {
                    break;
                }
                let Some(run_id) = self.next_run_with_work() else {
                    return issued;
                };
                let slot = self.runs.get_mut(&run_id).expect("run with work");
                let front = slot.queue.pop_front().expect("queued work");
                let w = &self.workers[&wid];
                let size = if front.failed_on.is_empty() {
                    self.batch_size(w, front.end - front.start)
                } else {
                    front.end - front.start
                };
                let slot = self.runs.get_mut(&run_id).expect("run with work");
                let batch = Batch {
                    end: front.start + size,
                    ..front.clone()
                };
                if batch.end < front.end {
                    slot.queue.push_front(Batch {
                        start: batch.end,
                        ..front
                    });
                }
                let lease_id = self.next_lease;
                self.next_lease += 1;
                let expected = w.rate.map_or(0.0, |r| size as f64 / (r * w.slots as f64));
                let deadline = now
                    + self.config.min_deadline.max(Duration::from_secs_f64(
                        expected * self.config.deadline_factor,
                    ));
                let assign = encoded::Assign {
                    lease_id,
                    attempt: batch.attempt,
                    deadline_unix_ms: unix_ms_in(deadline.saturating_duration_since(now)),
                    run_id,
                    generation: slot.generation,
                    domain: v1::Domain::from(slot.domain) as i32,
                    method: v1::Method::from(slot.method) as i32,
                    profile: v1::Profile::from(slot.profile) as i32,
                    genomes: slot.genomes[batch.start..batch.end].to_vec(),
                };
                let generation = slot.generation;
                let w = self.workers.get_mut(&wid).expect("worker");
                if w.outbox
                    .try_send(Ok(master_message(encoded::Body::Assign(assign))))
                    .is_err()
                {
                    // The worker's stream is gone or stuck: give the batch back and drop it.
                    let slot = self.runs.get_mut(&run_id).expect("run");
                    slot.queue.push_front(batch);
                    self.disconnect(wid);
                    break;
                }
                w.in_flight += size;
                w.leases.insert(lease_id);
                self.leases.insert(
                    lease_id,
                    Lease {
                        run: run_id,
                        generation,
                        batch,
                        worker: wid,
                        deadline,
                        issued: now,
                    },
                );
                issued += 1;
            }
        }
        issued
    }

    fn next_run_with_work(&mut self) -> Option<u64> {
        let ready = |s: &RunSlot| s.run.is_some() && s.paused.is_none() && !s.queue.is_empty();
        let after = self.cursor.map_or(0, |c| c + 1);
        let pick = self
            .runs
            .range(after..)
            .chain(self.runs.range(..after))
            .find(|(_, s)| ready(s))
            .map(|(&id, _)| id);
        if pick.is_some() {
            self.cursor = pick;
        }
        pick
    }

    /// A worker's Result. Valid results are stored by genome index.
    pub fn result(&mut self, worker: u64, r: v1::Result, now: Instant) -> ResultOutcome {
        let live = self
            .leases
            .get(&r.lease_id)
            .is_some_and(|l| l.worker == worker && l.batch.attempt == r.attempt);
        if !live {
            self.counters.stale_results += 1;
            return ResultOutcome::Stale;
        }
        let l = &self.leases[&r.lease_id];
        let n = l.batch.end - l.batch.start;
        let problem = if r.evaluations.len() != n {
            Some(format!(
                "lease {} has {n} genomes but the result has {} evaluations",
                r.lease_id,
                r.evaluations.len()
            ))
        } else {
            r.evaluations.iter().enumerate().find_map(|(i, g)| {
                let e = g.evaluation.as_ref();
                let f = e.map_or(f64::NAN, |e| e.fitness);
                if g.index as usize != i {
                    Some(format!(
                        "evaluation {i} of lease {} carries index {}",
                        r.lease_id, g.index
                    ))
                } else if !(f.is_finite() && f >= MIN_FITNESS) {
                    Some(format!(
                        "evaluation {i} of lease {} has fitness {f}, not a finite number >= 1e-7",
                        r.lease_id
                    ))
                } else {
                    None
                }
            })
        };
        if let Some(reason) = problem {
            self.counters.invalid_results += 1;
            if let Some(run) = self.requeue(r.lease_id, Some(worker)) {
                self.pause(
                    run,
                    format!("a batch failed on {FAILURES_TO_PAUSE} workers; last: {reason}"),
                );
            }
            return ResultOutcome::Invalid(reason);
        }
        let l = self.leases.remove(&r.lease_id).expect("live lease");
        let w = self.workers.get_mut(&worker).expect("lease holder");
        w.in_flight -= n;
        w.leases.remove(&r.lease_id);
        w.evaluations += n as u64;
        let secs = if r.busy_micros > 0 {
            r.busy_micros as f64 / 1e6
        } else {
            now.duration_since(l.issued).as_secs_f64() * w.slots as f64
        };
        if secs > 0.0 {
            let rate = n as f64 / secs;
            w.rate = Some(w.rate.map_or(rate, |old| 0.7 * old + 0.3 * rate));
        }
        self.counters.evaluations += n as u64;
        // Issue to result, as the master sees it (queueing, transfer,
        // evaluation and the return trip).
        metrics::histogram!("mbh_lease_rtt_seconds")
            .record(now.duration_since(l.issued).as_secs_f64());
        let slot = self.runs.get_mut(&l.run).expect("lease run");
        for (i, g) in r.evaluations.into_iter().enumerate() {
            let e = g.evaluation.expect("checked above");
            self.counters.robot_steps += e.robot_steps;
            let k = l.batch.start + i;
            if slot.results[k].is_none() {
                slot.received += 1;
            } else {
                self.counters.duplicate_evaluations += 1;
            }
            slot.results[k] = Some(EvalResult {
                fitness: e.fitness,
                brain_steps: e.brain_steps.into_iter().map(|b| b.steps).collect(),
            });
        }
        if slot.received == slot.results.len() {
            ResultOutcome::Completed(l.run)
        } else {
            ResultOutcome::Accepted
        }
    }

    /// A worker's Reject: the batch is requeued and counts as failed on it.
    pub fn reject(&mut self, worker: u64, lease_id: u64, attempt: u32, reason: &str) -> bool {
        let live = self
            .leases
            .get(&lease_id)
            .is_some_and(|l| l.worker == worker && l.batch.attempt == attempt);
        if !live {
            self.counters.stale_results += 1;
            return false;
        }
        self.counters.rejects += 1;
        if let Some(run) = self.requeue(lease_id, Some(worker)) {
            self.pause(
                run,
                format!("a batch was rejected by {FAILURES_TO_PAUSE} workers; last: {reason}"),
            );
        }
        true
    }

    /// Takes a completed generation's run and results (in genome order) to apply them.
    pub fn take_completed(&mut self, id: u64) -> Option<(Run, Vec<EvalResult>)> {
        let slot = self.runs.get_mut(&id)?;
        if slot.received != slot.results.len() {
            return None;
        }
        let run = slot.run.take()?;
        let results = slot
            .results
            .drain(..)
            .map(|r| r.expect("complete"))
            .collect();
        slot.genomes.clear();
        slot.queue.clear();
        Some((run, results))
    }

    /// Puts a run back with its next generation pending; `genomes` is
    /// [`Scheduler::wire_pending`] of it.
    pub fn install(&mut self, id: u64, run: Run, genomes: Vec<prost::bytes::Bytes>) {
        if let Some(slot) = self.runs.get_mut(&id) {
            Self::prepare(slot, run, genomes);
        }
    }

    /// Ends every worker's stream with `status` (its leases are requeued).
    pub fn close_all(&mut self, status: tonic::Status) {
        let ids: Vec<u64> = self.workers.keys().copied().collect();
        for id in ids {
            if let Some(w) = self.workers.get(&id) {
                let _ = w.outbox.try_send(Err(status.clone()));
            }
            self.disconnect(id);
        }
    }

    /// Asks every worker to drain (finish live leases, take no more).
    pub fn drain_all(&mut self, reason: &str) {
        for w in self.workers.values() {
            let _ = w
                .outbox
                .try_send(Ok(master_message(encoded::Body::Drain(v1::Drain {
                    reason: reason.into(),
                }))));
        }
    }
}

fn master_message(body: encoded::Body) -> encoded::MasterMessage {
    encoded::MasterMessage { body: Some(body) }
}

fn unix_ms_in(d: Duration) -> i64 {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    (now + d).as_millis() as i64
}

#[cfg(test)]
mod tests {
    //! The scheduler on its own: synthetic instants, channels instead of
    //! streams, a small real run. Each test names the guarantee it pins.

    use super::*;
    use crate::neat::config::NeatConfig;

    /// Genomes in the test run's population.
    const POPULATION: usize = 12;

    fn run() -> Run {
        let config = NeatConfig {
            population: POPULATION,
            target_species_min: 2,
            target_species_max: 3,
            ..NeatConfig::default()
        };
        Run::new(Domain::DualTask, Method::OneModule, config, 7).expect("valid run")
    }

    /// A scheduler whose batches are small (2 slots, no speed known yet),
    /// with one run added as run 1.
    fn scheduler() -> Scheduler {
        let mut s = Scheduler::new(SchedulerConfig {
            heartbeat: Duration::from_secs(1),
            min_deadline: Duration::from_secs(30),
            ..SchedulerConfig::default()
        });
        s.add_run(1, run(), ProfileKind::Corrected);
        s
    }

    type Inbox = mpsc::Receiver<Result<encoded::MasterMessage, tonic::Status>>;

    fn worker(s: &mut Scheduler, slots: usize, now: Instant) -> (u64, Inbox) {
        let (tx, rx) = mpsc::channel(1024);
        let id = s.connect(format!("w{slots}"), slots, "test".into(), tx, now);
        (id, rx)
    }

    /// Every Assign waiting in a worker's inbox.
    fn assigns(rx: &mut Inbox) -> Vec<encoded::Assign> {
        let mut out = Vec::new();
        while let Ok(m) = rx.try_recv() {
            if let Ok(encoded::MasterMessage {
                body: Some(encoded::Body::Assign(a)),
            }) = m
            {
                out.push(a);
            }
        }
        out
    }

    /// A well-formed answer to an Assign; genome k gets fitness `base + k`.
    fn answer(a: &encoded::Assign, base: f64) -> v1::Result {
        v1::Result {
            lease_id: a.lease_id,
            attempt: a.attempt,
            evaluations: (0..a.genomes.len())
                .map(|i| v1::GenomeResult {
                    index: i as u32,
                    evaluation: Some(v1::Evaluation {
                        fitness: base + i as f64,
                        brain_steps: vec![v1::BrainSteps { steps: vec![450] }],
                        robot_steps: 450,
                        ..Default::default()
                    }),
                })
                .collect(),
            busy_micros: 1000,
        }
    }

    /// Where an Assign's genomes start in the generation (its first
    /// genome's position among the slot's genomes).
    fn start_of(s: &Scheduler, a: &encoded::Assign) -> usize {
        let slot = s.run(a.run_id).expect("run");
        slot.genomes
            .iter()
            .position(|g| *g == a.genomes[0])
            .expect("assigned genome is the run's")
    }

    #[test]
    fn a_result_of_a_requeued_lease_is_stale_and_changes_nothing() {
        let t0 = Instant::now();
        let mut s = scheduler();
        let (w1, mut rx1) = worker(&mut s, 2, t0);
        s.pump(t0);
        let first = assigns(&mut rx1).remove(0);
        // The worker goes away: its leases are requeued at once.
        s.disconnect(w1);
        assert_eq!(s.live_leases(), 0);
        assert_eq!(s.counters.requeues as usize, POPULATION / 2);
        let (w2, mut rx2) = worker(&mut s, 2, t0);
        s.pump(t0);
        let again = assigns(&mut rx2);
        let same = again
            .iter()
            .find(|a| a.genomes == first.genomes)
            .expect("the batch is given out again");
        assert_eq!(same.attempt, first.attempt + 1);
        // The first holder's answer arrives late: fenced off.
        assert_eq!(s.result(w1, answer(&first, 1.0), t0), ResultOutcome::Stale);
        // So is a result carrying the old attempt from the new holder.
        let mut old_attempt = answer(same, 1.0);
        old_attempt.attempt = first.attempt;
        assert_eq!(s.result(w2, old_attempt, t0), ResultOutcome::Stale);
        assert_eq!(s.counters.stale_results, 2);
        assert_eq!(s.counters.evaluations, 0);
        assert_eq!(s.result(w2, answer(same, 1.0), t0), ResultOutcome::Accepted);
        assert_eq!(s.counters.duplicate_evaluations, 0);
    }

    #[test]
    fn a_lease_past_its_deadline_is_requeued_with_the_next_attempt() {
        let t0 = Instant::now();
        let mut s = scheduler();
        let (w1, mut rx1) = worker(&mut s, 2, t0);
        s.pump(t0);
        let leased = assigns(&mut rx1);
        assert_eq!(s.live_leases(), leased.len());
        // Heartbeats keep the worker alive; only the deadline passes.
        let late = t0 + Duration::from_secs(31);
        s.seen(w1, late);
        assert!(s.expire(t0 + Duration::from_secs(29)).is_empty());
        assert_eq!(s.live_leases(), leased.len(), "nothing expires early");
        assert!(s.expire(late).is_empty(), "the worker is alive");
        assert_eq!(s.live_leases(), 0);
        s.pump(late);
        let again = assigns(&mut rx1);
        assert!(again.iter().all(|a| a.attempt == 1));
        assert_eq!(
            s.result(w1, answer(&leased[0], 1.0), late),
            ResultOutcome::Stale
        );
    }

    #[test]
    fn a_worker_silent_for_three_heartbeats_is_dropped_and_told() {
        let t0 = Instant::now();
        let mut s = scheduler();
        let (w1, mut rx1) = worker(&mut s, 2, t0);
        let (w2, _rx2) = worker(&mut s, 2, t0);
        s.pump(t0);
        let _ = assigns(&mut rx1);
        let t = t0 + Duration::from_millis(3100);
        s.seen(w2, t);
        assert_eq!(s.expire(t), vec![w1]);
        assert_eq!(s.workers().map(|w| w.id).collect::<Vec<_>>(), vec![w2]);
        assert_eq!(s.worker_leases(w1), 0);
        let told = rx1.try_recv().expect("the silent worker's stream is ended");
        assert_eq!(told.expect_err("a status").code(), tonic::Code::Unavailable);
    }

    #[test]
    fn a_batch_rejected_on_three_different_workers_pauses_its_run() {
        let t0 = Instant::now();
        let mut s = scheduler();
        let (w1, mut rx1) = worker(&mut s, 2, t0);
        s.pump(t0);
        let a = assigns(&mut rx1).remove(0);
        let genomes = a.genomes.clone();
        assert!(s.reject(w1, a.lease_id, a.attempt, "cannot read"));
        // The same worker failing it again does not count twice.
        s.pump(t0);
        let a = assigns(&mut rx1)
            .into_iter()
            .find(|x| x.genomes == genomes)
            .expect("requeued to the front");
        assert!(s.reject(w1, a.lease_id, a.attempt, "cannot read"));
        assert!(s.run(1).unwrap().paused.is_none());
        s.disconnect(w1);
        let mut lease = None;
        for n in 2..=3 {
            let (w, mut rx) = worker(&mut s, 2, t0);
            s.pump(t0);
            let a = assigns(&mut rx)
                .into_iter()
                .find(|x| x.genomes == genomes)
                .expect("the failing batch is retried first");
            assert!(
                s.run(1).unwrap().paused.is_none(),
                "paused after {n} workers"
            );
            assert!(s.reject(w, a.lease_id, a.attempt, "cannot read"));
            lease = Some(a);
            s.disconnect(w);
        }
        let reason = s.run(1).unwrap().paused.clone().expect("paused");
        assert!(reason.contains("rejected by 3 workers"), "{reason}");
        assert!(reason.contains("cannot read"), "{reason}");
        assert_eq!(s.counters.rejects, 4);
        // A paused run gets no leases, and a reject of a dead lease is stale.
        let (w, mut rx) = worker(&mut s, 2, t0);
        s.pump(t0);
        assert!(assigns(&mut rx).is_empty());
        let a = lease.expect("leased");
        assert!(!s.reject(w, a.lease_id, a.attempt, "late"));
        // Resumed, it is served again.
        s.resume(1);
        s.pump(t0);
        assert!(!assigns(&mut rx).is_empty());
    }

    #[test]
    fn an_invalid_result_is_refused_and_its_batch_requeued() {
        let t0 = Instant::now();
        let mut s = scheduler();
        let (w1, mut rx1) = worker(&mut s, 2, t0);
        s.pump(t0);
        let leased = assigns(&mut rx1);
        let mut short = answer(&leased[0], 1.0);
        short.evaluations.pop();
        let mut nan = answer(&leased[1], 1.0);
        nan.evaluations[1].evaluation.as_mut().unwrap().fitness = f64::NAN;
        let mut swapped = answer(&leased[2], 1.0);
        swapped.evaluations[0].index = 1;
        for (bad, what) in [
            (short, "evaluations"),
            (nan, "fitness NaN"),
            (swapped, "index"),
        ] {
            match s.result(w1, bad, t0) {
                ResultOutcome::Invalid(reason) => assert!(reason.contains(what), "{reason}"),
                other => panic!("{other:?}"),
            }
        }
        assert_eq!(s.counters.invalid_results, 3);
        assert_eq!(s.counters.evaluations, 0);
        assert_eq!(s.live_leases(), leased.len() - 3);
    }

    #[test]
    fn results_in_any_order_complete_the_generation_in_genome_order() {
        let t0 = Instant::now();
        let mut s = scheduler();
        let (w1, mut rx1) = worker(&mut s, 2, t0);
        s.pump(t0);
        let mut leased = assigns(&mut rx1);
        assert_eq!(
            leased.iter().map(|a| a.genomes.len()).sum::<usize>(),
            POPULATION
        );
        leased.reverse();
        let last = leased.pop().expect("leases");
        for a in &leased {
            let base = start_of(&s, a) as f64 + 1.0;
            assert_eq!(s.result(w1, answer(a, base), t0), ResultOutcome::Accepted);
        }
        assert!(s.take_completed(1).is_none(), "not complete yet");
        let base = start_of(&s, &last) as f64 + 1.0;
        assert_eq!(
            s.result(w1, answer(&last, base), t0),
            ResultOutcome::Completed(1)
        );
        let (_, results) = s.take_completed(1).expect("complete");
        let fitness: Vec<f64> = results.iter().map(|r| r.fitness).collect();
        let expected: Vec<f64> = (1..=POPULATION).map(|k| k as f64).collect();
        assert_eq!(fitness, expected);
        assert_eq!(s.counters.evaluations as usize, POPULATION);
        assert_eq!(s.counters.duplicate_evaluations, 0);
    }

    #[test]
    fn runs_are_served_round_robin() {
        let t0 = Instant::now();
        let mut s = scheduler();
        s.add_run(2, run(), ProfileKind::Original);
        s.config.in_flight_per_slot = 1;
        let (_, mut rx) = worker(&mut s, 2, t0);
        let mut order = Vec::new();
        for _ in 0..4 {
            // One lease fits (2 slots x 1 in flight); dropping it frees the worker.
            s.pump(t0);
            let a = assigns(&mut rx).remove(0);
            order.push(a.run_id);
            let id = s.workers().next().unwrap().id;
            s.disconnect(id);
            let (_, next) = worker(&mut s, 2, t0);
            rx = next;
        }
        assert_eq!(order, vec![1, 2, 1, 2]);
    }

    #[test]
    fn batches_follow_the_measured_speed_within_the_limits() {
        let t0 = Instant::now();
        let mut s = scheduler();
        let (w1, mut rx1) = worker(&mut s, 2, t0);
        s.pump(t0);
        let first = assigns(&mut rx1);
        assert!(
            first.iter().all(|a| a.genomes.len() == 2),
            "slots before a speed is known"
        );
        // 2 genomes in 1 ms of CPU: 2000 genomes/s per slot, so a 0.25 s
        // batch would hold 1000, capped by what the generation has left.
        let mut r = answer(&first[0], 1.0);
        r.busy_micros = 1000;
        assert_eq!(s.result(w1, r, t0), ResultOutcome::Accepted);
        let rate = s.workers().next().unwrap().rate.expect("measured");
        assert!((rate - 2000.0).abs() < 1e-9, "{rate}");
        // A new run's whole generation then fits one batch.
        s.add_run(2, run(), ProfileKind::Corrected);
        s.pump(t0);
        let sizes: Vec<usize> = assigns(&mut rx1).iter().map(|a| a.genomes.len()).collect();
        assert_eq!(sizes, vec![POPULATION]);
        // At most max_batch, even for a fast worker.
        s.config.max_batch = 5;
        s.add_run(3, run(), ProfileKind::Corrected);
        s.pump(t0);
        let sizes: Vec<usize> = assigns(&mut rx1).iter().map(|a| a.genomes.len()).collect();
        assert_eq!(sizes, vec![5, 5, 2]);
        s.disconnect(w1);
        let (_, mut rx2) = worker(&mut s, 2, t0);
        s.pump(t0);
        // A fresh worker has no speed yet: slots again.
        let sizes: Vec<usize> = assigns(&mut rx2).iter().map(|a| a.genomes.len()).collect();
        assert!(
            sizes.iter().all(|&n| n <= 2) && sizes.contains(&2),
            "{sizes:?}"
        );
    }
}
