//! The wire contract: the embedded descriptor set holds every service,
//! method and message of proto/mbhyperneat/v1, and genomes survive the
//! wire form, and the master's own readings and writings of Work messages
//! are the generated code's.

use std::collections::BTreeSet;

use common::genome::GenomeLimits;
use common::sample::sample_genome;
use common::{Domain, Method};
use prost::Message;
use prost_types::FileDescriptorSet;
use proto::{FILE_DESCRIPTOR_SET, genome_from_wire, genome_to_wire};

/// Every `service`, `rpc` and `message` declared in the .proto sources, read as text.
fn declared() -> (BTreeSet<String>, BTreeSet<String>, BTreeSet<String>) {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/mbhyperneat/v1");
    let (mut services, mut methods, mut messages) =
        (BTreeSet::new(), BTreeSet::new(), BTreeSet::new());
    let mut service = String::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let text = std::fs::read_to_string(entry.unwrap().path()).unwrap();
        for line in text.lines().map(str::trim) {
            let word = |i: usize| {
                line.split_whitespace()
                    .nth(i)
                    .unwrap()
                    .trim_end_matches(['{', '('])
                    .to_string()
            };
            if line.starts_with("service ") {
                service = word(1);
                services.insert(service.clone());
            } else if let Some(rpc) = line.strip_prefix("rpc ") {
                methods.insert(format!(
                    "{service}/{}",
                    rpc.split('(').next().unwrap().trim()
                ));
            } else if line.starts_with("message ") {
                messages.insert(word(1));
            }
        }
    }
    (services, methods, messages)
}

#[test]
fn descriptor_set_holds_every_declared_service_method_and_message() {
    let fds = FileDescriptorSet::decode(FILE_DESCRIPTOR_SET).unwrap();
    let (services, methods, messages) = declared();
    assert!(services.contains("Control") && services.contains("Work"));
    assert!(methods.contains("Work/Session") && methods.contains("Control/GetRun"));
    let mut got_services = BTreeSet::new();
    let mut got_methods = BTreeSet::new();
    let mut got_messages = BTreeSet::new();
    for f in &fds.file {
        assert_eq!(f.package(), "mbhyperneat.v1");
        for s in &f.service {
            got_services.insert(s.name().to_string());
            for m in &s.method {
                got_methods.insert(format!("{}/{}", s.name(), m.name()));
            }
        }
        for m in &f.message_type {
            got_messages.insert(m.name().to_string());
        }
    }
    assert_eq!(got_services, services);
    assert_eq!(got_methods, methods);
    assert_eq!(got_messages, messages);
    // The architecture's RPCs.
    for rpc in [
        "CreateExperiment",
        "ListExperiments",
        "ListRuns",
        "GetRun",
        "WatchRun",
        "GetChampion",
        "CancelRun",
        "ResumeRun",
        "CancelExperiment",
        "ListWorkers",
    ] {
        assert!(got_methods.contains(&format!("Control/{rpc}")), "{rpc}");
    }
}

#[test]
fn genomes_survive_the_wire_form() {
    for &d in Domain::ALL {
        for &m in Method::ALL {
            let g = sample_genome(d, m, 8, 2);
            let w = genome_to_wire(&g);
            let bytes = w.encode_to_vec();
            let back = proto::v1::Genome::decode(bytes.as_slice()).unwrap();
            assert_eq!(
                genome_from_wire(&back, m, &GenomeLimits::default()).unwrap(),
                g
            );
        }
    }
}

#[test]
fn bad_wire_genomes_and_enums_are_errors() {
    let g = sample_genome(Domain::DualTask, Method::OneModule, 8, 1);
    let mut w = genome_to_wire(&g);
    w.neurons[0].kind = 42;
    assert!(genome_from_wire(&w, Method::OneModule, &GenomeLimits::default()).is_err());
    let mut w = genome_to_wire(&g);
    w.links[0].weight = f64::NAN;
    let e = genome_from_wire(&w, Method::OneModule, &GenomeLimits::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("not finite"), "{e}");
    // The size limits hold on the wire as in JSON, before anything is built.
    let w = genome_to_wire(&g);
    let (neurons, links) = (w.neurons.len(), w.links.len());
    let tight = GenomeLimits {
        max_neurons: neurons - 1,
        max_links: links,
    };
    assert_eq!(
        genome_from_wire(&w, Method::OneModule, &tight)
            .unwrap_err()
            .to_string(),
        format!(
            "genome has {neurons} neurons, more than the limit of {}",
            neurons - 1
        )
    );
    let tight = GenomeLimits {
        max_neurons: neurons,
        max_links: links - 1,
    };
    assert_eq!(
        genome_from_wire(&w, Method::OneModule, &tight)
            .unwrap_err()
            .to_string(),
        format!(
            "genome has {links} links, more than the limit of {}",
            links - 1
        )
    );
    let exact = GenomeLimits {
        max_neurons: neurons,
        max_links: links,
    };
    assert!(genome_from_wire(&w, Method::OneModule, &exact).is_ok());
    assert!(proto::domain_from_wire(0, "domain").is_err());
    assert_eq!(
        proto::method_from_wire(9, "method")
            .unwrap_err()
            .to_string(),
        "method: 9 is not a valid method"
    );
    assert_eq!(
        proto::profile_from_wire(2, "profile").unwrap(),
        common::ProfileKind::Original
    );
    // Garbage bytes never panic the decoder.
    for n in 0..64u8 {
        let bytes: Vec<u8> = (0..n).map(|i| i.wrapping_mul(37).wrapping_add(n)).collect();
        let _ = proto::v1::WorkerMessage::decode(bytes.as_slice());
    }
}

#[test]
fn the_masters_pre_encoded_messages_are_the_contracts_bytes() {
    // proto::encoded must be v1::MasterMessage on the wire, field by field,
    // or workers would misread leases: encode both ways and compare, then
    // decode the master's bytes as the worker does.
    use proto::encoded;
    use proto::v1::master_message::Body;
    let genomes: Vec<_> = Method::ALL
        .iter()
        .enumerate()
        .map(|(k, &m)| genome_to_wire(&sample_genome(Domain::TeamPatrol, m, k as u64 + 3, 3)))
        .collect();
    let messages = [
        Body::Assign(proto::v1::Assign {
            lease_id: u64::MAX - 3,
            attempt: 7,
            deadline_unix_ms: -5,
            run_id: 960,
            generation: 123_456,
            domain: proto::v1::Domain::TwoRooms as i32,
            method: proto::v1::Method::Mmr as i32,
            profile: proto::v1::Profile::Original as i32,
            genomes,
        }),
        Body::Assign(proto::v1::Assign::default()),
        Body::Welcome(proto::v1::Welcome {
            worker_id: "17".into(),
            heartbeat_ms: 2000,
        }),
        Body::Revoke(proto::v1::Revoke { lease_id: 9 }),
        Body::Drain(proto::v1::Drain {
            reason: "shutting down".into(),
        }),
    ];
    for body in messages {
        let theirs = proto::v1::MasterMessage { body: Some(body) };
        let ours = encoded::MasterMessage::from(theirs.clone());
        let bytes = ours.encode_to_vec();
        assert_eq!(bytes, theirs.encode_to_vec(), "{theirs:?}");
        assert_eq!(
            proto::v1::MasterMessage::decode(bytes.as_slice()).unwrap(),
            theirs
        );
    }
}

#[test]
fn genomes_encoded_straight_from_the_core_are_the_wire_messages_bytes() {
    for &d in Domain::ALL {
        for &m in Method::ALL {
            for (seed, hidden) in [(1, 0), (2, 3), (3, 9)] {
                let g = sample_genome(d, m, seed, hidden);
                assert_eq!(
                    proto::encoded::encode_core_genome(&g).as_ref(),
                    genome_to_wire(&g).encode_to_vec().as_slice(),
                    "{d:?} {m:?} seed {seed}"
                );
            }
        }
    }
}

#[test]
fn the_hand_written_genome_encoder_agrees_with_prost_on_edge_values() {
    use common::genome::{Activation, Genome, InputName, Link, Neuron, NeuronKind};
    // Ids and innovations at 0, at each varint length boundary and at the
    // type's maximum; weights that proto3 skips (0.0, -0.0) and that need all
    // 8 bytes; enabled and disabled links; every activation.
    let ids = [
        0u32,
        1,
        127,
        128,
        16_383,
        16_384,
        2_097_152,
        u32::MAX - 1,
        u32::MAX,
    ];
    let acts = [
        Activation::BipolarSigmoid,
        Activation::Gaussian,
        Activation::Abs,
        Activation::Sine,
    ];
    let mut neurons = vec![
        Neuron {
            id: ids[0],
            kind: NeuronKind::Bias,
            activation: None,
            input: None,
        },
        Neuron {
            id: ids[1],
            kind: NeuronKind::Input,
            activation: None,
            input: Some(InputName::X1),
        },
        Neuron {
            id: ids[2],
            kind: NeuronKind::Input,
            activation: None,
            input: Some(InputName::S),
        },
    ];
    for (k, &id) in ids[3..].iter().enumerate() {
        neurons.push(Neuron {
            id,
            kind: if k % 2 == 0 {
                NeuronKind::Output
            } else {
                NeuronKind::Hidden
            },
            activation: Some(acts[k % acts.len()]),
            input: None,
        });
    }
    let weights = [
        0.0,
        -0.0,
        1.5,
        -1.5,
        f64::MIN_POSITIVE,
        5e-324,
        -1e-300,
        0.1,
    ];
    let innovations = [0u64, 1, 127, 128, 1 << 35, 1 << 56, 1 << 63, u64::MAX];
    let mut links = Vec::new();
    for (k, &innovation) in innovations.iter().enumerate() {
        links.push(Link {
            innovation,
            source: ids[k / 6],
            target: ids[3 + k % 6],
            weight: weights[k],
            enabled: k % 3 != 1,
        });
    }
    for preference in [false, true] {
        let g = Genome::new(
            neurons.clone(),
            links.clone(),
            preference,
            &GenomeLimits::default(),
        )
        .expect("a valid genome");
        let ours = proto::encoded::encode_core_genome(&g);
        assert_eq!(ours.as_ref(), genome_to_wire(&g).encode_to_vec().as_slice());
        // And it reads back as the same wire message.
        assert_eq!(proto::v1::Genome::decode(ours).unwrap(), genome_to_wire(&g));
    }
}

/// A weight mutant's bytes patched from its parent's are the bytes encoded
/// afresh, for genomes of every domain and method, weights of every size
/// and sign, long varints, and disabled links, and so are a grandchild's
/// patched from the child's at the parent's weight offsets; and the patch
/// declines (so the genome is encoded) when the child has a zero weight or
/// other links.
#[test]
fn weights_patched_into_the_parents_bytes_are_the_childs_encoding() {
    use common::genome::{Genome, Link};
    use proto::encoded::{WeightLayout, encode_core_genome, patch_core_genome_weights};
    let weights = [1.5, -2.75, 5e-324, -1e-300, f64::MAX, 0.1, -3.0, 1e-9];
    let mut mix = Mix(11);
    let (mut patched, mut declined) = (0, 0);
    for &d in Domain::ALL {
        for &m in Method::ALL {
            for (seed, hidden) in [(1, 0), (2, 3), (3, 9), (4, 40)] {
                let sample = sample_genome(d, m, seed, hidden);
                let neurons = sample.neurons().to_vec();
                let mut links: Vec<Link> = sample.links().to_vec();
                // Long varints and disabled links, and no zero weight.
                for (k, l) in links.iter_mut().enumerate() {
                    l.innovation = l.innovation.wrapping_mul(1 << (7 * (k % 10)));
                    l.enabled = k % 3 != 2;
                    if l.weight == 0.0 {
                        l.weight = 0.5;
                    }
                }
                links.sort_by_key(|l| l.innovation);
                links.dedup_by_key(|l| l.innovation);
                let preference = sample.module_width() == 3;
                let limits = GenomeLimits::default();
                let like = |links: Vec<Link>| {
                    Genome::new(neurons.clone(), links, preference, &limits)
                        .expect("a valid genome")
                };
                let parent = like(links.clone());
                let bytes = encode_core_genome(&parent);
                let layout = WeightLayout::of(&bytes, &parent).expect("a layout");
                for round in 0..4 {
                    let mut child = links.clone();
                    for l in child.iter_mut() {
                        if mix.next().is_multiple_of(2) {
                            l.weight = weights[(mix.next() % 8) as usize];
                        }
                    }
                    let child = like(child);
                    let got = patch_core_genome_weights(&bytes, &child);
                    assert_eq!(
                        got.as_deref(),
                        Some(encode_core_genome(&child).as_ref()),
                        "{d:?} {m:?} seed {seed} round {round}"
                    );
                    patched += 1;
                    // Down a lineage: the child's bytes have the parent's
                    // layout, and patching them gives a grandchild's bytes.
                    let got = got.expect("patched");
                    assert_eq!(WeightLayout::of(&got, &child).as_ref(), Some(&layout));
                    let mut grandchild = links.clone();
                    for l in grandchild.iter_mut() {
                        l.weight = weights[(mix.next() % 8) as usize];
                    }
                    let grandchild = like(grandchild);
                    assert_eq!(
                        layout.patch(&got, &grandchild).as_deref(),
                        Some(encode_core_genome(&grandchild).as_ref()),
                        "{d:?} {m:?} seed {seed} round {round}, a grandchild"
                    );
                }
                let mut zero = |w: f64| {
                    let mut child = links.clone();
                    let k = (mix.next() % child.len() as u64) as usize;
                    child[k].weight = w;
                    like(child)
                };
                let (plus, minus) = (zero(0.0), zero(-0.0));
                let fewer = like(links[..links.len() - 1].to_vec());
                for child in [plus, minus, fewer] {
                    assert_eq!(patch_core_genome_weights(&bytes, &child), None);
                    assert_eq!(layout.patch(&bytes, &child), None);
                    declined += 1;
                }
                // A parent with one more link than the child is not its layout.
                let mut more = links.clone();
                let last = *more.last().expect("links");
                more.extend(last.innovation.checked_add(1).map(|innovation| Link {
                    innovation,
                    source: last.target,
                    target: last.target,
                    ..last
                }));
                if let Ok(longer) = Genome::new(neurons.clone(), more, preference, &limits)
                    && longer.links().len() > parent.links().len()
                {
                    let b = encode_core_genome(&longer);
                    assert_eq!(patch_core_genome_weights(&b, &parent), None);
                    declined += 1;
                }
            }
        }
    }
    assert!(patched > 400 && declined > 290, "{patched} {declined}");
}

/// A small deterministic generator for the cases below: the splitmix64
/// sequence from a seed, with the core's mixing step.
struct Mix(u64);

impl Mix {
    fn next(&mut self) -> u64 {
        let z = common::rng::splitmix64(self.0);
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }

    /// A value that is often 0 (which proto3 leaves out), sometimes huge.
    fn u64(&mut self) -> u64 {
        match self.below(4) {
            0 => 0,
            1 => self.below(500),
            2 => self.next(),
            _ => self.below(1 << 20),
        }
    }

    fn f64(&mut self) -> f64 {
        match self.below(6) {
            0 => 0.0,
            1 => -0.0,
            2 => f64::from_bits(self.next()),
            _ => self.below(1_000_000) as f64 / 997.0,
        }
    }
}

fn random_result(mix: &mut Mix) -> proto::v1::WorkerMessage {
    use proto::v1;
    let evaluations = (0..mix.below(5))
        .map(|i| v1::GenomeResult {
            index: i as u32,
            evaluation: (mix.below(8) != 0).then(|| v1::Evaluation {
                fitness: mix.f64(),
                per_env: (0..mix.below(5)).map(|_| mix.f64()).collect(),
                brain_steps: (0..mix.below(5))
                    .map(|_| v1::BrainSteps {
                        steps: (0..mix.below(6)).map(|_| mix.u64()).collect(),
                    })
                    .collect(),
                collisions: mix.u64(),
                robot_steps: mix.u64(),
            }),
        })
        .collect();
    v1::WorkerMessage {
        body: Some(v1::worker_message::Body::Result(v1::Result {
            lease_id: mix.u64(),
            attempt: mix.u64() as u32,
            evaluations,
            busy_micros: mix.u64(),
        })),
    }
}

/// Decodes `bytes` both ways: the generated `v1::WorkerMessage` and the
/// master's `encoded::WorkerMessage` must both refuse it or both read it,
/// to the same fields (compared as prost's bytes, so NaN payloads and -0.0
/// count).
///
/// The master reads through [`encoded::ReadSlice::read_slice`], which takes
/// a canonical Result in one pass and leaves the rest to prost; it must
/// answer as prost's decoding of the same type does (the same fields, or
/// an error with the same message).
fn both_decodings_agree(bytes: &[u8]) -> bool {
    use proto::encoded::{self, ReadSlice};
    use proto::v1;
    let generated = v1::WorkerMessage::decode(bytes);
    let masters = encoded::WorkerMessage::decode(bytes);
    let read = encoded::WorkerMessage::read_slice(bytes);
    match (&masters, &read) {
        (Ok(m), Ok(r)) => assert_eq!(
            v1::WorkerMessage::from(m.clone()).encode_to_vec(),
            v1::WorkerMessage::from(r.clone()).encode_to_vec(),
            "the one-pass reading of {bytes:02x?} differs"
        ),
        (Err(m), Err(r)) => assert_eq!(m.to_string(), r.to_string()),
        _ => panic!("read_slice and decode disagree on {bytes:02x?}: {masters:?} / {read:?}"),
    }
    match (generated, masters) {
        (Ok(g), Ok(m)) => {
            assert_eq!(
                v1::WorkerMessage::from(m).encode_to_vec(),
                g.encode_to_vec(),
                "the master read {bytes:02x?} differently"
            );
            true
        }
        (Err(_), Err(_)) => false,
        (g, m) => panic!(
            "only one decoding refused {bytes:02x?}: generated {:?}, master's {:?}",
            g.err(),
            m.err()
        ),
    }
}

#[test]
fn the_masters_reading_of_results_agrees_with_prost() {
    // The master reads Results with proto::encoded's hand-written
    // Evaluation (brain steps and per-environment scores without prost's
    // nested vectors). It must read every message exactly as the generated
    // code does and refuse exactly what it refuses.
    //
    // Every message prost writes is in the shape the master reads in one
    // pass; so are many damaged copies (a value's byte changed), which are
    // then compared with prost's reading too.
    let mut mix = Mix(15);
    let mut messages = 0;
    let mut refused = 0;
    let mut damaged_one_pass = 0;
    for _ in 0..3000 {
        let bytes = random_result(&mut mix).encode_to_vec();
        assert!(both_decodings_agree(&bytes));
        assert!(
            proto::results::read_canonical_result(&bytes).is_some(),
            "{bytes:02x?} not read in one pass"
        );
        messages += 1;
        // Damaged copies: a byte changed, bytes cut off, a byte inserted.
        for _ in 0..8 {
            let mut b = bytes.clone();
            match mix.below(3) {
                0 if !b.is_empty() => {
                    let at = mix.below(b.len() as u64) as usize;
                    b[at] ^= 1 << mix.below(8);
                }
                1 => b.truncate(mix.below(b.len() as u64 + 1) as usize),
                _ => {
                    let at = mix.below(b.len() as u64 + 1) as usize;
                    b.insert(at, mix.next() as u8);
                }
            }
            refused += usize::from(!both_decodings_agree(&b));
            damaged_one_pass += usize::from(proto::results::read_canonical_result(&b).is_some());
        }
    }
    assert!(
        damaged_one_pass > 2000,
        "{damaged_one_pass} damaged copies read in one pass"
    );
    // The damage must reach both outcomes, or the comparison proves little.
    assert!(
        refused > 2000 && refused < 22000,
        "{refused} of 24000 damaged copies refused"
    );
    assert_eq!(messages, 3000);
}

#[test]
fn the_masters_reading_of_results_takes_every_encoding_prost_takes() {
    // Other encoders may write repeated scalars unpacked, fields out of
    // order or twice, and fields this master does not know: an Evaluation
    // built by hand that way (WorkerMessage.result.evaluations[0].evaluation).
    fn key(tag: u64, wire: u64, b: &mut Vec<u8>) {
        varint((tag << 3) | wire, b);
    }
    fn varint(mut v: u64, b: &mut Vec<u8>) {
        while v >= 0x80 {
            b.push(v as u8 | 0x80);
            v >>= 7;
        }
        b.push(v as u8);
    }
    fn delimited(tag: u64, body: &[u8], b: &mut Vec<u8>) {
        key(tag, 2, b);
        varint(body.len() as u64, b);
        b.extend_from_slice(body);
    }
    let mut e = Vec::new();
    key(5, 0, &mut e); // robot_steps first
    varint(450, &mut e);
    for v in [0.25f64, -0.0, 3.5] {
        key(2, 1, &mut e); // per_env unpacked, three of them (one spills)
        e.extend_from_slice(&v.to_le_bytes());
    }
    let mut packed = Vec::new();
    packed.extend_from_slice(&7.0f64.to_le_bytes());
    delimited(2, &packed, &mut e); // and one more, packed
    let mut steps = Vec::new();
    for s in [3u64, 0, 1 << 40] {
        key(1, 0, &mut steps); // BrainSteps.steps unpacked
        varint(s, &mut steps);
    }
    key(9, 0, &mut steps); // unknown field inside BrainSteps
    varint(1, &mut steps);
    delimited(3, &steps, &mut e);
    delimited(3, &[], &mut e); // an empty robot
    key(1, 1, &mut e);
    e.extend_from_slice(&1.0f64.to_le_bytes());
    key(1, 1, &mut e); // fitness again: the last one counts
    e.extend_from_slice(&2.5f64.to_le_bytes());
    delimited(77, b"unknown", &mut e);
    key(4, 0, &mut e);
    varint(12, &mut e);
    let mut genome = Vec::new();
    key(1, 0, &mut genome);
    varint(0, &mut genome);
    delimited(2, &e, &mut genome);
    let mut result = Vec::new();
    key(1, 0, &mut result);
    varint(9, &mut result);
    delimited(3, &genome, &mut result);
    let mut message = Vec::new();
    delimited(3, &result, &mut message);
    assert!(both_decodings_agree(&message));
    let m = proto::encoded::WorkerMessage::decode(message.as_slice()).unwrap();
    let Some(proto::encoded::WorkerBody::Result(r)) = m.body else {
        panic!("not a result")
    };
    let e = r.evaluations[0].evaluation.clone().unwrap();
    assert_eq!(e.fitness, 2.5);
    assert_eq!(
        e.per_env.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        [0.25f64, -0.0, 3.5, 7.0].map(f64::to_bits)
    );
    assert_eq!(e.brain_steps.to_vecs(), vec![vec![3, 0, 1 << 40], vec![]]);
    assert_eq!((e.collisions, e.robot_steps), (12, 450));
    // Wrong wire types are refused, as prost refuses them (Evaluation bodies).
    for bad in [
        [0x15u8, 0, 0, 0, 0].as_slice(), // per_env as a 32-bit value
        &[0x18, 0x01],                   // brain_steps as a varint
        &[0x0a, 0x00],                   // fitness length-delimited
    ] {
        let mut genome = Vec::new();
        delimited(2, bad, &mut genome);
        let mut result = Vec::new();
        delimited(3, &genome, &mut result);
        let mut message = Vec::new();
        delimited(3, &result, &mut message);
        assert!(!both_decodings_agree(&message));
    }
}

#[test]
fn the_one_pass_reading_leaves_other_shapes_to_prost() {
    // Shapes prost's encoder never writes, where the one-pass reading must
    // decline and prost decide: a GenomeResult with its evaluation twice
    // (prost merges the two), fields out of tag order, a field twice, a
    // two-byte key for a known field, an index beyond u32 (prost truncates).
    use proto::v1;
    fn evaluation(fitness: f64, steps: &[u64], robot_steps: u64) -> Vec<u8> {
        v1::Evaluation {
            fitness,
            per_env: vec![fitness],
            brain_steps: vec![v1::BrainSteps {
                steps: steps.to_vec(),
            }],
            collisions: 0,
            robot_steps,
        }
        .encode_to_vec()
    }
    fn delimited(key: u8, body: &[u8], b: &mut Vec<u8>) {
        b.push(key);
        b.push(u8::try_from(body.len()).expect("short"));
        b.extend_from_slice(body);
    }
    fn message(genome_result: &[u8]) -> Vec<u8> {
        let mut result = vec![0x08, 7]; // lease_id 7
        delimited(0x1a, genome_result, &mut result);
        let mut m = Vec::new();
        delimited(0x1a, &result, &mut m);
        m
    }
    let (a, b) = (evaluation(1.5, &[3, 4], 0), evaluation(0.0, &[9], 120));
    let mut twice = vec![0x08, 2];
    delimited(0x12, &a, &mut twice);
    delimited(0x12, &b, &mut twice);
    let mut out_of_order = Vec::new();
    delimited(0x12, &a, &mut out_of_order);
    out_of_order.extend_from_slice(&[0x08, 2]);
    let mut index_twice = vec![0x08, 2, 0x08, 3];
    delimited(0x12, &a, &mut index_twice);
    let mut long_key = vec![0x88, 0x00, 2]; // index, key in two bytes
    delimited(0x12, &a, &mut long_key);
    let mut wide_index = vec![0x08, 0x80, 0x80, 0x80, 0x80, 0x10]; // 2^32
    delimited(0x12, &a, &mut wide_index);
    for (name, g) in [
        ("evaluation twice", twice),
        ("out of order", out_of_order),
        ("index twice", index_twice),
        ("two-byte key", long_key),
        ("index beyond u32", wide_index),
    ] {
        let m = message(&g);
        assert!(both_decodings_agree(&m), "{name}: prost reads it");
        assert!(
            proto::results::read_canonical_result(&m).is_none(),
            "{name}: read in one pass"
        );
    }
    // A long first robot and many empty ones: read, and room is made for
    // no more values than the message holds (a reservation of rows times
    // the first row's length would be 80 GB here).
    let n = 100_000;
    let first = v1::BrainSteps { steps: vec![1; n] };
    let mut e = v1::Evaluation {
        fitness: 2.0,
        brain_steps: vec![first],
        ..Default::default()
    };
    e.brain_steps
        .extend((0..n).map(|_| v1::BrainSteps::default()));
    let m = v1::WorkerMessage {
        body: Some(v1::worker_message::Body::Result(v1::Result {
            lease_id: 1,
            attempt: 0,
            evaluations: vec![v1::GenomeResult {
                index: 0,
                evaluation: Some(e),
            }],
            busy_micros: 5,
        })),
    }
    .encode_to_vec();
    assert!(proto::results::read_canonical_result(&m).is_some());
    assert!(both_decodings_agree(&m));
    // The merge is prost's: the second evaluation's fields over the first's,
    // its repeated fields appended.
    let mut twice = vec![0x08, 2];
    delimited(0x12, &a, &mut twice);
    delimited(0x12, &b, &mut twice);
    use proto::encoded::ReadSlice;
    let m = proto::encoded::WorkerMessage::read_slice(&message(&twice)).expect("reads");
    let Some(proto::encoded::WorkerBody::Result(r)) = m.body else {
        panic!("not a result")
    };
    let e = r.evaluations[0].evaluation.clone().expect("an evaluation");
    assert_eq!(e.fitness, 1.5);
    assert_eq!(e.brain_steps.to_vecs(), vec![vec![3, 4], vec![9]]);
    assert_eq!(e.robot_steps, 120);
}
