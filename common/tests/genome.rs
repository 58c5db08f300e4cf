//! Genome JSON and validation: every rule of docs/genome.md
//! gives a precise error naming the neuron or link, and no input
//! (truncated, garbage, hostile) panics.

use common::genome::{Genome, GenomeError, GenomeLimits};
use common::sample::{initial_genome, sample_genome};
use common::{Domain, Method};
use serde_json::{Value, json};

fn limits() -> GenomeLimits {
    GenomeLimits::default()
}

fn base() -> Value {
    serde_json::from_str(&initial_genome(Domain::DualTask, Method::OneModule, 1).to_json()).unwrap()
}

fn parse(v: &Value) -> Result<Genome, GenomeError> {
    Genome::from_json(&v.to_string(), &limits())
}

fn err(v: &Value) -> String {
    parse(v).unwrap_err().to_string()
}

#[test]
fn json_round_trips_exactly() {
    for &d in Domain::ALL {
        for &m in Method::ALL {
            let g = sample_genome(d, m, 3, 3);
            let back = Genome::from_json(&g.to_json_pretty(), &limits()).unwrap();
            assert_eq!(back, g);
            assert_eq!(back.to_json(), g.to_json());
        }
    }
}

#[test]
fn golden_json_parses_with_its_labels() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden");
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "json") {
            let g = Genome::from_json(&std::fs::read_to_string(&p).unwrap(), &limits()).unwrap();
            assert!(g.modules() >= 1, "{}", p.display());
        }
    }
}

#[test]
fn unknown_neuron_ids_are_named() {
    let mut v = base();
    v["links"][0]["target"] = json!(77);
    assert_eq!(
        err(&v),
        "genome link 7: target 77 is not a neuron of this genome"
    );
    let mut v = base();
    v["links"][1]["source"] = json!(99);
    assert_eq!(
        err(&v),
        "genome link 8: source 99 is not a neuron of this genome"
    );
}

#[test]
fn duplicate_ids_and_innovations_are_rejected() {
    let mut v = base();
    v["neurons"][2]["id"] = json!(1);
    assert_eq!(err(&v), "genome neuron 1: duplicate neuron id");
    let mut v = base();
    v["links"][1]["innovation"] = json!(7);
    assert_eq!(err(&v), "genome link 7: duplicate innovation id");
    let mut v = base();
    v["links"][1]["source"] = v["links"][0]["source"].clone();
    assert_eq!(
        err(&v),
        "genome link 8: duplicates link 7 (0 -> 5); a source and target may be linked once"
    );
    let mut v = base();
    let l = v["links"][0].clone();
    v["links"].as_array_mut().unwrap().push(l);
    assert!(
        err(&v).contains("ascending innovation order"),
        "{}",
        err(&v)
    );
}

#[test]
fn links_into_inputs_or_the_bias_are_rejected() {
    let mut v = base();
    v["links"][0]["target"] = json!(2);
    assert_eq!(
        err(&v),
        "genome link 7: target 2 is an input neuron (inputs and the bias cannot receive links)"
    );
    let mut v = base();
    v["links"][0]["target"] = json!(0);
    assert_eq!(
        err(&v),
        "genome link 7: target 0 is the bias neuron (inputs and the bias cannot receive links)"
    );
}

#[test]
fn non_finite_weights_are_rejected() {
    // JSON has no NaN literal and an overflowing literal is out of range for
    // the parser; built genomes (and the wire form) check the rule itself.
    let w = base()["links"][0]["weight"].to_string();
    let text = base()
        .to_string()
        .replacen(&format!("\"weight\":{w}"), "\"weight\":1e999", 1);
    let e = Genome::from_json(&text, &limits()).unwrap_err().to_string();
    assert!(e.starts_with("genome JSON: number out of range"), "{e}");
    let g = initial_genome(Domain::DualTask, Method::OneModule, 1);
    let mut links = g.links().to_vec();
    links[3].weight = f64::NAN;
    let e = Genome::new(g.neurons().to_vec(), links, false, &limits())
        .unwrap_err()
        .to_string();
    assert_eq!(e, "genome link 10: weight NaN is not finite");
}

#[test]
fn size_limits_are_configurable() {
    let g = base().to_string();
    let small = GenomeLimits {
        max_neurons: 5,
        max_links: 100,
    };
    assert_eq!(
        Genome::from_json(&g, &small).unwrap_err().to_string(),
        "genome has 7 neurons, more than the limit of 5"
    );
    let small = GenomeLimits {
        max_neurons: 100,
        max_links: 3,
    };
    assert_eq!(
        Genome::from_json(&g, &small).unwrap_err().to_string(),
        "genome has 10 links, more than the limit of 3"
    );
}

#[test]
fn labels_must_follow_the_position_rule() {
    let mut v = base();
    v["neurons"][5]["role"] = json!("bias");
    assert_eq!(
        err(&v),
        "genome neuron 5: labelled module 0 bias, but its position among the outputs makes it module 0 weight"
    );
    let mut v = base();
    v["neurons"][6]["module"] = json!(1);
    assert!(
        err(&v).starts_with("genome neuron 6: labelled module 1 bias"),
        "{}",
        err(&v)
    );
    let mut v = base();
    v["modules"] = json!(2);
    assert_eq!(
        err(&v),
        "genome declares 2 modules, but its 2 outputs in groups of 2 make 1"
    );
    let mut v = base();
    v["neurons"][1]["module"] = json!(0);
    assert_eq!(
        err(&v),
        "genome neuron 1: only output neurons have a module and role"
    );
}

#[test]
fn inputs_and_modules_must_fit_the_method() {
    let g = initial_genome(Domain::DualTask, Method::OneModule, 1);
    assert_eq!(
        g.validate_for(Domain::TeamPatrol, Method::OneModule)
            .unwrap_err()
            .to_string(),
        "genome inputs are [x1 y1 x2 y2], but team_patrol with 1M needs [x1 y1 x2 y2 z]"
    );
    assert_eq!(
        g.validate_for(Domain::DualTask, Method::Mt)
            .unwrap_err()
            .to_string(),
        "genome has 2 outputs, but MT in dual_task needs 4 (2 module(s) of W, B)"
    );
    assert!(
        g.validate_for(Domain::DualTask, Method::TwoModules)
            .is_err()
    );
    let mm = initial_genome(Domain::TwoRooms, Method::MmP, 1);
    mm.validate_for(Domain::TwoRooms, Method::MmD).unwrap();
    assert!(
        mm.validate_for(Domain::TwoRooms, Method::ThreeModules)
            .is_err()
    );
    let spg = initial_genome(Domain::LonePatrol, Method::Spg, 1);
    spg.validate_for(Domain::LonePatrol, Method::Spg).unwrap();
    assert!(
        spg.validate_for(Domain::LonePatrol, Method::OneModule)
            .is_err()
    );
}

#[test]
fn a_partial_group_is_allowed_for_mm_with_null_module() {
    // MM genome with 1 module plus one extra output (a partial group).
    let mut v: Value =
        serde_json::from_str(&initial_genome(Domain::DualTask, Method::MmR, 1).to_json()).unwrap();
    v["neurons"].as_array_mut().unwrap().push(json!({"id": 60, "kind": "output", "module": null, "role": "weight", "activation": "bipolar_sigmoid"}));
    let g = parse(&v).unwrap();
    assert_eq!((g.modules(), g.output_count()), (1, 4));
    g.validate_for(Domain::DualTask, Method::MmR).unwrap();
    assert!(g.to_json().contains("\"module\":null"));
    // Claiming a module for it is wrong.
    let n = v["neurons"].as_array().unwrap().len() - 1;
    v["neurons"][n]["module"] = json!(1);
    assert!(err(&v).contains("partial group"), "{}", err(&v));
}

#[test]
fn bad_neurons_are_named() {
    let mut v = base();
    v["neurons"][1].as_object_mut().unwrap().remove("name");
    assert_eq!(
        err(&v),
        "genome neuron 1: an input needs a name (x1, y1, x2, y2, z or s)"
    );
    let mut v = base();
    v["neurons"][5]
        .as_object_mut()
        .unwrap()
        .remove("activation");
    assert_eq!(
        err(&v),
        "genome neuron 5: output and hidden neurons need an activation function"
    );
    let mut v = base();
    v["neurons"][0]["kind"] = json!("hidden");
    v["neurons"][0]["activation"] = json!("abs");
    assert_eq!(
        err(&v),
        "genome has 0 bias neurons (exactly one is required)"
    );
    let mut v = base();
    v["neurons"][2]["name"] = json!("x1");
    assert_eq!(err(&v), "genome neuron 2: a second input named x1");
}

#[test]
fn garbage_never_panics() {
    let text = base().to_string();
    for cut in 0..text.len() {
        let _ = Genome::from_json(&text[..cut], &limits());
    }
    for s in [
        "",
        "null",
        "[]",
        "{}",
        "{\"modules\":-1,\"neurons\":[],\"links\":[]}",
        "\u{0}",
        "{\"modules\":1e400}",
    ] {
        assert!(Genome::from_json(s, &limits()).is_err(), "{s:?}");
    }
    let mut v = base();
    v["extra"] = json!(1);
    assert!(err(&v).contains("unknown field"), "{}", err(&v));
}

#[test]
fn a_repeated_link_is_found_at_the_same_link_as_a_hash_table_finds_it() {
    // Validation finds repeated (source, target) pairs pairwise in short
    // link lists and by sorting in long ones; either way the error must
    // name the link a scan with a hash table names (the first repeat in
    // list order, and the pair's first link), after the link's other checks.
    use common::genome::{Link, NeuronKind};
    use std::collections::HashMap;
    let g = sample_genome(Domain::TeamPatrol, Method::ThreeModules, 7, 30);
    let ids: Vec<u32> = g.neurons().iter().map(|n| n.id).collect();
    let targets: Vec<u32> = g
        .neurons()
        .iter()
        .filter(|n| matches!(n.kind, NeuronKind::Output | NeuronKind::Hidden))
        .map(|n| n.id)
        .collect();
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move |n: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n as u64) as usize
    };
    let (mut found, mut clean, mut weights) = (0, 0, 0);
    for case in 0..4000 {
        // Lengths on both sides of the pairwise limit; few distinct ends,
        // so that pairs repeat by chance as well as by design.
        let len = 1 + next(if case % 2 == 0 { 48 } else { 160 });
        let spread = 2 + next(targets.len() - 1);
        let mut links: Vec<Link> = (0..len)
            .map(|k| Link {
                innovation: 1000 + 3 * k as u64,
                source: ids[next(spread.min(ids.len()))],
                target: targets[next(spread)],
                weight: 0.5,
                enabled: true,
            })
            .collect();
        if next(4) == 0 {
            links[next(len)].weight = f64::NAN;
        }
        let mut seen = HashMap::new();
        let expected = links.iter().find_map(|l| {
            if !l.weight.is_finite() {
                return Some(format!("weight {}", l.innovation));
            }
            // The hash table returns the pair's first link's innovation.
            seen.insert((l.source, l.target), l.innovation)
                .map(|first| format!("pair {} first {first}", l.innovation))
        });
        let got = match Genome::new(g.neurons().to_vec(), links, false, &limits()) {
            Ok(_) => None,
            Err(GenomeError::DuplicateLink {
                innovation, first, ..
            }) => Some(format!("pair {innovation} first {first}")),
            Err(GenomeError::NonFiniteWeight { innovation, .. }) => {
                Some(format!("weight {innovation}"))
            }
            Err(e) => panic!("unexpected error {e}"),
        };
        assert_eq!(got, expected, "case {case}, {len} links");
        match got {
            Some(e) if e.starts_with("pair") => found += 1,
            Some(_) => weights += 1,
            None => clean += 1,
        }
    }
    assert!(
        found > 1000 && clean > 500 && weights > 200,
        "{found} repeats, {clean} clean, {weights} weights"
    );
}

#[test]
fn link_ends_are_found_among_many_neurons_whose_ids_share_low_bytes() {
    // The link check finds neurons through a table by the id's low byte,
    // falling back to a binary search: ids that share a low byte, neurons
    // past the table's 255 positions, and missing ids that land on another
    // neuron's slot must all be judged as the binary search judges them.
    use common::genome::{Activation, Link, Neuron, NeuronKind};
    let g = sample_genome(Domain::DualTask, Method::OneModule, 3, 0);
    let output = g
        .neurons()
        .iter()
        .find(|n| n.kind == NeuronKind::Output)
        .unwrap()
        .id;
    let mut neurons = g.neurons().to_vec();
    let hidden: Vec<u32> = (0..300).map(|k| 10_000 + 256 * k).collect();
    neurons.extend(hidden.iter().map(|&id| Neuron {
        id,
        kind: NeuronKind::Hidden,
        activation: Some(Activation::Gaussian),
        input: None,
    }));
    let link = |innovation: u64, source: u32, target: u32| Link {
        innovation,
        source,
        target,
        weight: 0.25,
        enabled: true,
    };
    let mut links: Vec<Link> = hidden
        .iter()
        .enumerate()
        .map(|(k, &id)| link(100_000 + k as u64, id, output))
        .collect();
    links.push(link(200_000, output, hidden[299]));
    let ok = Genome::new(neurons.clone(), links.clone(), false, &limits());
    assert!(ok.is_ok(), "{:?}", ok.err());
    // A missing id whose low byte is every hidden neuron's.
    for (end, l) in [
        ("source", link(300_000, 10_000 + 256 * 300, output)),
        ("target", link(300_000, output, 10_000 + 256 * 301)),
    ] {
        let mut bad = links.clone();
        bad.push(l);
        let e = Genome::new(neurons.clone(), bad, false, &limits()).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "genome link 300000: {end} {} is not a neuron of this genome",
                if end == "source" { l.source } else { l.target }
            )
        );
    }
}

/// `Genome::new_like` gives `Genome::new`'s answer, genome or error, for
/// parts that are the template's with only weights changed (its fast path)
/// and for parts changed in any other way (the full check): other ends, a
/// link into an input, an unknown neuron, a repeated pair, links out of
/// order, a changed or missing neuron, another module width, tight limits.
#[test]
fn new_like_answers_as_new_does() {
    use common::genome::{Link, Neuron};
    use common::rng::RunRng;
    let mut rng = RunRng::new(3);
    let (mut fast, mut refused) = (0, 0);
    for case in 0..3000u64 {
        let (d, m) = (
            Domain::ALL[case as usize % 4],
            Method::ALL[(case / 4) as usize % 8],
        );
        let t = sample_genome(d, m, case, (case % 6) as usize);
        let mut neurons: Vec<Neuron> = t.neurons().to_vec();
        let mut links: Vec<Link> = t.links().to_vec();
        let mut preference = t.module_width() == 3;
        let mut limits = GenomeLimits::default();
        for l in links.iter_mut() {
            if rng.uniform() < 0.5 {
                l.weight = rng.uniform() * 6.0 - 3.0;
            }
        }
        let pick = rng.below(links.len());
        let input = t.inputs().next().expect("an input").id;
        match case % 13 {
            0 => links[pick].weight = f64::NAN,
            1 => links[pick].weight = f64::NEG_INFINITY,
            2 => links[pick].target = input,
            3 => links[pick].source = u32::MAX,
            4 => {
                let other = links[(pick + 1) % links.len()];
                (links[pick].source, links[pick].target) = (other.source, other.target);
            }
            5 if links.len() > 1 => {
                let last = links.len() - 1;
                links.swap(0, last);
            }
            6 => {
                let target = links[pick].target;
                neurons.retain(|n| n.id != target);
            }
            7 => {
                let k = rng.below(neurons.len());
                neurons[k].activation = None;
            }
            8 => preference = !preference,
            9 => limits.max_links = t.links().len() - 1,
            10 => links[pick].enabled = !links[pick].enabled,
            11 => {
                let mut dup = links[pick];
                dup.innovation += 1;
                links.insert(pick + 1, dup);
            }
            _ => {}
        }
        let same = neurons == t.neurons()
            && links.len() == t.links().len()
            && links.iter().zip(t.links()).all(|(a, b)| {
                (a.innovation, a.source, a.target, a.enabled)
                    == (b.innovation, b.source, b.target, b.enabled)
            })
            && preference == (t.module_width() == 3);
        fast += usize::from(same);
        let expected = Genome::new(neurons.clone(), links.clone(), preference, &limits);
        refused += usize::from(expected.is_err());
        let got = Genome::new_like(&t, neurons, links, preference, &limits);
        if let Ok((_, weights_only)) = &got {
            assert_eq!(*weights_only, same, "case {case}: the fast path's flag");
        }
        let got = got.map(|(g, _)| g);
        // By their Debug text: a NaN weight in an error is not equal to itself.
        assert_eq!(format!("{got:?}"), format!("{expected:?}"), "case {case}");
    }
    assert!(
        fast > 1000 && refused > 1000,
        "{fast} same structure, {refused} refused"
    );
}

/// `same_structure` holds exactly when two genomes differ in link weights
/// only: weights changed (also to 0 and -0) keep it, in both directions, and
/// each structural change loses it (an innovation, an end, a flag, a link
/// fewer, a neuron's activation, the module width). The
/// expectation is the parts compared field by field, not the method.
#[test]
fn same_structure_is_everything_but_the_weights() {
    use common::genome::{Link, Neuron};
    use common::rng::RunRng;
    let mut rng = RunRng::new(5);
    let (mut same, mut differ) = (0, 0);
    for case in 0..2000u64 {
        let (d, m) = (
            Domain::ALL[case as usize % 4],
            Method::ALL[(case / 4) as usize % 8],
        );
        let t = sample_genome(d, m, case, 1 + (case % 6) as usize);
        let mut neurons: Vec<Neuron> = t.neurons().to_vec();
        let mut links: Vec<Link> = t.links().to_vec();
        let mut preference = t.module_width() == 3;
        for l in links.iter_mut() {
            l.weight = match rng.below(8) {
                0 => 0.0,
                1 => -0.0,
                2..=4 => l.weight,
                _ => rng.uniform() * 3.0 - 1.5,
            };
        }
        let pick = rng.below(links.len());
        match case % 8 {
            0 => links[pick].innovation += 1_000_000,
            1 => links[pick].enabled = !links[pick].enabled,
            2 => {
                links.remove(pick);
            }
            3 => {
                let k = neurons.len() - 1 - rng.below(neurons.len().min(3));
                neurons[k].activation = match neurons[k].activation {
                    Some(common::genome::Activation::Sine) => {
                        Some(common::genome::Activation::Gaussian)
                    }
                    _ => Some(common::genome::Activation::Sine),
                };
            }
            4 => preference = !preference,
            5 => {
                let other = links[(pick + 1) % links.len()];
                links[pick].source = other.source;
            }
            _ => {}
        }
        let Ok(g) = Genome::new(neurons, links, preference, &limits()) else {
            continue;
        };
        let expected = preference == (t.module_width() == 3)
            && g.neurons() == t.neurons()
            && g.links().len() == t.links().len()
            && g.links().iter().zip(t.links()).all(|(a, b)| {
                (a.innovation, a.source, a.target, a.enabled)
                    == (b.innovation, b.source, b.target, b.enabled)
            });
        assert_eq!(t.same_structure(&g), expected, "case {case}");
        assert_eq!(g.same_structure(&t), expected, "case {case}, reversed");
        if expected {
            same += 1;
        } else {
            differ += 1;
        }
    }
    assert!(
        same > 500 && differ > 500,
        "{same} same, {differ} different"
    );
}

/// `reweighted_child` gives `child_of`'s child whenever it answers, and it
/// answers exactly for parent 1's links with other finite weights (taken
/// from parent 2's matching genes or drawn): not for a link fewer or more,
/// a flag changed, limits parent 1 does not meet, a NaN or infinite weight,
/// or a parent 1 with a hidden neuron that is no link's end (which
/// `child_of` leaves out).
#[test]
fn reweighted_child_answers_as_child_of_does() {
    use common::genome::{Activation, ChildLinks, Link, Neuron, NeuronKind};
    use common::rng::RunRng;
    let mut rng = RunRng::new(41);
    let mut answered = 0;
    for case in 0..2000u64 {
        let (d, m) = (
            Domain::ALL[case as usize % 4],
            Method::ALL[(case / 4) as usize % 8],
        );
        let mut g1 = sample_genome(d, m, case, (case % 9) as usize);
        let g2 = sample_genome(d, m, case + 9000, (case % 5) as usize);
        let kind = case % 8;
        if kind == 4 {
            // A hidden neuron no link reaches.
            let mut neurons = g1.neurons().to_vec();
            let id = neurons.iter().map(|n| n.id).max().unwrap() + 1;
            neurons.push(Neuron {
                id,
                kind: NeuronKind::Hidden,
                activation: Some(Activation::Sine),
                input: None,
            });
            let links = g1.links().to_vec();
            g1 = Genome::new(neurons, links, g1.module_width() == 3, &limits()).unwrap();
        }
        if kind == 4 || kind == 6 {
            // Parent 1 a weight mutant (new_like's fast path keeps the fact).
            let mut links = g1.links().to_vec();
            links[0].weight = -links[0].weight;
            let neurons = g1.neurons().to_vec();
            let (mutant, fast) =
                Genome::new_like(&g1, neurons, links, g1.module_width() == 3, &limits()).unwrap();
            assert!(fast, "case {case}");
            g1 = mutant;
        }
        let mut links: Vec<Link> = g1
            .links()
            .iter()
            .map(|l| {
                let matched = g2.links().iter().find(|x| x.innovation == l.innovation);
                let weight = match (matched, rng.below(3)) {
                    (Some(x), 0) => x.weight,
                    (_, 1) => rng.uniform() * 3.0 - 1.5,
                    _ => l.weight,
                };
                Link { weight, ..*l }
            })
            .collect();
        let mut limits = limits();
        let k = rng.below(links.len());
        match kind {
            1 => {
                links.remove(k);
            }
            2 => {
                let top = links.last().unwrap().innovation;
                let extra = g2.links().iter().find(|x| {
                    x.innovation > top
                        && !links
                            .iter()
                            .any(|l| (l.source, l.target) == (x.source, x.target))
                });
                let Some(extra) = extra else { continue };
                links.push(*extra);
            }
            3 => links[k].enabled = !links[k].enabled,
            5 => limits.max_neurons = g1.neurons().len() - 1,
            7 => links[k].weight = [f64::NAN, f64::INFINITY][rng.below(2)],
            _ => {}
        }
        let gathered = |table: bool| {
            let mut child = ChildLinks::new(links.len(), table);
            for l in &links {
                child.add(l, true);
            }
            child
        };
        let preference = g1.module_width() == 3;
        let want = Genome::child_of(&g1, &g2, gathered(case % 2 == 0), preference, &limits);
        match Genome::reweighted_child(&g1, gathered(case % 3 == 0), &limits) {
            Ok(child) => {
                assert!(
                    matches!(kind, 0 | 6),
                    "case {case}: answered for kind {kind}"
                );
                assert_eq!(Ok(child), want, "case {case}");
                answered += 1;
            }
            Err(back) => {
                assert!(
                    !matches!(kind, 0 | 6),
                    "case {case}: declined parent 1's structure"
                );
                // By their Debug text: a NaN weight is not equal to itself.
                assert_eq!(
                    format!("{:?}", back.links()),
                    format!("{links:?}"),
                    "case {case}: the links come back"
                );
            }
        }
    }
    assert!(answered > 400, "{answered} answered");
}

/// A crossover child's neurons as crossover once gathered them: parent 1's
/// non-hidden neurons, then each link end once, found in parent 1, else
/// parent 2, all sorted by id.
fn collected_ends(
    g1: &Genome,
    g2: &Genome,
    links: &[common::genome::Link],
) -> Vec<common::genome::Neuron> {
    use common::genome::NeuronKind;
    let mut neurons: Vec<_> = g1
        .neurons()
        .iter()
        .filter(|n| n.kind != NeuronKind::Hidden)
        .copied()
        .collect();
    let mut ends: Vec<u32> = links.iter().flat_map(|l| [l.source, l.target]).collect();
    ends.sort_unstable();
    ends.dedup();
    for id in ends {
        if !neurons.iter().any(|n| n.id == id)
            && let Some(&n) = g1.neuron(id).or_else(|| g2.neuron(id))
        {
            neurons.push(n);
        }
    }
    neurons.sort_by_key(|n| n.id);
    neurons
}

/// `g` with the neuron `id` renumbered to `to` (its links too): a parent
/// whose bias or input has an id the other parent lacks.
fn renumbered(g: &Genome, id: u32, to: u32) -> Genome {
    let neurons = g
        .neurons()
        .iter()
        .map(|n| common::genome::Neuron {
            id: if n.id == id { to } else { n.id },
            ..*n
        })
        .collect();
    let swap = |x: u32| if x == id { to } else { x };
    let links = g
        .links()
        .iter()
        .map(|l| common::genome::Link {
            source: swap(l.source),
            target: swap(l.target),
            ..*l
        })
        .collect();
    Genome::new(neurons, links, g.module_width() == 3, &limits()).expect("renumbered")
}

/// `Genome::child_of` gives `Genome::new`'s answer for the neurons crossover
/// gathers (genome or error): for children of two parents of one domain and
/// method (hidden neurons of the same id with other activations, outputs
/// one parent lacks, 140 hidden neurons so that the marks go on the heap)
/// and for children broken in each way its shortcut must notice: an
/// unknown end, a link into an input or the bias, a non-finite weight,
/// links out of order, a repeated innovation, tight limits, and a parent 2
/// whose bias or input has an id parent 1 lacks. A repeated pair cannot
/// reach it: `ChildLinks::add` turns a gene whose pair the child has into
/// a weight on that link, which is checked here too.
#[test]
fn child_of_answers_as_new_does() {
    use common::genome::{ChildLinks, Link, NeuronKind};
    use common::rng::RunRng;
    let mut rng = RunRng::new(29);
    let (mut accepted, mut refused, mut from_second) = (0, 0, 0);
    for case in 0..3000u64 {
        let (d, m) = (
            Domain::ALL[case as usize % 4],
            Method::ALL[(case / 4) as usize % 8],
        );
        let hidden = |k: u64| {
            if case % 50 == 0 {
                140
            } else {
                (k % 9) as usize
            }
        };
        let g1 = sample_genome(d, m, case, hidden(case));
        let mut g2 = sample_genome(d, m, case + 7000, hidden(case / 3));
        // Every other case unbroken; the others broken in one of 13 ways.
        let kind = if case % 2 == 0 { 0 } else { (case / 2) % 16 };
        let fixed = |k: NeuronKind| g2.neurons().iter().find(|n| n.kind == k).map(|n| n.id);
        match kind {
            10 => g2 = renumbered(&g2, fixed(NeuronKind::Bias).unwrap(), 0x7fff_0000),
            11 => g2 = renumbered(&g2, fixed(NeuronKind::Input).unwrap(), 0x7fff_0001),
            _ => {}
        }
        // A pick of both parents' links, in innovation order, one per
        // innovation and per pair, as crossover takes them.
        let mut union: Vec<Link> = g1.links().iter().chain(g2.links()).copied().collect();
        union.sort_by_key(|l| l.innovation);
        let mut links: Vec<Link> = Vec::new();
        for l in union {
            let repeat = links.iter().any(|x| {
                x.innovation == l.innovation || (x.source, x.target) == (l.source, l.target)
            });
            if !repeat && (rng.uniform() < 0.7 || kind >= 10) {
                links.push(l);
            }
        }
        if links.len() < 2 {
            continue;
        }
        let mut limits = limits();
        let k = rng.below(links.len() - 1);
        let input = g1.inputs().next().expect("an input").id;
        let bias = g1
            .neurons()
            .iter()
            .find(|n| n.kind == NeuronKind::Bias)
            .unwrap()
            .id;
        match kind {
            1 => links[k].target = u32::MAX - 1,
            2 => links[k].source = u32::MAX,
            3 => links[k].target = input,
            4 => links[k].target = bias,
            5 => links[k].weight = f64::NAN,
            6 => links[k].weight = f64::INFINITY,
            7 => links.swap(k, k + 1),
            8 => links[k + 1].innovation = links[k].innovation,
            9 => (links[k + 1].source, links[k + 1].target) = (links[k].source, links[k].target),
            12 => limits.max_links = links.len() - 1,
            13 => limits.max_neurons = g1.neurons().len(),
            _ => {}
        }
        let preference = g1.module_width() == 3;
        let mut child = ChildLinks::new(links.len(), case % 3 == 0);
        for l in &links {
            child.add(l, true);
        }
        if kind == 9 {
            // The repeat became the weight of the link it repeats.
            assert_eq!(child.links().len(), links.len() - 1, "case {case}");
            assert_eq!(
                child.links()[k].weight.to_bits(),
                links[k + 1].weight.to_bits()
            );
            links = child.links().to_vec();
        }
        // By their Debug text: a NaN weight is not equal to itself.
        assert_eq!(
            format!("{:?}", child.links()),
            format!("{links:?}"),
            "case {case}"
        );
        let neurons = collected_ends(&g1, &g2, &links);
        from_second += neurons
            .iter()
            .filter(|n| g1.neuron(n.id) != Some(*n))
            .count();
        let expected = Genome::new(neurons, links.clone(), preference, &limits);
        let got = Genome::child_of(&g1, &g2, child, preference, &limits);
        match &expected {
            Ok(_) => accepted += 1,
            Err(_) => refused += 1,
        }
        // By their Debug text: a NaN weight in an error is not equal to itself.
        assert_eq!(format!("{got:?}"), format!("{expected:?}"), "case {case}");
    }
    assert!(
        accepted > 1000 && refused > 1000 && from_second > 500,
        "{accepted} accepted, {refused} refused, {from_second} neurons from parent 2"
    );
}

/// `Genome::reweighted` gives `Genome::new`'s answer (and `new_like`'s, with
/// the flag) for the template's parts with the weights the change wrote,
/// error included: a weight that is not finite (the first one named), or
/// limits the template's counts do not meet.
#[test]
fn reweighted_answers_as_new_like_does() {
    use common::genome::Weights;
    use common::rng::RunRng;
    let mut rng = RunRng::new(8);
    let (mut made, mut refused) = (0, 0);
    for case in 0..2000u64 {
        let (d, m) = (
            Domain::ALL[case as usize % 4],
            Method::ALL[(case / 4) as usize % 8],
        );
        let t = sample_genome(d, m, case, (case % 6) as usize);
        let mut limits = GenomeLimits::default();
        match case % 7 {
            0 => limits.max_links = t.links().len() - 1,
            1 => limits.max_neurons = t.neurons().len() - 1,
            2 => limits.max_links = t.links().len(),
            _ => {}
        }
        let n = t.links().len();
        let mut weights: Vec<f64> = t.links().iter().map(|l| l.weight).collect();
        for w in weights.iter_mut() {
            if rng.uniform() < 0.5 {
                *w = rng.uniform() * 6.0 - 3.0;
            }
        }
        match case % 5 {
            0 => weights[rng.below(n)] = f64::NAN,
            1 => {
                weights[rng.below(n)] = f64::INFINITY;
                weights[rng.below(n)] = f64::NEG_INFINITY;
            }
            _ => {}
        }
        let mut links = t.links().to_vec();
        for (l, &w) in links.iter_mut().zip(&weights) {
            l.weight = w;
        }
        let preference = t.module_width() == 3;
        let expected = Genome::new(t.neurons().to_vec(), links.clone(), preference, &limits);
        let like = Genome::new_like(&t, t.neurons().to_vec(), links, preference, &limits);
        let got = t.reweighted(&limits, |x: &mut Weights<'_>| {
            assert_eq!(x.len(), n);
            for (i, w) in x.iter_mut().enumerate() {
                *w = weights[i];
            }
            if n > 1 {
                *x.get_mut(n - 1) = weights[n - 1];
            }
        });
        if let Ok((_, weights_only)) = &like {
            assert!(weights_only, "case {case}: the template's structure");
        }
        let like = like.map(|(g, _)| g);
        // By their Debug text: a NaN weight in an error is not equal to itself.
        assert_eq!(format!("{got:?}"), format!("{expected:?}"), "case {case}");
        assert_eq!(format!("{got:?}"), format!("{like:?}"), "case {case}");
        if got.is_ok() {
            made += 1;
        } else {
            refused += 1;
        }
    }
    assert!(
        made > 500 && refused > 500,
        "{made} made, {refused} refused"
    );
}
