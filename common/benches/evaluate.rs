//! Criterion benches of the evaluation core: decoding a genome into brains
//! (shared CPPN queries) and one episode of each domain.
//!
//! `cargo bench -p common --bench evaluate`; `-- --test` runs each once.

use std::hint::black_box;

use common::evaluate::{build_minds, evaluate, simulate};
use common::profile::{Corrected, Original};
use common::sample::sample_genome;
use common::{Domain, Method, ProfileKind};
use criterion::{Criterion, criterion_group, criterion_main};

fn decode(c: &mut Criterion) {
    let mut g = c.benchmark_group("decode");
    for (domain, method) in [
        (Domain::TeamPatrol, Method::OneModule),
        (Domain::DualTask, Method::ThreeModules),
    ] {
        let genome = sample_genome(domain, method, 1, 3);
        g.bench_function(format!("{domain}/{method}"), |b| {
            b.iter(|| build_minds::<Corrected>(black_box(&genome), domain, method))
        });
    }
    g.finish();
}

fn episodes(c: &mut Criterion) {
    let mut g = c.benchmark_group("episode");
    g.sample_size(20);
    for &domain in Domain::ALL {
        for method in [Method::OneModule, Method::ThreeModules] {
            let genome = sample_genome(domain, method, 1, 3);
            let minds = build_minds::<Corrected>(&genome, domain, method);
            g.bench_function(format!("{domain}/{method}/corrected"), |b| {
                b.iter_batched_ref(
                    || minds.clone(),
                    |m| simulate::<Corrected, _>(m, domain, method, false),
                    criterion::BatchSize::SmallInput,
                )
            });
        }
        let genome = sample_genome(domain, Method::OneModule, 1, 3);
        let minds = build_minds::<Original>(&genome, domain, Method::OneModule);
        g.bench_function(format!("{domain}/1M/original"), |b| {
            b.iter_batched_ref(
                || minds.clone(),
                |m| simulate::<Original, _>(m, domain, Method::OneModule, false),
                criterion::BatchSize::SmallInput,
            )
        });
    }
    g.finish();
}

fn whole_evaluation(c: &mut Criterion) {
    let genome = sample_genome(Domain::DualTask, Method::Mt, 1, 3);
    c.bench_function("evaluate/dual_task/MT", |b| {
        b.iter(|| {
            evaluate(
                black_box(&genome),
                Domain::DualTask,
                Method::Mt,
                ProfileKind::Corrected,
                false,
            )
        })
    });
}

criterion_group!(benches, decode, episodes, whole_evaluation);
criterion_main!(benches);
