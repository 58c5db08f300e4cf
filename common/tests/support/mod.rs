//! Shared by the golden and change-detector tests: the golden.tsv form of results.

use common::evaluate::Evaluation;

/// Robot 0's brain use per environment as golden.tsv prints it: `a/b/c`,
/// trailing zero brains dropped, environments joined by `;`.
pub fn brains_of(e: &Evaluation) -> String {
    e.envs
        .iter()
        .map(|env| {
            let mut s = env.robots[0].brain_steps.clone();
            while s.len() > 1 && s.last() == Some(&0) {
                s.pop();
            }
            s.iter().map(u64::to_string).collect::<Vec<_>>().join("/")
        })
        .collect::<Vec<_>>()
        .join(";")
}
