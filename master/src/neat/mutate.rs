//! Asexual mutation: exactly one operator per offspring (`docs/spec/neat.md` 5.5, section 4).
//!
//! Operators work on a [`Draft`] (the genome's neuron and link lists) and
//! draw from the run's generator in the order of `docs/spec/neat.md` 5.2.
//! Structural ids come from [`Innovations`]: add node and add link reuse
//! ids for the same change within a generation; module mutation always
//! takes fresh ids.

use rustc_hash::FxHashMap as HashMap;

use common::genome::{
    Activation, Genome, GenomeError, GenomeLimits, Link, Neuron, NeuronKind, Weights,
};
use common::rng::RunRng;
use serde::{Deserialize, Serialize};

use super::config::NeatConfig;

/// The weight-mutation schemes' roulette weights (`docs/spec/neat.md` 5.5): jiggle
/// each link with p 0.5, with p 0.1, one link; reset each link with p 0.1, one link.
pub const SCHEME_WEIGHTS: [f64; 5] = [0.125, 0.125, 0.125, 0.5, 0.125];
/// Per-link probability of the first jiggle scheme.
pub const JIGGLE_MANY: f64 = 0.5;
/// Per-link probability of the second jiggle scheme and of the reset scheme.
pub const PER_LINK_FEW: f64 = 0.1;
/// MM(P) links weigh 1.0 (`docs/spec/evolution.md` section 4).
pub const MMP_WEIGHT: f64 = 1.0;
/// Add node's link into the new neuron weighs 1.0 (`docs/spec/neat.md` 5.5).
pub const SPLIT_IN_WEIGHT: f64 = 1.0;
/// Outputs per MM module: W, B, P.
pub const MM_MODULE_WIDTH: usize = 3;

/// Roulette over weights (`docs/spec/neat.md` 5.2): `t = u * sum(w)`, the first i
/// whose running sum satisfies `t <= cum_i`; an entry of weight 0 is never taken.
pub fn roulette(rng: &mut RunRng, weights: &[f64]) -> usize {
    let total: f64 = weights.iter().sum();
    let t = rng.uniform() * total;
    let mut cum = 0.0;
    let mut last = 0;
    for (i, &w) in weights.iter().enumerate() {
        if w <= 0.0 {
            continue;
        }
        cum += w;
        last = i;
        if t <= cum {
            return i;
        }
    }
    last
}

/// The innovation counter (shared by neurons and links) and this
/// generation's tables for reusing ids of the same structural change.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Innovations {
    /// The next unused id.
    pub next: u64,
    /// Add node, keyed by the split link's id: (neuron, in-link, out-link).
    #[serde(skip)]
    nodes: HashMap<u64, (u64, u64, u64)>,
    /// Add link, keyed by (source, target).
    #[serde(skip)]
    links: HashMap<(u32, u32), u64>,
}

impl Innovations {
    /// A counter starting at `next`.
    pub fn new(next: u64) -> Innovations {
        Innovations {
            next,
            ..Innovations::default()
        }
    }

    /// Clears both tables (start of step 2).
    pub fn clear_tables(&mut self) {
        self.nodes.clear();
        self.links.clear();
    }

    /// A fresh id, never shared.
    pub fn fresh(&mut self) -> u64 {
        let id = self.next;
        self.next += 1;
        id
    }
}

fn neuron_id(id: u64) -> u32 {
    // Ids grow by a few hundred per generation; 2^32 is out of reach.
    u32::try_from(id).expect("neuron ids fit in u32")
}

/// A genome being changed: its neurons (by id) and links (by innovation).
#[derive(Debug, Clone)]
pub struct Draft {
    /// Neurons, sorted by id.
    pub neurons: Vec<Neuron>,
    /// Links, in ascending innovation order.
    pub links: Vec<Link>,
    /// Whether outputs have preference roles (K = 3).
    pub preference: bool,
}

impl Draft {
    /// A copy of a genome.
    pub fn of(g: &Genome) -> Draft {
        Draft {
            neurons: g.neurons().to_vec(),
            links: g.links().to_vec(),
            preference: g.module_width() == 3,
        }
    }

    /// The finished genome, validated.
    pub fn finish(self) -> Result<Genome, GenomeError> {
        let d = self.sorted();
        Genome::new(d.neurons, d.links, d.preference, &GenomeLimits::default())
    }

    /// [`Draft::finish`] for a draft made from `template` ([`Draft::of`]):
    /// when only weights changed, only they are checked, and the flag says
    /// so ([`Genome::new_like`]).
    pub fn finish_like(self, template: &Genome) -> Result<(Genome, bool), GenomeError> {
        let d = self.sorted();
        Genome::new_like(
            template,
            d.neurons,
            d.links,
            d.preference,
            &GenomeLimits::default(),
        )
    }

    /// The draft with its links in innovation order (`Genome::new` sorts
    /// the neurons by id itself). A draft's links are mostly in order
    /// already, and checking spares the stable sort's scratch allocation.
    fn sorted(mut self) -> Draft {
        if !self.links.is_sorted_by_key(|l| l.innovation) {
            self.links.sort_by_key(|l| l.innovation);
        }
        self
    }

    fn has_link(&self, source: u32, target: u32) -> bool {
        self.links
            .iter()
            .any(|l| l.source == source && l.target == target)
    }

    fn has_neuron(&self, id: u32) -> bool {
        self.neurons.iter().any(|n| n.id == id)
    }

    /// Output ids sorted (the position rule's order).
    pub fn output_ids(&self) -> Vec<u32> {
        let mut v: Vec<u32> = self
            .neurons
            .iter()
            .filter(|n| n.kind == NeuronKind::Output)
            .map(|n| n.id)
            .collect();
        v.sort_unstable();
        v
    }

    /// Hidden neuron count.
    pub fn hidden(&self) -> usize {
        self.neurons
            .iter()
            .filter(|n| n.kind == NeuronKind::Hidden)
            .count()
    }
}

/// Which module mutation an MM method uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModuleMutation {
    /// MM(P): links from the copied module's outputs, weight 1.
    Previous,
    /// MM(R): random sources, as many attempts as the copied output's in-degree.
    Random,
    /// MM(D): duplicates of the copied outputs' incoming links.
    Duplicate,
}

impl ModuleMutation {
    /// The module mutation of a method, if it has one.
    pub fn of(method: common::Method) -> Option<ModuleMutation> {
        use common::Method::*;
        match method {
            MmP => Some(ModuleMutation::Previous),
            MmR => Some(ModuleMutation::Random),
            MmD => Some(ModuleMutation::Duplicate),
            _ => None,
        }
    }
}

/// The module-mutation gate (`docs/spec/neat.md` section 4): `H + 1 >= O`.
pub fn module_gate_open(d: &Draft) -> bool {
    gate_open(&d.neurons)
}

/// [`module_gate_open`] for a list of neurons: hidden and output neurons
/// counted, without collecting the output ids.
fn gate_open(neurons: &[Neuron]) -> bool {
    let (mut hidden, mut outputs) = (0, 0);
    for n in neurons {
        match n.kind {
            NeuronKind::Hidden => hidden += 1,
            NeuronKind::Output => outputs += 1,
            _ => {}
        }
    }
    hidden + 1 >= outputs
}

/// The operator the roulette picked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Operator {
    /// Connection weights.
    Weights,
    /// Add link.
    AddLink,
    /// Add node.
    AddNode,
    /// The method's module mutation.
    Module,
}

/// The operator roulette (`docs/spec/neat.md` 5.5), one draw; `gate` is
/// whether the module-mutation gate is open (only asked for MM methods).
fn choose(
    rng: &mut RunRng,
    gate: impl FnOnce() -> bool,
    cfg: &NeatConfig,
    mm: Option<ModuleMutation>,
) -> Operator {
    let o = &cfg.operators;
    let module = match mm {
        Some(_) if gate() => o.module,
        _ => 0.0,
    };
    // [add node, add module, add link, delete link, delete neuron, weights, MM(P), MM(R), MM(D), module deletion]
    let (mmp, mmr, mmd) = match mm {
        Some(ModuleMutation::Previous) => (module, 0.0, 0.0),
        Some(ModuleMutation::Random) => (0.0, module, 0.0),
        Some(ModuleMutation::Duplicate) => (0.0, 0.0, module),
        None => (0.0, 0.0, 0.0),
    };
    let weights = [
        o.add_node, 0.0, o.add_link, 0.0, 0.0, o.weights, mmp, mmr, mmd, 0.0,
    ];
    match roulette(rng, &weights) {
        0 => Operator::AddNode,
        2 => Operator::AddLink,
        6..=8 => Operator::Module,
        _ => Operator::Weights,
    }
}

/// Applies `op` to `d` and returns what it did: an add link that finds no
/// new pair mutates the weights instead, and says so.
fn apply(
    rng: &mut RunRng,
    d: &mut Draft,
    inn: &mut Innovations,
    cfg: &NeatConfig,
    mm: Option<ModuleMutation>,
    op: Operator,
) -> Operator {
    match op {
        Operator::AddNode => {
            add_node(rng, d, inn);
            Operator::AddNode
        }
        Operator::AddLink => {
            if add_link(rng, d, inn, cfg) {
                Operator::AddLink
            } else {
                mutate_weights(rng, &mut Weights::of(&mut d.links), cfg);
                Operator::Weights
            }
        }
        Operator::Module => {
            let kind = mm.expect("an MM weight is only set for MM methods");
            module_mutation(rng, d, inn, kind, cfg.new_link_range);
            Operator::Module
        }
        Operator::Weights => {
            mutate_weights(rng, &mut Weights::of(&mut d.links), cfg);
            Operator::Weights
        }
    }
}

/// Applies exactly one operator to `d` (`docs/spec/neat.md` 5.5) and
/// returns what it did ([`Operator::Weights`] also for an add link that
/// found no new pair and mutated the weights instead).
pub fn mutate(
    rng: &mut RunRng,
    d: &mut Draft,
    inn: &mut Innovations,
    cfg: &NeatConfig,
    mm: Option<ModuleMutation>,
) -> Operator {
    let op = choose(rng, || module_gate_open(d), cfg, mm);
    apply(rng, d, inn, cfg, mm, op)
}

/// A mutant of `parent`: [`mutate`] on its draft, then
/// [`Draft::finish_like`], with the same draws and the same answer. When
/// the roulette picks the weights, the mutant is made by
/// [`Genome::reweighted`], which is known to be `parent` with other weights
/// without comparing it with `parent` (`tests/neat.rs`,
/// `mutant_answers_as_mutate_and_finish_like_do`). The flag says whether
/// the mutant is `parent` with other weights only.
pub fn mutant(
    rng: &mut RunRng,
    parent: &Genome,
    inn: &mut Innovations,
    cfg: &NeatConfig,
    mm: Option<ModuleMutation>,
) -> Result<(Genome, bool), GenomeError> {
    match choose(rng, || gate_open(parent.neurons()), cfg, mm) {
        Operator::Weights => parent
            .reweighted(&GenomeLimits::default(), |w| mutate_weights(rng, w, cfg))
            .map(|g| (g, true)),
        op => {
            let mut d = Draft::of(parent);
            apply(rng, &mut d, inn, cfg, mm, op);
            d.finish_like(parent)
        }
    }
}

/// A weight mutation: the scheme roulette, then that scheme's draws (`docs/spec/neat.md` 5.5).
pub fn mutate_weights(rng: &mut RunRng, w: &mut Weights<'_>, cfg: &NeatConfig) {
    if w.is_empty() {
        return;
    }
    let range = cfg.weight_range;
    let jiggle = |rng: &mut RunRng, w: &mut f64| {
        *w = (*w + (2.0 * rng.uniform() - 1.0) * cfg.jiggle).clamp(-range, range);
    };
    let reset = |rng: &mut RunRng, w: &mut f64| *w = 2.0 * range * rng.uniform() - range;
    let per_link =
        |rng: &mut RunRng, w: &mut Weights<'_>, p: f64, change: &dyn Fn(&mut RunRng, &mut f64)| {
            let mut hit = false;
            for x in w.iter_mut() {
                if rng.uniform() < p {
                    change(rng, x);
                    hit = true;
                }
            }
            if !hit {
                let i = rng.below(w.len());
                change(rng, w.get_mut(i));
            }
        };
    let single = |rng: &mut RunRng, w: &mut Weights<'_>, change: &dyn Fn(&mut RunRng, &mut f64)| {
        let i = rng.below(w.len());
        change(rng, w.get_mut(i));
    };
    match roulette(rng, &SCHEME_WEIGHTS) {
        0 => per_link(rng, w, JIGGLE_MANY, &jiggle),
        1 => per_link(rng, w, PER_LINK_FEW, &jiggle),
        2 => single(rng, w, &jiggle),
        3 => per_link(rng, w, PER_LINK_FEW, &reset),
        _ => single(rng, w, &reset),
    }
}

/// Add node: split a uniformly chosen link, keeping it; source -> h weighs 1,
/// h -> target the old weight; h's activation is drawn uniformly.
pub fn add_node(rng: &mut RunRng, d: &mut Draft, inn: &mut Innovations) {
    if d.links.is_empty() {
        return;
    }
    let old = d.links[rng.below(d.links.len())];
    let activation = Activation::ALL[roulette(rng, &[1.0; 4])];
    let reuse = inn
        .nodes
        .get(&old.innovation)
        .copied()
        .filter(|&(h, _, _)| !d.has_neuron(neuron_id(h)));
    let (h, lin, lout) = match reuse {
        Some(ids) => ids,
        None => {
            let ids = (inn.fresh(), inn.fresh(), inn.fresh());
            inn.nodes.entry(old.innovation).or_insert(ids);
            ids
        }
    };
    let h = neuron_id(h);
    d.neurons.push(Neuron {
        id: h,
        kind: NeuronKind::Hidden,
        activation: Some(activation),
        input: None,
    });
    d.links.push(Link {
        innovation: lin,
        source: old.source,
        target: h,
        weight: SPLIT_IN_WEIGHT,
        enabled: true,
    });
    d.links.push(Link {
        innovation: lout,
        source: h,
        target: old.target,
        weight: old.weight,
        enabled: true,
    });
    d.neurons.sort_by_key(|n| n.id);
}

/// Add link: up to `add_link_attempts` (source, target) draws; the first new
/// pair gets a link of fresh weight. Returns false when every attempt failed.
pub fn add_link(rng: &mut RunRng, d: &mut Draft, inn: &mut Innovations, cfg: &NeatConfig) -> bool {
    let targets: Vec<u32> = d
        .neurons
        .iter()
        .filter(|n| matches!(n.kind, NeuronKind::Output | NeuronKind::Hidden))
        .map(|n| n.id)
        .collect();
    if targets.is_empty() {
        return false;
    }
    for _ in 0..cfg.add_link_attempts {
        let source = d.neurons[rng.below(d.neurons.len())].id;
        let target = targets[rng.below(targets.len())];
        if d.has_link(source, target) {
            continue;
        }
        let innovation = *inn.links.entry((source, target)).or_insert_with(|| {
            let id = inn.next;
            inn.next += 1;
            id
        });
        let weight = 2.0 * cfg.new_link_range * rng.uniform() - cfg.new_link_range;
        d.links.push(Link {
            innovation,
            source,
            target,
            weight,
            enabled: true,
        });
        return true;
    }
    false
}

/// Module mutation (`docs/spec/neat.md` section 4): copies a random whole module
/// into new W, B, P outputs with fresh ids (neuron, then its links, per role).
/// MM(R)'s weights are `u * (2 * new_link_range) - new_link_range`.
pub fn module_mutation(
    rng: &mut RunRng,
    d: &mut Draft,
    inn: &mut Innovations,
    kind: ModuleMutation,
    new_link_range: f64,
) {
    let outputs = d.output_ids();
    let modules = outputs.len() / MM_MODULE_WIDTH;
    if modules == 0 {
        return;
    }
    let m = rng.below(modules);
    // MM(R)'s source list: bias, inputs, old outputs by id, hidden by id, then new outputs.
    let by_kind = |k: NeuronKind| d.neurons.iter().filter(move |n| n.kind == k).map(|n| n.id);
    let mut sources: Vec<u32> = by_kind(NeuronKind::Bias)
        .chain(by_kind(NeuronKind::Input))
        .chain(outputs.iter().copied())
        .chain(by_kind(NeuronKind::Hidden))
        .collect();
    for &copied in &outputs[m * MM_MODULE_WIDTH..(m + 1) * MM_MODULE_WIDTH] {
        let new = neuron_id(inn.fresh());
        d.neurons.push(Neuron {
            id: new,
            kind: NeuronKind::Output,
            activation: Some(Activation::BipolarSigmoid),
            input: None,
        });
        sources.push(new);
        match kind {
            ModuleMutation::Previous => {
                let innovation = inn.fresh();
                d.links.push(Link {
                    innovation,
                    source: copied,
                    target: new,
                    weight: MMP_WEIGHT,
                    enabled: true,
                });
            }
            ModuleMutation::Random => {
                let n = d.links.iter().filter(|l| l.target == copied).count();
                for _ in 0..n {
                    let source = sources[rng.below(sources.len())];
                    let weight = rng.uniform() * (2.0 * new_link_range) - new_link_range;
                    if !d.has_link(source, new) {
                        let innovation = inn.fresh();
                        d.links.push(Link {
                            innovation,
                            source,
                            target: new,
                            weight,
                            enabled: true,
                        });
                    }
                }
            }
            ModuleMutation::Duplicate => {
                let incoming: Vec<Link> = d
                    .links
                    .iter()
                    .filter(|l| l.target == copied)
                    .copied()
                    .collect();
                for l in incoming {
                    let innovation = inn.fresh();
                    d.links.push(Link {
                        innovation,
                        source: l.source,
                        target: new,
                        weight: l.weight,
                        enabled: true,
                    });
                }
            }
        }
    }
    d.neurons.sort_by_key(|n| n.id);
}
