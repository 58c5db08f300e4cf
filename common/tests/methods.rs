//! Per method: how many brains are built, which one acts when, SPG's S
//! value, preference arbitration and its ties; and an independent
//! recomputation of one genome's first step (sensors, CPPN, substrate,
//! two passes) with nalgebra and parry2d-f64.

use common::domain::Agent;
use common::domain::geometry::wrap;
use common::domain::maze_robot::{self, MazeRobot};
use common::domain::{Body, dual_task};
use common::evaluate::{build_minds, evaluate};
use common::genome::{Genome, GenomeLimits, Link};
use common::profile::Corrected;
use common::sample::{initial_genome, sample_genome};
use common::{Domain, Method, ProfileKind};
use nalgebra::{DMatrix, DVector, Point2, Vector2};
use parry2d_f64::query::{Ray, RayCast};
use parry2d_f64::shape::Segment;

fn with_links(g: &Genome, links: Vec<Link>, preference: bool) -> Genome {
    Genome::new(
        g.neurons().to_vec(),
        links,
        preference,
        &GenomeLimits::default(),
    )
    .unwrap()
}

fn link(innovation: u64, source: u32, target: u32, weight: f64) -> Link {
    Link {
        innovation,
        source,
        target,
        weight,
        enabled: true,
    }
}

#[test]
fn every_method_builds_its_number_of_brains() {
    for &d in Domain::ALL {
        for &m in Method::ALL {
            for hidden in [0, 2] {
                let g = sample_genome(d, m, 5, hidden);
                let minds = build_minds::<Corrected>(&g, d, m);
                assert_eq!(minds.len(), d.robots());
                let want = match m {
                    Method::OneModule => 1,
                    Method::Spg => d.spg_s_values().len(),
                    Method::Mt => d.mt_modules(),
                    Method::TwoModules => 2,
                    Method::ThreeModules => 3,
                    _ => g.modules(),
                };
                for mind in &minds {
                    assert_eq!(mind.brains.len(), want, "{d} {m}");
                }
            }
        }
    }
    assert_eq!(Domain::LonePatrol.spg_s_values(), &[-1.0, 0.0, 1.0]);
    assert_eq!(Domain::TeamPatrol.spg_s_values(), &[-1.0, 1.0]);
}

#[test]
fn spg_decodes_one_brain_per_s_value() {
    // Dual task SPG: inputs x1 y1 x2 y2 s = 1..5, outputs W 6, B 7. Only s
    // feeds W: brain 0 (S = 0) has W = 0 everywhere (no links); brain 1
    // (S = 1) has W = bipolar(1) on every substrate link.
    let g0 = initial_genome(Domain::DualTask, Method::Spg, 1);
    let g = with_links(&g0, vec![link(100, 5, 6, 1.0)], false);
    let minds = build_minds::<Corrected>(&g, Domain::DualTask, Method::Spg);
    let brains = &minds[0].brains;
    assert_eq!(brains.len(), 2);
    assert_eq!(brains[0].links(), 0);
    // 10 hidden targets x (9 inputs + 10 hidden) + 3 outputs x 10 hidden.
    assert_eq!(brains[1].links(), 10 * 19 + 3 * 10);
    let w = 2.0 / (1.0 + (-4.9f64).exp()) - 1.0;
    let want = ((w - 0.2) / 0.8) * 3.0;
    let (links, bias) = brains[1].target_links(0);
    assert!(links.iter().all(|&(_, x)| x == want));
    assert_eq!(bias, 0.0);
}

/// A preference genome whose module `winner` has bias B = bipolar(1.5) and
/// the others B = bipolar(-1.5), with no W or P links: each brain's
/// preference is the constant sigmoid(3B), highest for `winner`.
fn preference_genome(domain: Domain, method: Method, winner: usize) -> Genome {
    let g0 = initial_genome(domain, method, 3);
    let outputs = g0.output_ids();
    let links = (0..outputs.len() / 3)
        .map(|m| {
            link(
                1000 + m as u64,
                0,
                outputs[3 * m + 1],
                if m == winner { 1.5 } else { -1.5 },
            )
        })
        .collect();
    with_links(&g0, links, true)
}

#[test]
fn preference_picks_the_highest_brain_in_every_domain() {
    for &d in Domain::ALL {
        for (m, winner) in [
            (Method::TwoModules, 1),
            (Method::ThreeModules, 2),
            (Method::ThreeModules, 0),
        ] {
            let g = preference_genome(d, m, winner);
            let e = evaluate(&g, d, m, ProfileKind::Corrected, false).unwrap();
            let steps: u64 = e.envs.iter().map(|x| x.steps as u64).sum();
            for robot in &e.brain_steps {
                for (b, &s) in robot.iter().enumerate() {
                    assert_eq!(s, if b == winner { steps } else { 0 }, "{d} {m} brain {b}");
                }
            }
        }
    }
}

#[test]
fn preference_ties_go_to_the_lowest_index() {
    // 2M with module 1 an exact copy of module 0: equal preferences every step.
    let g0 = initial_genome(Domain::DualTask, Method::TwoModules, 9);
    let outputs = g0.output_ids();
    let mut links: Vec<Link> = g0
        .links()
        .iter()
        .filter(|l| l.target < outputs[3])
        .copied()
        .collect();
    let copies: Vec<Link> = links
        .iter()
        .map(|l| {
            let t = outputs.iter().position(|&o| o == l.target).unwrap();
            link(l.innovation + 500, l.source, outputs[t + 3], l.weight)
        })
        .collect();
    links.extend(copies);
    let g = with_links(&g0, links, true);
    for p in [ProfileKind::Corrected, ProfileKind::Original] {
        let e = evaluate(&g, Domain::DualTask, Method::TwoModules, p, false).unwrap();
        assert_eq!(e.brain_steps, vec![vec![450, 0]]);
    }
}

#[test]
fn mt_switches_brains_at_the_team_patrol_signal() {
    for p in [ProfileKind::Corrected, ProfileKind::Original] {
        for seed in [1, 2] {
            let g = sample_genome(Domain::TeamPatrol, Method::Mt, seed, 1);
            let e = evaluate(&g, Domain::TeamPatrol, Method::Mt, p, true).unwrap();
            for r in 0..3 {
                assert_eq!(e.brain_steps[r], vec![690, 674]);
            }
            let traj = e.envs[0].trajectory.as_ref().unwrap();
            assert_eq!(traj[689].brains, vec![0, 0, 0]);
            assert_eq!(traj[690].brains, vec![1, 1, 1]);
        }
    }
}

#[test]
fn mt_and_spg_switch_brains_between_the_dual_task_environments() {
    for m in [Method::Mt, Method::Spg] {
        let g = sample_genome(Domain::DualTask, m, 4, 2);
        let c = evaluate(&g, Domain::DualTask, m, ProfileKind::Corrected, false).unwrap();
        assert_eq!(c.envs[0].robots[0].brain_steps, vec![225, 0]);
        assert_eq!(c.envs[1].robots[0].brain_steps, vec![0, 225]);
        let o = evaluate(&g, Domain::DualTask, m, ProfileKind::Original, false).unwrap();
        assert_eq!(o.envs[1].robots[0].brain_steps, vec![1, 224]);
    }
}

#[test]
fn the_signal_input_exists_only_for_non_switching_methods() {
    use common::substrate::has_signal_input;
    for m in [
        Method::OneModule,
        Method::TwoModules,
        Method::ThreeModules,
        Method::MmP,
        Method::MmR,
        Method::MmD,
    ] {
        assert!(has_signal_input(Domain::TeamPatrol, m));
        assert!(!has_signal_input(Domain::LonePatrol, m));
    }
    assert!(!has_signal_input(Domain::TeamPatrol, Method::Mt));
    assert!(!has_signal_input(Domain::TeamPatrol, Method::Spg));
}

#[test]
fn first_step_recomputed_independently() {
    // Dual task 1M, corrected. Initial genome: W and B are bipolar sigmoids
    // of bias + w . (x1, y1, x2, y2); no hidden CPPN neurons.
    let g = initial_genome(Domain::DualTask, Method::OneModule, 21);
    let bipolar = |x: f64| 2.0 / (1.0 + (-4.9 * x).exp()) - 1.0;
    let sig = |x: f64| 1.0 / (1.0 + (-4.9 * x).exp());
    let w_of = |out: u32, p: [f64; 4]| {
        let mut acc = 0.0;
        for l in g.links().iter().filter(|l| l.target == out) {
            let v = if l.source == 0 {
                1.0
            } else {
                p[l.source as usize - 1]
            };
            acc += l.weight * v;
        }
        bipolar(acc)
    };
    let (w_out, b_out) = (5, 6);
    let spread = |n: usize| {
        (0..n)
            .map(|k| -1.0 + k as f64 * (2.0 / (n - 1) as f64))
            .collect::<Vec<f64>>()
    };
    let mut inputs_xy: Vec<(f64, f64)> = spread(5).into_iter().map(|x| (x, -1.0)).collect();
    inputs_xy.extend(spread(4).into_iter().map(|x| (x, -1.2)));
    let hidden_xy: Vec<(f64, f64)> = spread(10).into_iter().map(|x| (x, 0.0)).collect();
    let out_xy: Vec<(f64, f64)> = spread(3).into_iter().map(|x| (x, 1.0)).collect();
    let weight = |s: (f64, f64), t: (f64, f64)| {
        let w = w_of(w_out, [s.0, s.1, t.0, t.1]);
        if w.abs() > 0.2 {
            (w.abs() - 0.2) / 0.8 * 3.0 * w.signum()
        } else {
            0.0
        }
    };
    let bias = |t: (f64, f64)| w_of(b_out, [0.0, 0.0, t.0, t.1]) * 3.0;
    let w_ih = DMatrix::from_fn(10, 9, |t, s| weight(inputs_xy[s], hidden_xy[t]));
    let w_hh = DMatrix::from_fn(10, 10, |t, s| weight(hidden_xy[s], hidden_xy[t]));
    let w_ho = DMatrix::from_fn(3, 10, |t, s| weight(hidden_xy[s], out_xy[t]));
    let b_h = DVector::from_fn(10, |t, _| bias(hidden_xy[t]));
    let b_o = DVector::from_fn(3, |t, _| bias(out_xy[t]));

    // Step 1's sensors at the hallway start, heading 0, by parry ray casts.
    let p = dual_task::HALLWAY_START;
    let mut expected_in = vec![0.0; 9];
    for (k, a) in spread(5).into_iter().map(|x| x * 1.3398).enumerate() {
        let ray = Ray::new(Point2::new(p.0, p.1), Vector2::new(a.cos(), a.sin()));
        let d = dual_task::HALLWAY
            .iter()
            .filter_map(|w| {
                Segment::new(Point2::new(w.a.0, w.a.1), Point2::new(w.b.0, w.b.1))
                    .cast_local_ray(&ray, 50.5, true)
            })
            .fold(50.5, f64::min);
        let s = ((d - 10.5) / 40.0).min(1.0);
        expected_in[k] = if s <= 0.25 { 0.0 } else { s };
    }
    // The goal (394, 184) is at bearing atan2(-209, 139) = -56 degrees = 304: the left slice.
    let bearing = wrap((184.0f64 - 393.0).atan2(394.0 - 255.0))
        .to_degrees()
        .rem_euclid(360.0);
    assert!((225.0..315.0).contains(&bearing));
    expected_in[8] = 1.0;

    let i = DVector::from_vec(expected_in.clone());
    let h1 = (&w_ih * &i + &b_h).map(sig);
    let o2 = (&w_ho * &h1 + &b_o).map(sig);

    let mut minds = build_minds::<Corrected>(&g, Domain::DualTask, Method::OneModule);
    let robot = MazeRobot::new::<Corrected>(dual_task::DT);
    let mut body = Body::at(p, 0.0);
    robot.sense::<Corrected>(
        &mut body,
        &maze_robot::grid(&dual_task::HALLWAY),
        dual_task::HALLWAY_GOAL,
        minds[0].inputs_mut(),
    );
    for (a, b) in minds[0].inputs().iter().zip(&expected_in) {
        assert!(
            (a - b).abs() < 1e-12,
            "inputs {:?} vs {:?}",
            minds[0].inputs(),
            expected_in
        );
    }
    assert_eq!(minds[0].think(0, &body), 0);
    let got = minds[0].actions(0);
    for k in 0..3 {
        assert!(
            (got[k] - o2[k]).abs() < 1e-12,
            "output {k}: {} vs {}",
            got[k],
            o2[k]
        );
    }
    // The hidden-to-hidden links matter only from the second pass on.
    assert!(w_hh.iter().any(|&w| w != 0.0));
}
