//! Genome ids to places in the population list, as reproduction and speciation look them up: a table for the recent ids, a map for the rest.
//!
//! A generation builds such an index several times (statistics, parent
//! selection, rebuilding the list, finding the species' representatives
//! before the offspring are speciated, the champion), each over the whole
//! population, and a hash map insert per individual was
//! about 700 master instructions per evaluation in all (`docs/performance.md`
//! section 3, eighth round). Genome ids are handed out one after another,
//! so all of a generation's offspring and nearly all elites lie within two
//! populations' worth of the newest id: those go into a table indexed by
//! `id - base`, and only ids older than that (long-lived elites) into a
//! map. Answers are a hash map's: the last place given for an id wins.

use std::ops::Index;

use rustc_hash::FxHashMap as HashMap;

/// Genome ids to list positions (see the module's doc).
#[derive(Debug, Default)]
pub struct IdIndex {
    /// The table's first id.
    base: u64,
    /// The position of id `base + k` at `k`; [`ABSENT`] where no
    /// individual has it.
    table: Vec<usize>,
    /// How far above `base` the table may grow (ids beyond go to `older`
    /// too, so a stray id cannot make the table large).
    limit: u64,
    /// Ids outside the table.
    older: HashMap<u64, usize>,
}

/// A table entry no individual has.
const ABSENT: usize = usize::MAX;

impl IdIndex {
    /// The index of `ids`, in list order.
    pub fn of(ids: impl ExactSizeIterator<Item = u64> + Clone) -> IdIndex {
        let n = ids.len() as u64;
        let newest = ids.clone().max().unwrap_or(0);
        // Two populations below the newest id, and room for the offspring
        // to come above it.
        let base = newest.saturating_sub(2 * n);
        let mut index = IdIndex {
            base,
            table: Vec::with_capacity((3 * n + 1) as usize),
            limit: 4 * n + 64,
            older: HashMap::default(),
        };
        index.table.resize((newest - base) as usize + 1, ABSENT);
        for (k, id) in ids.enumerate() {
            index.insert(id, k);
        }
        index
    }

    /// Records that `id` is at `position`.
    pub fn insert(&mut self, id: u64, position: usize) {
        match id.checked_sub(self.base) {
            Some(k) if k < self.limit => {
                let k = k as usize;
                if k >= self.table.len() {
                    self.table.resize(k + 1, ABSENT);
                }
                self.table[k] = position;
            }
            _ => {
                self.older.insert(id, position);
            }
        }
    }

    /// The table entry of `id`, if it falls in the table.
    #[inline]
    fn slot(&self, id: u64) -> Option<&usize> {
        let k = id.checked_sub(self.base)?;
        self.table.get(usize::try_from(k).ok()?)
    }

    /// Where `id` is, if an individual has it.
    #[inline]
    pub fn get(&self, id: u64) -> Option<usize> {
        match self.slot(id) {
            Some(&p) if p != ABSENT => Some(p),
            _ => self.older.get(&id).copied(),
        }
    }
}

impl Index<&u64> for IdIndex {
    type Output = usize;

    /// Where `id` is; panics when no individual has it, as a map's index
    /// does.
    #[inline]
    fn index(&self, id: &u64) -> &usize {
        match self.slot(*id) {
            Some(p) if *p != ABSENT => p,
            _ => self
                .older
                .get(id)
                .unwrap_or_else(|| panic!("no individual has genome id {id}")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against a hash map, on id lists shaped as populations are (a run of
    /// recent ids, a few old ones, repeats) and on stray ones.
    #[test]
    fn answers_as_a_map_does() {
        let mut state = 7u64;
        let mut next = || {
            state = common::rng::splitmix64(state);
            state
        };
        for case in 0..400u64 {
            let n = (next() % 400) as usize;
            let newest = 1 + next() % 100_000;
            let ids: Vec<u64> = (0..n)
                .map(|_| match next() % 10 {
                    0 => next() % newest.max(1),              // an old elite
                    1 if case % 7 == 0 => next(),             // a stray id
                    _ => newest.saturating_sub(next() % 700), // recent
                })
                .collect();
            let mut index = IdIndex::of(ids.iter().copied());
            let mut map: HashMap<u64, usize> =
                ids.iter().enumerate().map(|(k, &id)| (id, k)).collect();
            // Offspring added after, above the newest id and beyond.
            for k in 0..(next() % 300) {
                let id = match k % 50 {
                    49 => next(),
                    _ => newest + 1 + k,
                };
                index.insert(id, n + k as usize);
                map.insert(id, n + k as usize);
            }
            for (&id, &p) in &map {
                assert_eq!(index.get(id), Some(p), "case {case} id {id}");
                assert_eq!(index[&id], p);
            }
            for _ in 0..200 {
                let id = match next() % 3 {
                    0 => next(),
                    _ => newest.saturating_sub(next() % 1000) + next() % 400,
                };
                assert_eq!(index.get(id), map.get(&id).copied(), "case {case} id {id}");
            }
        }
    }

    #[test]
    #[should_panic(expected = "no individual has genome id 5")]
    fn a_missing_id_panics_as_a_map_index_does() {
        let index = IdIndex::of([1u64, 2, 3].into_iter());
        let _ = index[&5];
    }
}
