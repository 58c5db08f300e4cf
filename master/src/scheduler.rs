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
//!
//! Audits: a sample of each generation's genomes (drawn from a generator
//! of the scheduler's own, seeded by run and generation, so evolution's
//! stream is untouched) is leased again, once the generation's results are
//! all in, to a worker of another name, and the two evaluations are
//! compared whole (their encoded bytes: fitness and per-environment score
//! bits, brain steps, collisions, robot-steps). A generation completes only
//! when its audits agree. On a disagreement a third worker, of a third
//! name, decides; the name in the minority is quarantined: its leases are
//! revoked, every result it gave to a generation not yet applied is
//! evaluated again elsewhere, and it gets no work until released. An audit
//! with no worker of another name connected is skipped and counted.

use std::collections::{BTreeMap, BTreeSet, HashMap, VecDeque};
use std::time::{Duration, Instant};

use common::evaluate::MIN_FITNESS;
use common::rng::splitmix64;
use common::{Domain, Method, ProfileKind};
use prost::Message as _;
use proto::{encoded, v1};
use tokio::sync::mpsc;

use crate::genomes::WireGenomes;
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
    /// Share of each generation's genomes evaluated a second time by a
    /// worker of another name (0 turns audits off).
    pub audit_rate: f64,
}

/// The default audit rate: one genome in a hundred (docs/reliability.md).
pub const DEFAULT_AUDIT_RATE: f64 = 0.01;
/// Mixed into the audit sample's seed, so it shares no stream with a run's
/// generator (an arbitrary constant: the ASCII of "mbhaudit").
const AUDIT_SALT: u64 = 0x6d62_6861_7564_6974;

impl Default for SchedulerConfig {
    fn default() -> Self {
        SchedulerConfig {
            heartbeat: Duration::from_secs(2),
            min_deadline: Duration::from_secs(30),
            deadline_factor: 4.0,
            batch_seconds: 0.25,
            max_batch: 128,
            in_flight_per_slot: 256,
            audit_rate: DEFAULT_AUDIT_RATE,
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
    /// For an audit (one genome): the worker names that may not take it.
    audit: Option<BTreeSet<String>>,
}

impl Batch {
    fn work(start: usize, end: usize) -> Batch {
        Batch {
            start,
            end,
            attempt: 0,
            failed_on: BTreeSet::new(),
            audit: None,
        }
    }

    fn takes(&self, name: &str) -> bool {
        self.audit.as_ref().is_none_or(|x| !x.contains(name))
    }
}

/// One sampled genome of a generation: the accepted evaluation, and an
/// auditor's when it differed (then a referee decides).
#[derive(Debug, Clone)]
struct Sample {
    index: usize,
    first: Option<(String, Vec<u8>)>,
    second: Option<(String, Vec<u8>)>,
    done: bool,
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
    /// The name, shared by every result it gave (no copy per genome).
    tag: std::sync::Arc<str>,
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
    /// The step being evaluated ([`RunSlot::generation`]).
    generation: u32,
    /// The pending genomes' wire bytes (and their patch sources).
    wire: WireGenomes,
    results: Vec<Option<EvalResult>>,
    received: usize,
    queue: VecDeque<Batch>,
    /// What this slot adds to [`Scheduler`]'s count of queued genomes
    /// (as of its last [`Scheduler::recount`]).
    counted: usize,
    /// The name of the worker that gave each accepted result.
    by: Vec<Option<std::sync::Arc<str>>>,
    /// This generation's audit sample, ascending index.
    samples: Vec<Sample>,
    /// Audits still open; None until every result is in.
    audits_open: Option<usize>,
}

impl RunSlot {
    /// The step being evaluated, which is the number of the generation it
    /// completes as stored (0: the initial population).
    pub fn generation(&self) -> u32 {
        self.generation
    }

    /// The wire genomes of the run's pending generation (those of
    /// [`RunSlot::run`] while it is here).
    pub fn wire(&self) -> &WireGenomes {
        &self.wire
    }
}

/// A generation whose results are all in and audited, taken to be applied.
#[derive(Debug)]
pub struct Completed {
    /// The run, to apply the results to.
    pub run: Run,
    /// The results, in genome order.
    pub results: Vec<EvalResult>,
    /// The worker names whose results these are, with how many each gave
    /// (ascending name): stored with the step, so a worker quarantined later
    /// can be traced to the generations it touched.
    pub contributors: Vec<(String, u32)>,
    /// The generation's wire genomes: the next one's patch sources.
    pub wire: WireGenomes,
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
    /// Audits sent to a second worker.
    pub audits_sent: u64,
    /// Audits whose evaluation equalled the first.
    pub audits_agreed: u64,
    /// Audits whose evaluation differed (a referee was asked).
    pub audits_disagreed: u64,
    /// Audits skipped: no worker of another name was connected.
    pub audits_skipped: u64,
    /// Worker names quarantined.
    pub quarantines: u64,
    /// Results of quarantined workers evaluated again.
    pub reevaluations: u64,
    /// Generations applied (stored) by the service, over every run.
    pub generations_applied: u64,
}

/// A quarantined worker name, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Quarantine {
    /// The worker name.
    pub name: String,
    /// What its evaluation disagreed on.
    pub reason: String,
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
    /// The runs that may be leased from (here and not paused) whose queue
    /// is not empty, and the work genomes (not audits) those queues hold.
    /// [`Scheduler::recount`] keeps both after every change of a queue or
    /// of a run's readiness, so a pump does not walk every run's queue: with
    /// the paper's 960 runs those walks (the sum for the share, the round
    /// robin's search) were about 5% of the master's CPU
    /// (`docs/performance.md` section 3, twelfth round).
    with_work: BTreeSet<u64>,
    /// The work genomes queued in the runs of `with_work`.
    queued: usize,
    /// Worker names that get no work, with why.
    quarantined: BTreeMap<String, Quarantine>,
    /// Quarantines not yet reported to the caller.
    new_quarantines: Vec<Quarantine>,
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
            wire: WireGenomes::default(),
            results: Vec::new(),
            received: 0,
            queue: VecDeque::new(),
            counted: 0,
            by: Vec::new(),
            samples: Vec::new(),
            audits_open: None,
        };
        let wire = WireGenomes::of(&run);
        Self::prepare(&mut slot, run, wire, self.config.audit_rate);
        if let Some(old) = self.runs.insert(id, slot) {
            self.queued -= old.counted;
        }
        self.recount(id);
    }

    /// Brings [`Scheduler::with_work`] and the queued count up to date with
    /// run `id`'s queue and readiness; called after every change of either.
    fn recount(&mut self, id: u64) {
        let Some(slot) = self.runs.get_mut(&id) else {
            self.with_work.remove(&id);
            return;
        };
        let ready = slot.run.is_some() && slot.paused.is_none();
        let now = if ready { work_in(&slot.queue) } else { 0 };
        self.queued = self.queued - slot.counted + now;
        slot.counted = now;
        if ready && !slot.queue.is_empty() {
            self.with_work.insert(id);
        } else {
            self.with_work.remove(&id);
        }
    }

    /// The runs with work and the queued count as walking every run finds
    /// them: what [`Scheduler::recount`] must have kept (checked at every
    /// pump in debug builds, so in every scheduler test).
    fn counted_afresh(&self) -> (BTreeSet<u64>, usize) {
        let ready = |s: &&RunSlot| s.run.is_some() && s.paused.is_none();
        let with_work = self
            .runs
            .values()
            .filter(ready)
            .filter(|s| !s.queue.is_empty())
            .map(|s| s.id)
            .collect();
        let queued = self
            .runs
            .values()
            .filter(ready)
            .map(|s| work_in(&s.queue))
            .sum();
        (with_work, queued)
    }

    fn prepare(slot: &mut RunSlot, run: Run, wire: WireGenomes, rate: f64) {
        slot.wire = wire;
        let n = slot.wire.pending.len();
        slot.generation = run.step();
        slot.results = vec![None; n];
        slot.received = 0;
        slot.queue = VecDeque::from([Batch::work(0, n)]);
        slot.by = vec![None; n];
        slot.samples = audit_sample(slot.id, slot.generation, n, rate)
            .into_iter()
            .map(|index| Sample {
                index,
                first: None,
                second: None,
                done: false,
            })
            .collect();
        slot.audits_open = None;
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
            self.revoke(lease_id);
        }
        let slot = self.runs.remove(&id)?;
        self.queued -= slot.counted;
        self.with_work.remove(&id);
        Some(slot)
    }

    /// Ends a live lease without requeueing its batch, and tells its worker.
    fn revoke(&mut self, lease_id: u64) {
        self.send_revoke(lease_id);
        self.end_lease(lease_id);
    }

    /// Tells a live lease's worker that the lease is revoked.
    fn send_revoke(&self, lease_id: u64) {
        if let Some(l) = self.leases.get(&lease_id)
            && let Some(w) = self.workers.get(&l.worker)
        {
            let _ = w
                .outbox
                .try_send(Ok(master_message(encoded::Body::Revoke(v1::Revoke {
                    lease_id,
                }))));
        }
    }

    /// Removes a live lease, and its genomes from its worker's in-flight
    /// count.
    fn end_lease(&mut self, lease_id: u64) -> Option<Lease> {
        let l = self.leases.remove(&lease_id)?;
        if let Some(w) = self.workers.get_mut(&l.worker) {
            w.in_flight -= l.batch.end - l.batch.start;
            w.leases.remove(&lease_id);
        }
        Some(l)
    }

    /// Pauses a run (no new leases) with a reason.
    pub fn pause(&mut self, id: u64, reason: String) {
        if let Some(s) = self.runs.get_mut(&id) {
            s.paused = Some(reason);
        }
        self.recount(id);
    }

    /// Quarantined worker names, with why.
    pub fn quarantined(&self) -> impl Iterator<Item = &Quarantine> {
        self.quarantined.values()
    }

    /// Quarantines decided since the last call (the caller logs them).
    pub fn take_quarantines(&mut self) -> Vec<Quarantine> {
        std::mem::take(&mut self.new_quarantines)
    }

    /// Restores a quarantine the store kept (at start): no work for the
    /// name, nothing to evaluate again.
    pub fn restore_quarantine(&mut self, q: Quarantine) {
        self.quarantined.insert(q.name.clone(), q);
    }

    /// Lets a quarantined worker name have work again; false if it was not
    /// quarantined.
    pub fn release(&mut self, name: &str) -> bool {
        self.quarantined.remove(name).is_some()
    }

    /// Resumes a paused run: failure counts start afresh.
    pub fn resume(&mut self, id: u64) {
        if let Some(s) = self.runs.get_mut(&id) {
            s.paused = None;
            for b in s.queue.iter_mut() {
                b.failed_on.clear();
            }
        }
        self.recount(id);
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
                tag: std::sync::Arc::from(name.as_str()),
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
        let l = self.end_lease(lease_id)?;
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
        self.recount(l.run);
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

    /// A batch for worker `w`: its measured speed times `batch_seconds`, at
    /// least one genome per slot, at most `max_batch` (which wins over the
    /// slots: Hello allows up to [`MAX_SLOTS`](crate::service::work::MAX_SLOTS)
    /// slots, and `clamp` with a lower bound above the upper one panics),
    /// and no more than `available`.
    fn batch_size(&self, w: &WorkerEntry, available: usize) -> usize {
        let wanted = match w.rate {
            Some(rate) => (rate * w.slots as f64 * self.config.batch_seconds).ceil() as usize,
            None => w.slots,
        };
        let most = self.config.max_batch.max(1);
        wanted
            .clamp(w.slots.clamp(1, most), most)
            .min(available)
            .max(1)
    }

    /// Hands out leases to every worker with spare capacity, taking runs in
    /// round robin and workers in turn, one batch each per pass. Returns the
    /// number of leases issued.
    ///
    /// When work is scarce (one run, many workers) no batch is larger than
    /// an equal share of the queued genomes among the workers with room, so
    /// a generation is spread over every worker instead of filling the
    /// first one's pipeline (measured: with one run of 100 genomes the
    /// third of three workers got no lease in 100 generations before).
    pub fn pump(&mut self, now: Instant) -> usize {
        let mut open: Vec<u64> = self
            .workers
            .iter()
            .filter(|(_, w)| {
                !self.quarantined.contains_key(&w.name)
                    && w.in_flight < w.slots * self.config.in_flight_per_slot
            })
            .map(|(&id, _)| id)
            .collect();
        if open.is_empty() {
            return 0;
        }
        debug_assert_eq!(
            (self.with_work.clone(), self.queued),
            self.counted_afresh(),
            "the runs with work and the queued count were not kept"
        );
        let share = self.queued.div_ceil(open.len()).max(1);
        let mut issued = 0;
        while !open.is_empty() {
            open.retain(|&wid| {
                let more = self.issue(wid, share, now);
                issued += usize::from(more.is_some());
                more == Some(true)
            });
        }
        issued
    }

    /// Issues one batch to worker `wid`, of at most `share` genomes unless
    /// it is an audit or a retry. None when there was nothing to issue (or
    /// its stream is gone), else whether it has room for more.
    fn issue(&mut self, wid: u64, share: usize, now: Instant) -> Option<bool> {
        let w = self.workers.get(&wid)?;
        let capacity = w.slots * self.config.in_flight_per_slot;
        if w.in_flight >= capacity {
            return None;
        }
        let name = w.name.clone();
        let (run_id, at) = self.next_run_with_work(&name)?;
        let slot = self.runs.get_mut(&run_id).expect("run with work");
        let front = slot.queue.remove(at).expect("queued work");
        let w = &self.workers[&wid];
        let size = if front.failed_on.is_empty() && front.audit.is_none() {
            self.batch_size(w, front.end - front.start).min(share)
        } else {
            front.end - front.start
        };
        // The batch is done after the work already queued at the worker
        // (its pipeline holds up to `in_flight_per_slot` genomes per slot).
        let expected = w
            .rate
            .map_or(0.0, |r| (w.in_flight + size) as f64 / (r * w.slots as f64));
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
        self.recount(run_id);
        let slot = self.runs.get_mut(&run_id).expect("run with work");
        let lease_id = self.next_lease;
        self.next_lease += 1;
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
            genomes: slot.wire.pending[batch.start..batch.end].to_vec(),
        };
        let generation = slot.generation;
        if batch.audit.is_some() {
            tracing::debug!(lease = lease_id, worker = %name, run = run_id, genome = batch.start, "audit leased");
        }
        let w = self.workers.get_mut(&wid).expect("worker");
        if w.outbox
            .try_send(Ok(master_message(encoded::Body::Assign(assign))))
            .is_err()
        {
            // The worker's stream is gone or stuck: give the batch back and drop it.
            let slot = self.runs.get_mut(&run_id).expect("run");
            slot.queue.push_front(batch);
            self.recount(run_id);
            self.disconnect(wid);
            return None;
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
        Some(w.in_flight < capacity)
    }

    /// The next run, round robin, with a batch the worker `name` may take,
    /// and that batch's place in the run's queue.
    fn next_run_with_work(&mut self, name: &str) -> Option<(u64, usize)> {
        // Only runs with work can have a batch to take; the round robin's
        // order over them is the order over all runs.
        let after = self.cursor.map_or(0, |c| c + 1);
        let pick = self
            .with_work
            .range(after..)
            .chain(self.with_work.range(..after))
            .find_map(|&id| {
                let at = self
                    .runs
                    .get(&id)?
                    .queue
                    .iter()
                    .position(|b| b.takes(name))?;
                Some((id, at))
            });
        if let Some((id, _)) = pick {
            self.cursor = Some(id);
        }
        pick
    }

    /// A worker's Result. Valid results are stored by genome index.
    pub fn result(&mut self, worker: u64, r: encoded::WorkerResult, now: Instant) -> ResultOutcome {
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
        let tag = std::sync::Arc::clone(&w.tag);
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
        if l.batch.audit.is_some() {
            let e = r.evaluations.into_iter().next().and_then(|g| g.evaluation);
            let bytes = e.map(|e| e.to_v1().encode_to_vec()).unwrap_or_default();
            return self.audit_result(l.run, l.batch.start, tag.to_string(), bytes);
        }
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
            if let Ok(j) = slot.samples.binary_search_by_key(&k, |x| x.index) {
                slot.samples[j].first = Some((tag.to_string(), e.to_v1().encode_to_vec()));
            }
            slot.by[k] = Some(std::sync::Arc::clone(&tag));
            slot.results[k] = Some(EvalResult {
                fitness: e.fitness,
                brain_steps: e.brain_steps,
            });
        }
        if slot.received == slot.results.len() {
            self.start_audits(l.run)
        } else {
            ResultOutcome::Accepted
        }
    }

    /// Whether a worker that is not `excluded` by name (and not
    /// quarantined) is connected.
    fn auditor_connected(&self, excluded: &BTreeSet<String>) -> bool {
        self.workers
            .values()
            .any(|w| !excluded.contains(&w.name) && !self.quarantined.contains_key(&w.name))
    }

    /// Every result of a run's generation is in: queue its audits (those
    /// with no worker of another name connected are skipped). Completed when
    /// none is open.
    fn start_audits(&mut self, run: u64) -> ResultOutcome {
        let Some(slot) = self.runs.get(&run) else {
            return ResultOutcome::Accepted;
        };
        let mut queue = Vec::new();
        let mut skipped = Vec::new();
        for (j, x) in slot.samples.iter().enumerate() {
            if x.done {
                continue;
            }
            let Some((first, _)) = &x.first else {
                continue;
            };
            let exclude = BTreeSet::from([first.clone()]);
            if self.auditor_connected(&exclude) {
                queue.push((x.index, exclude));
            } else {
                skipped.push(j);
            }
        }
        self.counters.audits_skipped += skipped.len() as u64;
        self.counters.audits_sent += queue.len() as u64;
        let slot = self.runs.get_mut(&run).expect("run");
        for j in skipped {
            slot.samples[j].done = true;
        }
        slot.audits_open = Some(queue.len());
        for (k, exclude) in queue {
            slot.queue.push_back(Batch {
                audit: Some(exclude),
                ..Batch::work(k, k + 1)
            });
        }
        let settled = queue_is_settled(slot);
        self.recount(run);
        if settled {
            ResultOutcome::Completed(run)
        } else {
            ResultOutcome::Accepted
        }
    }

    /// An audit's or a referee's evaluation of genome `k` of `run`.
    fn audit_result(&mut self, run: u64, k: usize, name: String, bytes: Vec<u8>) -> ResultOutcome {
        let Some(slot) = self.runs.get_mut(&run) else {
            return ResultOutcome::Accepted;
        };
        let Ok(j) = slot.samples.binary_search_by_key(&k, |x| x.index) else {
            return ResultOutcome::Accepted;
        };
        let generation = slot.generation;
        let x = &mut slot.samples[j];
        let (Some((first, original)), false) = (x.first.clone(), x.done) else {
            return ResultOutcome::Accepted;
        };
        let verdict = match &x.second {
            None if bytes == original => {
                self.counters.audits_agreed += 1;
                None
            }
            None => {
                // A referee of a third name decides.
                self.counters.audits_disagreed += 1;
                x.second = Some((name.clone(), bytes));
                slot.queue.push_back(Batch {
                    audit: Some(BTreeSet::from([first, name])),
                    ..Batch::work(k, k + 1)
                });
                self.recount(run);
                return ResultOutcome::Accepted;
            }
            Some((second, theirs)) => {
                if bytes == original {
                    Some(second.clone())
                } else if bytes == *theirs {
                    Some(first.clone())
                } else {
                    let reason = format!(
                        "three workers ({first}, {second}, {name}) disagree on genome {k} of generation {generation}"
                    );
                    self.pause(run, reason);
                    return ResultOutcome::Accepted;
                }
            }
        };
        x.done = true;
        if let Some(open) = slot.audits_open.as_mut() {
            *open = open.saturating_sub(1);
        }
        if let Some(bad) = verdict {
            let reason = format!(
                "its evaluation of genome {k} of run {run}, generation {generation}, differed from two other workers'"
            );
            self.quarantine(&bad, reason);
        }
        match self.runs.get(&run) {
            Some(slot) if queue_is_settled(slot) => ResultOutcome::Completed(run),
            _ => ResultOutcome::Accepted,
        }
    }

    /// Quarantines a worker name: its leases are revoked and requeued, and
    /// every result it gave to a generation not yet applied is evaluated
    /// again (the generation's audits start over once they are back).
    pub fn quarantine(&mut self, name: &str, reason: String) {
        if self.quarantined.contains_key(name) {
            // Decided again by another of its audits: its work is already
            // being redone.
            return;
        }
        let q = Quarantine {
            name: name.to_string(),
            reason,
        };
        self.counters.quarantines += 1;
        self.quarantined.insert(name.to_string(), q.clone());
        self.new_quarantines.push(q);
        let leases: Vec<u64> = self
            .workers
            .values()
            .filter(|w| w.name == name)
            .flat_map(|w| w.leases.iter().copied())
            .collect();
        for lease_id in leases {
            self.send_revoke(lease_id);
            self.requeue(lease_id, None);
        }
        let mut redone = 0;
        let mut restart = Vec::new();
        for slot in self.runs.values_mut().filter(|s| s.run.is_some()) {
            let mut k = 0;
            let mut touched = false;
            while k < slot.by.len() {
                if slot.by[k].as_deref() != Some(name) {
                    k += 1;
                    continue;
                }
                let start = k;
                while k < slot.by.len() && slot.by[k].as_deref() == Some(name) {
                    slot.by[k] = None;
                    if slot.results[k].take().is_some() {
                        slot.received -= 1;
                        redone += 1;
                    }
                    k += 1;
                }
                slot.queue.push_front(Batch::work(start, k));
                touched = true;
            }
            if touched {
                // Its audits start over when every result is back in.
                slot.queue.retain(|b| b.audit.is_none());
                slot.audits_open = None;
                for x in slot.samples.iter_mut() {
                    if x.first.as_ref().is_some_and(|(n, _)| n == name) {
                        x.first = None;
                    }
                    x.second = None;
                    x.done = false;
                }
                restart.push(slot.id);
            }
        }
        self.counters.reevaluations += redone;
        for &id in &restart {
            self.recount(id);
        }
        // Live audits of the restarted generations are void.
        let void: Vec<u64> = self
            .leases
            .iter()
            .filter(|(_, l)| l.batch.audit.is_some() && restart.contains(&l.run))
            .map(|(&id, _)| id)
            .collect();
        for lease_id in void {
            self.revoke(lease_id);
        }
    }

    /// Skips the queued audits that no connected worker may take (the only
    /// workers of another name left); returns the runs whose generation that
    /// completed. Called on the service's tick.
    pub fn settle_audits(&mut self) -> Vec<u64> {
        let mut completed = Vec::new();
        let ids: Vec<u64> = self.runs.keys().copied().collect();
        for id in ids {
            let slot = &self.runs[&id];
            if slot.audits_open.is_none_or(|n| n == 0) || slot.run.is_none() {
                continue;
            }
            let stranded: Vec<usize> = slot
                .queue
                .iter()
                .filter_map(|b| {
                    let ex = b.audit.as_ref()?;
                    // A referee's batch waits: two names disagree.
                    let j = slot
                        .samples
                        .binary_search_by_key(&b.start, |x| x.index)
                        .ok()?;
                    (slot.samples[j].second.is_none() && !self.auditor_connected(ex))
                        .then_some(b.start)
                })
                .collect();
            if stranded.is_empty() {
                continue;
            }
            let slot = self.runs.get_mut(&id).expect("run");
            slot.queue
                .retain(|b| b.audit.is_none() || !stranded.contains(&b.start));
            for k in &stranded {
                if let Ok(j) = slot.samples.binary_search_by_key(k, |x| x.index) {
                    slot.samples[j].done = true;
                }
            }
            if let Some(open) = slot.audits_open.as_mut() {
                *open = open.saturating_sub(stranded.len());
            }
            self.counters.audits_skipped += stranded.len() as u64;
            if queue_is_settled(slot) {
                completed.push(id);
            }
            self.recount(id);
        }
        completed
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

    /// Takes a completed generation's run, results (in genome order) and
    /// contributors to apply them.
    pub fn take_completed(&mut self, id: u64) -> Option<Completed> {
        let slot = self.runs.get_mut(&id)?;
        if !queue_is_settled(slot) {
            return None;
        }
        let run = slot.run.take()?;
        let results = slot
            .results
            .drain(..)
            .map(|r| r.expect("complete"))
            .collect();
        let mut by: BTreeMap<&str, u32> = BTreeMap::new();
        for name in slot.by.iter().flatten() {
            *by.entry(name).or_default() += 1;
        }
        let contributors = by.into_iter().map(|(n, k)| (n.to_string(), k)).collect();
        let wire = std::mem::take(&mut slot.wire);
        slot.queue.clear();
        self.recount(id);
        Some(Completed {
            run,
            results,
            contributors,
            wire,
        })
    }

    /// Puts a run back with its next generation pending; `wire` is
    /// [`WireGenomes::of`] of it, or [`WireGenomes::next`] of the
    /// [`Completed::wire`] it came with (the caller makes them off the
    /// lock, and every lease of them shares the bytes).
    pub fn install(&mut self, id: u64, run: Run, wire: WireGenomes) {
        let rate = self.config.audit_rate;
        if let Some(slot) = self.runs.get_mut(&id) {
            Self::prepare(slot, run, wire, rate);
        }
        self.recount(id);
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

/// The work genomes (not audits) in a run's queue.
fn work_in(queue: &VecDeque<Batch>) -> usize {
    queue
        .iter()
        .filter(|b| b.audit.is_none())
        .map(|b| b.end - b.start)
        .sum()
}

/// Whether a slot's generation is complete: every result in and every
/// audit settled.
fn queue_is_settled(slot: &RunSlot) -> bool {
    slot.received == slot.results.len() && slot.audits_open == Some(0)
}

/// The genome indices of a generation that are audited: each with
/// probability `rate`, from a splitmix64 stream of the run and generation
/// (the scheduler's own: a run's generator never sees it).
fn audit_sample(run: u64, generation: u32, n: usize, rate: f64) -> Vec<usize> {
    if rate.is_nan() || rate <= 0.0 {
        return Vec::new();
    }
    let seed = splitmix64(AUDIT_SALT ^ splitmix64(run) ^ u64::from(generation).rotate_left(32));
    (0..n)
        .filter(|&k| {
            let u = (splitmix64(seed.wrapping_add(k as u64)) >> 11) as f64 / (1u64 << 53) as f64;
            u < rate
        })
        .collect()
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
    fn answer(a: &encoded::Assign, base: f64) -> encoded::WorkerResult {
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
        .into()
    }

    /// Where an Assign's genomes start in the generation (its first
    /// genome's position among the slot's genomes).
    fn start_of(s: &Scheduler, a: &encoded::Assign) -> usize {
        let slot = s.run(a.run_id).expect("run");
        slot.wire
            .pending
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
        let results = s.take_completed(1).expect("complete").results;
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

    #[test]
    fn a_worker_with_more_slots_than_the_batch_limit_gets_batches_of_the_limit() {
        // Hello allows up to MAX_SLOTS (4096) slots, far above max_batch
        // (128): the batch's lower bound (one genome per slot) must give way
        // to the limit, not panic under the scheduler's lock. Before the
        // fix, `clamp(slots, max_batch)` panicked here.
        let t0 = Instant::now();
        let mut s = scheduler();
        s.config.max_batch = 5;
        let (w, mut rx) = worker(&mut s, 7, t0);
        s.pump(t0);
        let first = assigns(&mut rx);
        let sizes: Vec<usize> = first.iter().map(|a| a.genomes.len()).collect();
        assert_eq!(sizes, vec![5, 5, 2], "no speed known yet");
        // A measured speed far above the limit is capped too.
        let mut r = answer(&first[0], 1.0);
        r.busy_micros = 1;
        assert_eq!(s.result(w, r, t0), ResultOutcome::Accepted);
        s.add_run(2, run(), ProfileKind::Corrected);
        s.pump(t0);
        let sizes: Vec<usize> = assigns(&mut rx).iter().map(|a| a.genomes.len()).collect();
        assert_eq!(sizes, vec![5, 5, 2], "a fast worker");
    }

    #[test]
    fn a_lease_deadline_covers_the_work_queued_before_it() {
        // A slow worker's pipeline holds many batches; each lease's
        // deadline must leave time for the batches queued ahead of it, or
        // leases would expire while waiting at a healthy worker.
        let t0 = Instant::now();
        let mut s = scheduler();
        s.config.min_deadline = Duration::from_millis(1);
        let (w1, mut rx1) = worker(&mut s, 2, t0);
        s.pump(t0);
        let first = assigns(&mut rx1);
        // 2 genomes in 1 s of CPU: 2 genomes/s per slot, 4/s for the worker.
        let mut r = answer(&first[0], 1.0);
        r.busy_micros = 1_000_000;
        assert_eq!(s.result(w1, r, t0), ResultOutcome::Accepted);
        let queued = POPULATION - 2;
        s.add_run(2, run(), ProfileKind::Corrected);
        let before = unix_ms_in(Duration::ZERO);
        s.pump(t0);
        let leased = assigns(&mut rx1);
        assert_eq!(
            leased.iter().map(|a| a.genomes.len()).sum::<usize>(),
            POPULATION
        );
        let mut ahead = queued;
        for a in &leased {
            ahead += a.genomes.len();
            // deadline_factor 4 x (genomes queued up to and with this one) / 4 per s.
            let due = before + (4.0 * ahead as f64 / 4.0 * 1000.0) as i64;
            assert!(a.deadline_unix_ms >= due, "{} < {due}", a.deadline_unix_ms);
            assert!(
                a.deadline_unix_ms <= due + 2000,
                "{} > {due}",
                a.deadline_unix_ms
            );
        }
    }

    /// An evaluation that depends on the genome only (what an honest
    /// worker computes), or with its last fitness bit flipped (a liar).
    fn evaluate(genome: &[u8], liar: bool) -> v1::Evaluation {
        let h = genome.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
            (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
        });
        let fitness = 0.5 + (h >> 12) as f64 / (1u64 << 53) as f64;
        v1::Evaluation {
            fitness: if liar {
                f64::from_bits(fitness.to_bits() ^ 1)
            } else {
                fitness
            },
            brain_steps: vec![v1::BrainSteps { steps: vec![450] }],
            robot_steps: 450,
            ..Default::default()
        }
    }

    fn answer_by_genome(a: &encoded::Assign, liar: bool) -> encoded::WorkerResult {
        v1::Result {
            lease_id: a.lease_id,
            attempt: a.attempt,
            evaluations: a
                .genomes
                .iter()
                .enumerate()
                .map(|(i, g)| v1::GenomeResult {
                    index: i as u32,
                    evaluation: Some(evaluate(g, liar)),
                })
                .collect(),
            busy_micros: 1000,
        }
        .into()
    }

    /// A scheduler auditing every genome, with run 1 added.
    fn auditing() -> Scheduler {
        let mut s = Scheduler::new(SchedulerConfig {
            heartbeat: Duration::from_secs(1),
            min_deadline: Duration::from_secs(30),
            audit_rate: 1.0,
            ..SchedulerConfig::default()
        });
        s.add_run(1, run(), ProfileKind::Corrected);
        s
    }

    struct TestWorker {
        id: u64,
        name: &'static str,
        inbox: Inbox,
        liar: bool,
        /// Genomes this worker was given, by content.
        seen: Vec<prost::bytes::Bytes>,
    }

    fn join(s: &mut Scheduler, name: &'static str, liar: bool, now: Instant) -> TestWorker {
        let (tx, inbox) = mpsc::channel(1024);
        let id = s.connect(name.into(), 2, "test".into(), tx, now);
        TestWorker {
            id,
            name,
            inbox,
            liar,
            seen: Vec::new(),
        }
    }

    /// Pumps and answers every lease until run 1's generation completes;
    /// returns how many rounds that took (None: it never did).
    fn drive(s: &mut Scheduler, workers: &mut [TestWorker], now: Instant) -> Option<usize> {
        for round in 0..50 {
            s.pump(now);
            let mut done = false;
            for w in workers.iter_mut() {
                for a in assigns(&mut w.inbox) {
                    w.seen.extend(a.genomes.iter().cloned());
                    if s.result(w.id, answer_by_genome(&a, w.liar), now)
                        == ResultOutcome::Completed(1)
                    {
                        done = true;
                    }
                }
            }
            if done {
                return Some(round);
            }
        }
        None
    }

    #[test]
    fn audits_go_to_a_worker_of_another_name_and_agreeing_ones_complete_the_generation() {
        let now = Instant::now();
        let mut s = auditing();
        let mut ws = vec![join(&mut s, "a", false, now), join(&mut s, "b", false, now)];
        assert!(drive(&mut s, &mut ws, now).is_some());
        // Every genome was evaluated twice, once by each name.
        let genomes = s.run(1).unwrap().wire.pending.clone();
        for g in &genomes {
            let by: Vec<&str> = ws
                .iter()
                .filter(|w| w.seen.contains(g))
                .map(|w| w.name)
                .collect();
            assert_eq!(by, ["a", "b"], "each genome on both workers");
        }
        assert_eq!(s.counters.audits_sent, POPULATION as u64);
        assert_eq!(s.counters.audits_agreed, POPULATION as u64);
        assert_eq!(s.counters.quarantines, 0);
        let results = s.take_completed(1).expect("complete").results;
        for (g, r) in genomes.iter().zip(&results) {
            assert_eq!(r.fitness.to_bits(), evaluate(g, false).fitness.to_bits());
        }
    }

    #[test]
    fn a_worker_that_computes_wrong_bits_is_quarantined_and_its_results_are_evaluated_again() {
        let now = Instant::now();
        let mut s = auditing();
        let mut ws = vec![
            join(&mut s, "liar", true, now),
            join(&mut s, "b", false, now),
            join(&mut s, "c", false, now),
        ];
        assert!(
            drive(&mut s, &mut ws, now).is_some(),
            "the generation completes"
        );
        let q: Vec<&str> = s.quarantined().map(|q| q.name.as_str()).collect();
        assert_eq!(q, ["liar"]);
        assert_eq!(s.take_quarantines().len(), 1);
        assert!(s.counters.audits_disagreed >= 1 && s.counters.reevaluations >= 1);
        let genomes = s.run(1).unwrap().wire.pending.clone();
        let Completed {
            run,
            results,
            contributors,
            ..
        } = s.take_completed(1).expect("complete");
        for (g, r) in genomes.iter().zip(&results) {
            assert_eq!(
                r.fitness.to_bits(),
                evaluate(g, false).fitness.to_bits(),
                "only honest bits are applied"
            );
        }
        let names: Vec<&str> = contributors.iter().map(|(n, _)| n.as_str()).collect();
        assert!(names.iter().all(|&n| n == "b" || n == "c"), "{names:?}");
        assert_eq!(
            contributors.iter().map(|(_, k)| *k as usize).sum::<usize>(),
            POPULATION,
            "every result has its contributor"
        );
        // Quarantined: no more work until released.
        let next = WireGenomes::of(&run);
        s.install(1, run, next);
        let before = ws[0].seen.len();
        s.pump(now);
        assert!(
            assigns(&mut ws[0].inbox).is_empty(),
            "no lease for a quarantined name"
        );
        assert_eq!(ws[0].seen.len(), before);
        assert!(s.release("liar"));
        assert!(!s.release("liar"));
        for a in assigns(&mut ws[1].inbox)
            .into_iter()
            .chain(assigns(&mut ws[2].inbox))
        {
            s.result(
                if a.lease_id % 2 == 0 {
                    ws[1].id
                } else {
                    ws[2].id
                },
                answer_by_genome(&a, false),
                now,
            );
        }
    }

    #[test]
    fn with_one_worker_name_audits_are_skipped_and_counted() {
        let now = Instant::now();
        let mut s = auditing();
        let mut ws = vec![join(&mut s, "only", false, now)];
        assert_eq!(
            drive(&mut s, &mut ws, now),
            Some(0),
            "complete without audits"
        );
        assert_eq!(s.counters.audits_skipped, POPULATION as u64);
        assert_eq!(s.counters.audits_sent, 0);
    }

    #[test]
    fn an_audit_whose_auditor_leaves_is_skipped_on_the_tick() {
        let now = Instant::now();
        let mut s = auditing();
        let mut a = join(&mut s, "a", false, now);
        let mut b = join(&mut s, "b", false, now);
        // Every genome evaluated once; the audits are queued, not yet leased.
        s.pump(now);
        for w in [&mut a, &mut b] {
            for x in assigns(&mut w.inbox) {
                assert_eq!(
                    s.result(w.id, answer_by_genome(&x, false), now),
                    ResultOutcome::Accepted
                );
            }
        }
        // b leaves: what a evaluated has no auditor of another name left.
        s.disconnect(b.id);
        assert!(s.settle_audits().is_empty() || s.counters.audits_skipped > 0);
        let skipped = s.counters.audits_skipped;
        assert!(skipped > 0, "a's genomes' audits are skipped");
        // a still audits what b evaluated (if b evaluated anything).
        let mut done = s.run(1).is_some_and(queue_is_settled);
        for _ in 0..10 {
            s.pump(now);
            for x in assigns(&mut a.inbox) {
                done |=
                    s.result(a.id, answer_by_genome(&x, false), now) == ResultOutcome::Completed(1);
            }
        }
        assert!(
            done,
            "the generation completes without the departed auditor"
        );
        assert_eq!(skipped + s.counters.audits_agreed, POPULATION as u64);
        assert!(s.take_completed(1).is_some());
    }

    #[test]
    fn the_audit_sample_is_the_rate_on_average_and_its_own_stream() {
        let n = 300;
        let total: usize = (1..=200).map(|g| audit_sample(7, g, n, 0.01).len()).sum();
        let mean = total as f64 / 200.0;
        assert!((mean - 3.0).abs() < 0.6, "mean sample {mean} of 300 at 1%");
        assert_eq!(audit_sample(7, 5, n, 0.01), audit_sample(7, 5, n, 0.01));
        assert_ne!(audit_sample(7, 5, n, 0.5), audit_sample(8, 5, n, 0.5));
        assert!(audit_sample(7, 5, n, 0.0).is_empty());
        assert_eq!(audit_sample(7, 5, n, 1.0).len(), n);
    }
}
