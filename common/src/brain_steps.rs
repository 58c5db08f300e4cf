//! Per robot, the steps each brain acted, as the master keeps them for every evaluated genome: one flat list, inline up to four values.
//!
//! The wire and the stored forms are nested lists, one per robot
//! (`BrainSteps` messages on the wire, `[[...], ...]` in JSON and in
//! postcard), and the master once held them so: two allocations per
//! evaluation at least (the outer list and each robot's), made when a
//! Result was read and freed when the genome left the population (about
//! 300 master instructions per evaluation, `docs/performance.md` section 3,
//! eighth round). Every domain but team patrol has one robot with at most
//! four brains, so [`BrainSteps`] holds the values in one list that lives
//! inline up to four values, and where each robot's row ends in another,
//! inline up to two rows; rows may differ in length, as the wire allows.
//! Serde sees the nested form, so checkpoints, result logs and JSON are
//! the bytes they were.

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use smallvec::SmallVec;

/// Per robot, the steps each brain acted (see the module's doc).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BrainSteps {
    /// Every row's values, row after row.
    steps: SmallVec<[u64; 4]>,
    /// Where each row ends in `steps`. A `u32` is enough: 2^32 values would
    /// be 32 GiB, and the master reads messages of at most 16 MiB.
    ends: SmallVec<[u32; 2]>,
}

impl BrainSteps {
    /// No rows.
    pub fn new() -> BrainSteps {
        BrainSteps::default()
    }

    /// Starts a new row, empty; [`BrainSteps::push`] fills it.
    #[inline]
    pub fn start_row(&mut self) {
        self.ends.push(self.row_end());
    }

    /// Appends `v` to the last row (starting the first row if there is
    /// none).
    #[inline]
    pub fn push(&mut self, v: u64) {
        if self.ends.is_empty() {
            self.start_row();
        }
        self.steps.push(v);
        if let Some(end) = self.ends.last_mut() {
            *end += 1;
        }
    }

    /// Appends `row` as a new row.
    pub fn push_row(&mut self, row: &[u64]) {
        self.steps.extend_from_slice(row);
        self.ends.push(self.row_end() + row.len() as u32);
    }

    /// Room for `rows` rows and `steps` values in all.
    pub fn reserve(&mut self, rows: usize, steps: usize) {
        self.ends.reserve(rows);
        self.steps.reserve(steps);
    }

    fn row_end(&self) -> u32 {
        self.ends.last().copied().unwrap_or(0)
    }

    /// The number of rows (robots).
    pub fn len(&self) -> usize {
        self.ends.len()
    }

    /// Whether there is no row.
    pub fn is_empty(&self) -> bool {
        self.ends.is_empty()
    }

    /// The rows, robot by robot.
    pub fn rows(&self) -> impl ExactSizeIterator<Item = &[u64]> + Clone + '_ {
        (0..self.ends.len()).map(|k| {
            let start = if k == 0 { 0 } else { self.ends[k - 1] };
            &self.steps[start as usize..self.ends[k] as usize]
        })
    }

    /// The nested form: one vector per robot.
    pub fn to_vecs(&self) -> Vec<Vec<u64>> {
        self.rows().map(<[u64]>::to_vec).collect()
    }

    /// Brains that acted in at least `min_share` of all robots' steps (see
    /// [`crate::evaluate::brains_used`]).
    pub fn brains_used(&self, min_share: f64) -> usize {
        let rows: SmallVec<[&[u64]; 4]> = self.rows().collect();
        crate::evaluate::brains_used(&rows, min_share)
    }
}

impl From<&[Vec<u64>]> for BrainSteps {
    fn from(rows: &[Vec<u64>]) -> BrainSteps {
        let mut out = BrainSteps::new();
        out.reserve(rows.len(), rows.iter().map(Vec::len).sum());
        for r in rows {
            out.push_row(r);
        }
        out
    }
}

impl From<Vec<Vec<u64>>> for BrainSteps {
    fn from(rows: Vec<Vec<u64>>) -> BrainSteps {
        BrainSteps::from(rows.as_slice())
    }
}

impl Serialize for BrainSteps {
    /// As `Vec<Vec<u64>>`: a sequence of rows, each a sequence of values.
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.rows())
    }
}

impl<'de> Deserialize<'de> for BrainSteps {
    /// From the nested form [`BrainSteps::serialize`] writes.
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<BrainSteps, D::Error> {
        Vec::<Vec<u64>>::deserialize(d).map(BrainSteps::from)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cases() -> Vec<Vec<Vec<u64>>> {
        vec![
            vec![],
            vec![vec![]],
            vec![vec![450]],
            vec![vec![3, 0, 1 << 40]],
            vec![vec![1, 2, 3, 4, 5]],
            vec![vec![1, 2], vec![], vec![7, 8, 9]],
            vec![vec![], vec![]],
            (0..5).map(|r| (0..r).collect()).collect(),
        ]
    }

    #[test]
    fn rows_are_the_nested_form() {
        for nested in cases() {
            let b = BrainSteps::from(nested.clone());
            assert_eq!(b.len(), nested.len());
            assert_eq!(b.is_empty(), nested.is_empty());
            assert_eq!(b.to_vecs(), nested);
            assert_eq!(b.rows().len(), nested.len());
            // Built value by value, as a decoder does.
            let mut pushed = BrainSteps::new();
            for r in &nested {
                pushed.start_row();
                for &v in r {
                    pushed.push(v);
                }
            }
            assert_eq!(pushed, b);
            assert_eq!(
                b.brains_used(0.0),
                crate::evaluate::brains_used(&nested, 0.0)
            );
            assert_eq!(
                b.brains_used(0.3),
                crate::evaluate::brains_used(&nested, 0.3)
            );
        }
        // Different rows are different values, even with the same values.
        assert_ne!(
            BrainSteps::from(vec![vec![1], vec![2]]),
            BrainSteps::from(vec![vec![1, 2]])
        );
        // A push with no row starts the first.
        let mut b = BrainSteps::new();
        b.push(5);
        assert_eq!(b.to_vecs(), vec![vec![5]]);
    }

    #[test]
    fn serde_sees_the_nested_form() {
        for nested in cases() {
            let b = BrainSteps::from(nested.clone());
            let json = serde_json::to_string(&b).expect("serialises");
            assert_eq!(json, serde_json::to_string(&nested).expect("serialises"));
            let back: BrainSteps = serde_json::from_str(&json).expect("parses");
            assert_eq!(back, b);
        }
    }
}
