//! The master's single SQLite writer: applied steps from every run, grouped
//! into shared transactions (group commit).
//!
//! SQLite allows one writer at a time, so the master's apply threads do all
//! the CPU work (reproduction, serialising results, champions and
//! snapshots) in parallel and hand the finished [`StepWrite`] to this
//! thread with what to do once it is stored, and go on to the next run.
//! Whatever queued while one transaction was committing goes into the
//! next, so under load many runs' generations share one commit, and with
//! one run at a time nothing waits.

use std::sync::Arc;
use std::sync::mpsc;

use crate::store::{StepWrite, Store};

/// Most steps in one transaction (a bound on its size, not a wait).
pub const MAX_GROUP: usize = 256;

/// What to do once a step's transaction has ended (Err: SQLite's message).
pub type Then = Box<dyn FnOnce(Result<(), String>) + Send>;

struct Job {
    write: StepWrite,
    then: Then,
}

/// A handle to the writer thread. Dropping it lets the thread finish what
/// is queued and waits for it, so the thread's handle on the store (and
/// with it the SQLite connection, whose close folds the WAL into the
/// database file) is gone before the master's own.
pub struct Writer {
    jobs: Option<mpsc::Sender<Job>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Writer {
    fn drop(&mut self) {
        self.jobs.take();
        if let Some(t) = self.thread.take()
            && t.thread().id() != std::thread::current().id()
        {
            let _ = t.join();
        }
    }
}

impl Writer {
    /// Starts the writer thread over `store`.
    pub fn start(store: Arc<Store>) -> std::io::Result<Writer> {
        let (jobs, rx) = mpsc::channel::<Job>();
        let thread = std::thread::Builder::new()
            .name("mbh-writer".into())
            .spawn(move || {
                while let Ok(first) = rx.recv() {
                    let mut group = vec![first];
                    while group.len() < MAX_GROUP {
                        match rx.try_recv() {
                            Ok(j) => group.push(j),
                            Err(_) => break,
                        }
                    }
                    let writes: Vec<&StepWrite> = group.iter().map(|j| &j.write).collect();
                    let result = store.write_steps(&writes).map_err(|e| e.to_string());
                    metrics::histogram!("mbh_commit_steps").record(group.len() as f64);
                    for j in group {
                        (j.then)(result.clone());
                    }
                }
            })?;
        Ok(Writer {
            jobs: Some(jobs),
            thread: Some(thread),
        })
    }

    /// Queues one step; `then` runs on the writer thread once its
    /// transaction has committed or failed, in submission order.
    pub fn submit(&self, write: StepWrite, then: Then) {
        let job = Job { write, then };
        let Some(jobs) = &self.jobs else {
            return (job.then)(Err("the database writer has stopped".into()));
        };
        if let Err(mpsc::SendError(job)) = jobs.send(job) {
            (job.then)(Err("the database writer has stopped".into()));
        }
    }
}
