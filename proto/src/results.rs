//! The master's reading of a Result as workers write it: one pass over the bytes into [`WorkerMessage`], any other input left to prost.
//!
//! Every lease comes back as one `WorkerMessage` holding a `Result`, and
//! prost read it field by field through its generic machinery: a decode
//! context, a closure and an error mapping per field, and vectors grown one
//! push at a time (the outer and each inner vector of brain steps, the
//! lease's evaluations). That was about 1,300 master instructions per
//! evaluation with real workers, this reading about 880
//! (`docs/performance.md` section 3, eighth round).
//!
//! Workers (prost's encoder) write a Result in one shape: each field at
//! most once and in tag order (a repeated field's elements in a row),
//! one-byte keys, repeated scalars packed. [`read_canonical_result`] reads
//! exactly that shape, sizing each vector before filling it, and declines
//! anything else: another message, a field out of order or twice, an
//! unknown field, an unpacked repeated scalar, a `uint32` above its range,
//! a malformed varint or length. The master's decoder
//! ([`ReadSlice::read_slice`](crate::encoded::ReadSlice::read_slice)) then
//! hands the bytes to prost, so its answers, and its errors, are prost's
//! for every input (`tests/wire.rs` and the `work_messages` fuzz target
//! compare them on random, damaged and hand-built messages).
//!
//! Written by hand because prost has no way to read a message straight
//! from a slice with its vectors sized in advance, and no crate does.

use common::brain_steps::BrainSteps;
use smallvec::SmallVec;

use crate::encoded::{Evaluation, GenomeResult, WorkerBody, WorkerMessage, WorkerResult};

/// A key byte: field `tag` with wire type `wire` (0 varint, 1 64-bit, 2
/// length-delimited, 5 32-bit), as one byte (tags below 16).
const fn key(tag: u8, wire: u8) -> u8 {
    (tag << 3) | wire
}

/// `WorkerMessage.result` (field 3).
const MESSAGE_RESULT: u8 = key(3, 2);
/// `Result.lease_id`, `attempt`, `evaluations`, `busy_micros`.
const RESULT_LEASE: u8 = key(1, 0);
const RESULT_ATTEMPT: u8 = key(2, 0);
const RESULT_EVALUATIONS: u8 = key(3, 2);
const RESULT_BUSY: u8 = key(4, 0);
/// `GenomeResult.index`, `evaluation`.
const GENOME_INDEX: u8 = key(1, 0);
const GENOME_EVALUATION: u8 = key(2, 2);
/// `Evaluation.fitness`, `per_env` (packed), `brain_steps`, `collisions`,
/// `robot_steps`.
const EVAL_FITNESS: u8 = key(1, 1);
const EVAL_PER_ENV: u8 = key(2, 2);
const EVAL_BRAIN_STEPS: u8 = key(3, 2);
const EVAL_COLLISIONS: u8 = key(4, 0);
const EVAL_ROBOT_STEPS: u8 = key(5, 0);
/// `BrainSteps.steps` (packed).
const STEPS: u8 = key(1, 2);

/// A message's bytes being read.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn new(bytes: &'a [u8]) -> Reader<'a> {
        Reader { bytes, at: 0 }
    }

    fn done(&self) -> bool {
        self.at == self.bytes.len()
    }

    /// A one-byte key; None for a longer one.
    #[inline]
    fn key(&mut self) -> Option<u8> {
        let b = *self.bytes.get(self.at)?;
        self.at += 1;
        (b < 0x80).then_some(b)
    }

    /// A varint as prost reads one: at most 10 bytes, the tenth at most 1,
    /// the value in the low 64 bits (longer encodings of a value than its
    /// shortest are the same value to prost). One byte is the common case.
    #[inline(always)]
    fn varint(&mut self) -> Option<u64> {
        let b = *self.bytes.get(self.at)?;
        if b < 0x80 {
            self.at += 1;
            return Some(u64::from(b));
        }
        self.long_varint()
    }

    #[inline(never)]
    fn long_varint(&mut self) -> Option<u64> {
        let mut v = 0;
        for k in 0..10 {
            let b = *self.bytes.get(self.at)?;
            self.at += 1;
            if k == 9 && b > 1 {
                return None;
            }
            v |= u64::from(b & 0x7f) << (7 * k);
            if b < 0x80 {
                return Some(v);
            }
        }
        None
    }

    /// A little-endian 64-bit value.
    #[inline]
    fn fixed64(&mut self) -> Option<u64> {
        let end = self.at.checked_add(8)?;
        let b: [u8; 8] = self.bytes.get(self.at..end)?.try_into().ok()?;
        self.at = end;
        Some(u64::from_le_bytes(b))
    }

    /// A length-delimited body.
    #[inline]
    fn delimited(&mut self) -> Option<&'a [u8]> {
        let n = usize::try_from(self.varint()?).ok()?;
        let end = self.at.checked_add(n)?;
        let body = self.bytes.get(self.at..end)?;
        self.at = end;
        Some(body)
    }

    /// The next key, if it keeps the order a canonical message has: a tag
    /// above the last one's, or the same key again when `repeated` is it.
    #[inline]
    fn next_key(&mut self, last: &mut u8, repeated: u8) -> Option<u8> {
        let k = self.key()?;
        if k >> 3 > *last >> 3 || (k == *last && k == repeated) {
            *last = k;
            Some(k)
        } else {
            None
        }
    }

    /// How many length-delimited fields `key` follow from here in a row,
    /// as far as they lie within the body (the reading proper checks them):
    /// a repeated field's length, to size its vector before filling it.
    #[inline]
    fn run_of(&self, key: u8) -> usize {
        let mut ahead = Reader {
            bytes: self.bytes,
            at: self.at,
        };
        let mut n = 0;
        while ahead.key() == Some(key) && ahead.delimited().is_some() {
            n += 1;
        }
        n
    }
}

/// The `WorkerMessage` in `bytes` when it is a Result in the shape
/// workers write (see the module's doc), read as prost reads it; None for
/// any other input, which prost then reads or refuses.
pub fn read_canonical_result(bytes: &[u8]) -> Option<WorkerMessage> {
    let mut r = Reader::new(bytes);
    if r.key()? != MESSAGE_RESULT {
        return None;
    }
    let body = r.delimited()?;
    if !r.done() {
        return None;
    }
    Some(WorkerMessage {
        body: Some(WorkerBody::Result(result(body)?)),
    })
}

fn result(bytes: &[u8]) -> Option<WorkerResult> {
    let mut out = WorkerResult {
        lease_id: 0,
        attempt: 0,
        evaluations: Vec::new(),
        busy_micros: 0,
    };
    let mut r = Reader::new(bytes);
    let mut last = 0;
    while !r.done() {
        match r.next_key(&mut last, RESULT_EVALUATIONS)? {
            RESULT_LEASE => out.lease_id = r.varint()?,
            RESULT_ATTEMPT => out.attempt = u32::try_from(r.varint()?).ok()?,
            RESULT_EVALUATIONS => {
                let body = r.delimited()?;
                if out.evaluations.is_empty() {
                    out.evaluations = Vec::with_capacity(1 + r.run_of(RESULT_EVALUATIONS));
                }
                // Filled where it lies: an evaluation is about 90 bytes,
                // each move of it a copy.
                out.evaluations.push(GenomeResult {
                    index: 0,
                    evaluation: None,
                });
                let g = out.evaluations.last_mut().expect("just pushed");
                genome_result(body, g)?;
            }
            RESULT_BUSY => out.busy_micros = r.varint()?,
            _ => return None,
        }
    }
    Some(out)
}

fn genome_result(bytes: &[u8], out: &mut GenomeResult) -> Option<()> {
    let mut r = Reader::new(bytes);
    let mut last = 0;
    while !r.done() {
        match r.next_key(&mut last, 0)? {
            GENOME_INDEX => out.index = u32::try_from(r.varint()?).ok()?,
            GENOME_EVALUATION => {
                evaluation(r.delimited()?, out.evaluation.insert(Evaluation::default()))?
            }
            _ => return None,
        }
    }
    Some(())
}

fn evaluation(bytes: &[u8], out: &mut Evaluation) -> Option<()> {
    let mut r = Reader::new(bytes);
    let mut last = 0;
    while !r.done() {
        match r.next_key(&mut last, EVAL_BRAIN_STEPS)? {
            EVAL_FITNESS => out.fitness = f64::from_bits(r.fixed64()?),
            EVAL_PER_ENV => per_env(r.delimited()?, &mut out.per_env)?,
            EVAL_BRAIN_STEPS => {
                let body = r.delimited()?;
                if out.brain_steps.is_empty() {
                    // Room for every robot's row, each with as many values
                    // as the first: each varint ends in its one byte below
                    // 0x80, and so do the first row's key and length. One
                    // robot of up to four brains stays inline. Never more
                    // values than the body has bytes, whatever the rows
                    // claim (a long first row then many empty ones).
                    let rows = 1 + r.run_of(EVAL_BRAIN_STEPS);
                    let first = body.iter().filter(|&&b| b < 0x80).count();
                    let values = rows.saturating_mul(first.saturating_sub(2));
                    out.brain_steps.reserve(rows, values.min(bytes.len()));
                }
                steps(body, &mut out.brain_steps)?;
            }
            EVAL_COLLISIONS => out.collisions = r.varint()?,
            EVAL_ROBOT_STEPS => out.robot_steps = r.varint()?,
            _ => return None,
        }
    }
    Some(())
}

/// A packed body of doubles, appended to `out`.
fn per_env(bytes: &[u8], out: &mut SmallVec<[f64; 2]>) -> Option<()> {
    let values = bytes.chunks_exact(8);
    if !values.remainder().is_empty() {
        return None;
    }
    for b in values {
        out.push(f64::from_bits(u64::from_le_bytes(b.try_into().ok()?)));
    }
    Some(())
}

/// A `BrainSteps` body (empty, or its packed `steps` alone) as the next
/// row of `out`.
fn steps(bytes: &[u8], out: &mut BrainSteps) -> Option<()> {
    out.start_row();
    let mut r = Reader::new(bytes);
    if r.done() {
        return Some(());
    }
    if r.key()? != STEPS {
        return None;
    }
    let packed = r.delimited()?;
    if !r.done() {
        return None;
    }
    let mut p = Reader::new(packed);
    while !p.done() {
        out.push(p.varint()?);
    }
    Some(())
}
