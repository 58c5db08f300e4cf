//! The CPPN genome: its types, its JSON interchange form and its validation.
//!
//! The JSON form is the one of `docs/genome.md`. Module membership and output roles follow from position alone:
//! outputs sorted by id, cut into groups of K (2: W, B; 3: W, B, P). The
//! JSON's `module` and `role` labels are derived and must agree with that
//! rule. A genome is first checked on its own ([`Genome::from_json`]:
//! structure, ids, links, limits), then against the domain and method it
//! is evaluated for ([`Genome::validate_for`]: inputs and modules).

// FxHash: these maps key small integers of a bounded genome (GenomeLimits),
// and nothing iterates them, so a fast fixed hash is safe and changes no result.
use rustc_hash::FxHashMap as HashMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::names::{Domain, Method};

/// Kind of a CPPN neuron.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NeuronKind {
    /// The constant-1 bias.
    Bias,
    /// One of the CPPN inputs.
    Input,
    /// An output (a module's W, B or P).
    Output,
    /// A hidden neuron.
    Hidden,
}

/// A CPPN activation function (`docs/spec/evolution.md` section 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `2/(1+exp(-4.9x)) - 1`; every output uses it.
    BipolarSigmoid,
    /// `2*exp(-(2.5x)^2) - 1`.
    Gaussian,
    /// `|x|`.
    Abs,
    /// `sin(2x)`.
    Sine,
}

impl Activation {
    /// All four, in the order of the add-node draw (`docs/spec/neat.md` 5.5).
    pub const ALL: [Activation; 4] = [
        Activation::BipolarSigmoid,
        Activation::Gaussian,
        Activation::Abs,
        Activation::Sine,
    ];
}

/// A CPPN input, in the fixed order x1 y1 x2 y2 [z] [s].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InputName {
    /// Source x.
    X1,
    /// Source y.
    Y1,
    /// Target x.
    X2,
    /// Target y.
    Y2,
    /// Robot index - 1 (team patrol).
    Z,
    /// The SPG situation input.
    S,
}

impl InputName {
    /// How many input names there are (`S` is the last).
    pub const COUNT: usize = InputName::S as usize + 1;

    /// The expected inputs for a domain and method (`docs/spec/evolution.md` section 1).
    pub fn expected(domain: Domain, method: Method) -> Vec<InputName> {
        let mut v = vec![InputName::X1, InputName::Y1, InputName::X2, InputName::Y2];
        if domain.has_z_input() {
            v.push(InputName::Z);
        }
        if method.has_s_input() {
            v.push(InputName::S);
        }
        v
    }

    fn as_str(self) -> &'static str {
        match self {
            InputName::X1 => "x1",
            InputName::Y1 => "y1",
            InputName::X2 => "x2",
            InputName::Y2 => "y2",
            InputName::Z => "z",
            InputName::S => "s",
        }
    }
}

impl fmt::Display for InputName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The role of an output within its module.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// W: substrate link weights.
    Weight,
    /// B: substrate neuron biases.
    Bias,
    /// P: weights of links into the preference neuron.
    Preference,
}

impl Role {
    /// The role at position `i` of a group.
    pub fn at(i: usize) -> Role {
        [Role::Weight, Role::Bias, Role::Preference][i]
    }
}

/// A CPPN neuron.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neuron {
    /// Unique id (shares the innovation number space with links).
    pub id: u32,
    /// Bias, input, output or hidden.
    pub kind: NeuronKind,
    /// The activation function; None for the bias and inputs.
    pub activation: Option<Activation>,
    /// The input's name; inputs only.
    pub input: Option<InputName>,
}

/// A CPPN link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    /// Innovation id, unique within the genome.
    pub innovation: u64,
    /// Source neuron id.
    pub source: u32,
    /// Target neuron id.
    pub target: u32,
    /// Weight (evolution keeps it within [-1.5, 1.5]).
    pub weight: f64,
    /// A disabled link is ignored by evaluation; evolution never disables one.
    pub enabled: bool,
}

/// The weights of a list of links, and nothing else of them, to change:
/// what a weight mutation sees ([`Genome::reweighted`]).
pub struct Weights<'a>(&'a mut [Link]);

impl<'a> Weights<'a> {
    /// The weights of `links`.
    pub fn of(links: &'a mut [Link]) -> Weights<'a> {
        Weights(links)
    }

    /// How many weights (links) there are.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The weight of link `i`, in the links' order. Panics when `i` is out
    /// of range, as indexing does.
    pub fn get_mut(&mut self, i: usize) -> &mut f64 {
        &mut self.0[i].weight
    }

    /// Every weight, in the links' order.
    pub fn iter_mut(&mut self) -> impl Iterator<Item = &mut f64> {
        self.0.iter_mut().map(|l| &mut l.weight)
    }
}

/// Limits on genome size, so that hostile input cannot exhaust memory or time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct GenomeLimits {
    /// Most neurons a genome may have.
    pub max_neurons: usize,
    /// Most links a genome may have.
    pub max_links: usize,
}

impl GenomeLimits {
    /// Refuses a genome of `neurons` neurons and `links` links beyond these
    /// limits; checked before anything is built from untrusted input.
    pub fn check(&self, neurons: usize, links: usize) -> Result<(), GenomeError> {
        if neurons > self.max_neurons {
            return Err(GenomeError::TooManyNeurons {
                count: neurons,
                limit: self.max_neurons,
            });
        }
        if links > self.max_links {
            return Err(GenomeError::TooManyLinks {
                count: links,
                limit: self.max_links,
            });
        }
        Ok(())
    }
}

impl Default for GenomeLimits {
    fn default() -> Self {
        // Paper runs end with tens of neurons and at most a few hundred links;
        // these bounds are two orders of magnitude above that.
        GenomeLimits {
            max_neurons: 10_000,
            max_links: 100_000,
        }
    }
}

/// What is wrong with a genome. Every message names the neuron or link.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GenomeError {
    /// Not valid genome JSON at all.
    #[error("genome JSON: {0}")]
    Json(String),
    /// Too many neurons.
    #[error("genome has {count} neurons, more than the limit of {limit}")]
    TooManyNeurons { count: usize, limit: usize },
    /// Too many links.
    #[error("genome has {count} links, more than the limit of {limit}")]
    TooManyLinks { count: usize, limit: usize },
    /// Two neurons with one id.
    #[error("genome neuron {id}: duplicate neuron id")]
    DuplicateNeuron { id: u32 },
    /// Not exactly one bias.
    #[error("genome has {count} bias neurons (exactly one is required)")]
    BiasCount { count: usize },
    /// An input without a name, or a name on another kind.
    #[error("genome neuron {id}: {problem}")]
    BadNeuron { id: u32, problem: String },
    /// Two links with one innovation id.
    #[error("genome link {innovation}: duplicate innovation id")]
    DuplicateInnovation { innovation: u64 },
    /// Links out of innovation order.
    #[error(
        "genome link {innovation}: listed after link {previous} (links must be in ascending innovation order)"
    )]
    LinkOrder { innovation: u64, previous: u64 },
    /// Two links with the same endpoints.
    #[error(
        "genome link {innovation}: duplicates link {first} ({from} -> {to}); a source and target may be linked once"
    )]
    DuplicateLink {
        innovation: u64,
        first: u64,
        from: u32,
        to: u32,
    },
    /// A link endpoint that is not a neuron.
    #[error("genome link {innovation}: {end} {id} is not a neuron of this genome")]
    UnknownNeuron {
        innovation: u64,
        end: &'static str,
        id: u32,
    },
    /// A link into the bias or an input.
    #[error(
        "genome link {innovation}: target {target} is {what} (inputs and the bias cannot receive links)"
    )]
    LinkIntoInput {
        innovation: u64,
        target: u32,
        what: &'static str,
    },
    /// A NaN or infinite weight.
    #[error("genome link {innovation}: weight {weight} is not finite")]
    NonFiniteWeight { innovation: u64, weight: f64 },
    /// A derived module/role label that disagrees with the position rule.
    #[error(
        "genome neuron {id}: labelled {declared}, but its position among the outputs makes it {expected}"
    )]
    OutputLabel {
        id: u32,
        declared: String,
        expected: String,
    },
    /// The `modules` field disagrees with the outputs.
    #[error(
        "genome declares {declared} modules, but its {outputs} outputs in groups of {k} make {expected}"
    )]
    ModuleCount {
        declared: usize,
        outputs: usize,
        k: usize,
        expected: usize,
    },
    /// Inputs that are not the method's.
    #[error("genome inputs are [{found}], but {domain} with {method} needs [{expected}]")]
    Inputs {
        found: String,
        expected: String,
        domain: Domain,
        method: Method,
    },
    /// Outputs that do not form the method's modules.
    #[error("genome has {outputs} outputs, but {method} in {domain} needs {expected}")]
    Modules {
        outputs: usize,
        expected: String,
        domain: Domain,
        method: Method,
    },
}

/// A CPPN genome. Neurons are kept sorted by id and links by innovation.
/// Serde uses the JSON form (and validates on the way in, default limits).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "GenomeJson", into = "GenomeJson")]
pub struct Genome {
    neurons: Vec<Neuron>,
    links: Vec<Link>,
    /// Outputs per module, K: 3 when the outputs have preference roles, else 2.
    module_width: usize,
    /// Every hidden neuron is an end of a link: a function of the parts,
    /// worked out when they are checked, so that a crossover child with
    /// this genome's structure can be given this genome's neurons
    /// ([`Genome::reweighted_child`]).
    hidden_are_ends: bool,
}

/// The JSON form of a neuron (docs/genome.md).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct NeuronJson {
    id: u32,
    kind: NeuronKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    name: Option<InputName>,
    /// Absent for non-outputs; `null` for an output of a partial group.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "present"
    )]
    module: Option<Option<usize>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    role: Option<Role>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    activation: Option<Activation>,
}

/// Tells a present `null` (Some(None)) from an absent field (None).
fn present<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<Option<usize>>, D::Error> {
    Option::<usize>::deserialize(d).map(Some)
}

/// The JSON form of a link.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LinkJson {
    innovation: u64,
    source: u32,
    target: u32,
    weight: f64,
    #[serde(default = "yes")]
    enabled: bool,
}

fn yes() -> bool {
    true
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct GenomeJson {
    modules: usize,
    neurons: Vec<NeuronJson>,
    links: Vec<LinkJson>,
}

/// Finds neurons by id in a genome's neuron list (sorted by id): a 256-slot
/// table of positions by the id's low byte, so most lookups are one load
/// and a compare; an id whose slot holds another neuron (or none) is looked
/// up by binary search as [`Genome::neuron`] does, so every answer is the
/// binary search's. Used by the structural check and by
/// [`Genome::child_of`].
struct NeuronLookup {
    /// Position + 1 of a neuron whose id has this low byte (0: none).
    slots: [u8; 256],
}

impl NeuronLookup {
    /// The table for `neurons`, sorted by id.
    fn new(neurons: &[Neuron]) -> NeuronLookup {
        let mut slots = [0u8; 256];
        // Positions from 255 on are left to the binary search.
        for (k, n) in neurons.iter().enumerate().take(255) {
            slots[(n.id & 0xff) as usize] = k as u8 + 1;
        }
        NeuronLookup { slots }
    }

    /// The position of the neuron with `id` in `neurons` (the list this was
    /// built from).
    #[inline]
    fn position(&self, neurons: &[Neuron], id: u32) -> Option<usize> {
        let k = (self.slots[(id & 0xff) as usize] as usize).wrapping_sub(1);
        match neurons.get(k) {
            Some(n) if n.id == id => Some(k),
            _ => neurons.binary_search_by_key(&id, |n| n.id).ok(),
        }
    }

    /// The neuron with `id` in `neurons` (the list this was built from).
    #[inline]
    fn get<'a>(&self, neurons: &'a [Neuron], id: u32) -> Option<&'a Neuron> {
        self.position(neurons, id).map(|k| &neurons[k])
    }
}

/// The neuron with `id` in `neurons`, sorted by id (a binary search).
fn neuron_by_id(neurons: &[Neuron], id: u32) -> Option<&Neuron> {
    neurons
        .binary_search_by_key(&id, |n| n.id)
        .ok()
        .map(|k| &neurons[k])
}

/// A link's (source, target) as one key.
#[inline]
fn pair_key(source: u32, target: u32) -> u64 {
    (u64::from(source) << 32) | u64::from(target)
}

/// A set of link (source, target) pairs for a growing list of up to
/// [`PairFilter::MAX_LINKS`] links, without a hash table: a 2,048-bit
/// filter on the stack, and a scan of the list only when a pair's bit is
/// already set (a repeat, or about one pair in 16 by chance at the limit).
/// Its answers are a hash set's; reproduction asks for every gene of every
/// child, where building a hash table per genome was the larger cost.
#[derive(Default)]
pub struct PairFilter {
    bits: [u64; 32],
}

impl PairFilter {
    /// The longest list the filter is meant for; longer ones want a table.
    pub const MAX_LINKS: usize = 128;

    #[inline]
    fn bit(source: u32, target: u32) -> (usize, u64) {
        let b = (pair_key(source, target).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 53) as usize;
        (b / 64, 1u64 << (b % 64))
    }

    /// The position in `links` of the first link from `source` to
    /// `target`, where `links` holds exactly the pairs inserted so far.
    #[inline]
    pub fn find(&self, links: &[Link], source: u32, target: u32) -> Option<usize> {
        let (word, mask) = Self::bit(source, target);
        if self.bits[word] & mask == 0 {
            return None;
        }
        links
            .iter()
            .position(|l| l.source == source && l.target == target)
    }

    /// Adds a pair.
    #[inline]
    pub fn insert(&mut self, source: u32, target: u32) {
        let (word, mask) = Self::bit(source, target);
        self.bits[word] |= mask;
    }
}

/// A crossover child's links as crossover gathers them (`docs/spec/neat.md`
/// 5.6): a gene whose (source, target) pair the child already has does not
/// become a second link but, when asked, sets that link's weight. So no
/// pair ever repeats in it, and [`Genome::child_of`], which takes these,
/// does not look for a repeat again (that search was about 530 instructions
/// per child, `docs/performance.md` section 3, eighth round). The links can
/// only be added through [`ChildLinks::add`], so the guarantee cannot be
/// broken from outside.
pub struct ChildLinks {
    links: Vec<Link>,
    pairs: ChildPairs,
}

/// Where a [`ChildLinks`]' links are found by their ends.
// The filter's 256 bytes stay on the stack on purpose: boxing it would be
// the allocation it is there to avoid.
#[allow(clippy::large_enum_variant)]
enum ChildPairs {
    Filter(PairFilter),
    Table(HashMap<(u32, u32), usize>),
}

impl ChildLinks {
    /// An empty child of parents with `a` and `b` links: its pairs found with
    /// a [`PairFilter`] when the two have at most [`PairFilter::MAX_LINKS`]
    /// links together, else with a hash table.
    pub fn for_parents(a: usize, b: usize) -> ChildLinks {
        ChildLinks::new(a.max(b), a + b > PairFilter::MAX_LINKS)
    }

    /// An empty child with room for `capacity` links, its pairs found with a
    /// hash table (`table`) or a [`PairFilter`]; both answer alike
    /// (crossover's `the_pair_filter_child_is_the_hash_table_child`).
    pub fn new(capacity: usize, table: bool) -> ChildLinks {
        let pairs = if table {
            ChildPairs::Table(HashMap::with_capacity_and_hasher(
                2 * capacity,
                Default::default(),
            ))
        } else {
            ChildPairs::Filter(PairFilter::default())
        };
        ChildLinks {
            links: Vec::with_capacity(capacity),
            pairs,
        }
    }

    /// `gene` as the child's next link when its pair is new; else, with
    /// `overwrite`, its weight on the child's link of that pair.
    #[inline]
    pub fn add(&mut self, gene: &Link, overwrite: bool) {
        let found = match &self.pairs {
            ChildPairs::Filter(f) => f.find(&self.links, gene.source, gene.target),
            ChildPairs::Table(t) => t.get(&(gene.source, gene.target)).copied(),
        };
        match found {
            Some(k) => {
                if overwrite {
                    self.links[k].weight = gene.weight;
                }
            }
            None => {
                match &mut self.pairs {
                    ChildPairs::Filter(f) => f.insert(gene.source, gene.target),
                    ChildPairs::Table(t) => {
                        t.insert((gene.source, gene.target), self.links.len());
                    }
                }
                self.links.push(*gene);
            }
        }
    }

    /// The links so far, in the order added.
    pub fn links(&self) -> &[Link] {
        &self.links
    }
}

/// The first link, in list order, whose (source, target) pair an earlier
/// link has: its position and the earliest such link's innovation. Without
/// a hash table, as this check runs for every genome reproduction makes:
/// a [`PairFilter`] for short lists, a sort for long ones (both find the
/// link a hash table finds, `tests/genome.rs`).
fn first_repeated_pair(links: &[Link]) -> Option<(usize, u64)> {
    if links.len() <= PairFilter::MAX_LINKS {
        let mut seen = PairFilter::default();
        for (k, l) in links.iter().enumerate() {
            if let Some(first) = seen.find(&links[..k], l.source, l.target) {
                return Some((k, links[first].innovation));
            }
            seen.insert(l.source, l.target);
        }
        return None;
    }
    // Sorted by (pair, position): in each run of one pair, the second entry
    // is the pair's first repeat and the first entry its first occurrence.
    let mut order: Vec<(u64, usize)> = links
        .iter()
        .map(|l| pair_key(l.source, l.target))
        .zip(0..)
        .collect();
    order.sort_unstable();
    order
        .chunk_by(|a, b| a.0 == b.0)
        .filter(|run| run.len() > 1)
        .map(|run| (run[1].1, links[run[0].1].innovation))
        .min()
}

/// The first link whose weight is not finite, as [`Genome::new`] reports
/// it: the check of the parts that keep a genome's structure but take new
/// weights ([`Genome::new_like`], [`Genome::reweighted`]).
fn finite_weights(links: &[Link]) -> Result<(), GenomeError> {
    match links.iter().find(|l| !l.weight.is_finite()) {
        Some(l) => Err(GenomeError::NonFiniteWeight {
            innovation: l.innovation,
            weight: l.weight,
        }),
        None => Ok(()),
    }
}

/// One mark per neuron, false to begin with: on the stack for most genomes
/// (a vector per genome would be an allocation on reproduction's and the
/// decoder's paths), in a vector beyond [`Marks::STACK`] neurons.
struct Marks {
    stack: [bool; Marks::STACK],
    heap: Vec<bool>,
}

impl Marks {
    /// The most neurons marked on the stack.
    const STACK: usize = 256;

    fn new() -> Marks {
        Marks {
            stack: [false; Marks::STACK],
            heap: Vec::new(),
        }
    }

    /// `n` marks, all false.
    fn of(&mut self, n: usize) -> &mut [bool] {
        if n <= Marks::STACK {
            &mut self.stack[..n]
        } else {
            self.heap = vec![false; n];
            &mut self.heap
        }
    }
}

/// Whether every hidden neuron (of `neurons`, sorted by id) is the source or
/// the target of one of `links`.
fn every_hidden_is_an_end(neurons: &[Neuron], links: &[Link]) -> bool {
    if neurons.iter().all(|n| n.kind != NeuronKind::Hidden) {
        return true;
    }
    let lookup = NeuronLookup::new(neurons);
    // Workers check every genome they decode.
    let mut marks = Marks::new();
    let ends = marks.of(neurons.len());
    for l in links {
        for id in [l.source, l.target] {
            if let Some(k) = lookup.position(neurons, id) {
                ends[k] = true;
            }
        }
    }
    neurons
        .iter()
        .zip(ends.iter())
        .all(|(n, &end)| n.kind != NeuronKind::Hidden || end)
}

impl Genome {
    /// Builds a genome from parts, checking everything [`Genome::from_json`] checks
    /// except the JSON labels. K is 3 when `preference` is set.
    pub fn new(
        mut neurons: Vec<Neuron>,
        links: Vec<Link>,
        preference: bool,
        limits: &GenomeLimits,
    ) -> Result<Genome, GenomeError> {
        // Stable, so equal ids keep their order. A mutant's neurons come
        // sorted (a crossover child's do not), and the check spares the
        // sort's scratch allocation.
        if !neurons.is_sorted_by_key(|n| n.id) {
            neurons.sort_by_key(|n| n.id);
        }
        let mut g = Genome {
            neurons,
            links,
            module_width: if preference { 3 } else { 2 },
            hidden_are_ends: false,
        };
        g.check_structure(limits)?;
        g.hidden_are_ends = every_hidden_is_an_end(&g.neurons, &g.links);
        Ok(g)
    }

    /// [`Genome::new`] for parts that may be `template`'s with only link
    /// weights changed, as a weight mutation leaves them. Then only the
    /// limits and the weights are checked: every other check looks at what
    /// is the same as in `template`, which passed it. Other parts get the
    /// full check. Either way the answer is `Genome::new`'s, error included
    /// (`tests/genome.rs`, `new_like_answers_as_new_does`). With the genome
    /// comes whether it took the fast path: its neurons, and its links'
    /// innovations, ends and flags, are `template`'s (the master patches
    /// such a genome's wire bytes from its parent's instead of encoding it).
    ///
    /// Reproduction makes about half of each generation this way, and the
    /// full check was about 2,300 instructions per child, against a few
    /// hundred for the comparison (`docs/performance.md` section 3, sixth
    /// round).
    pub fn new_like(
        template: &Genome,
        neurons: Vec<Neuron>,
        links: Vec<Link>,
        preference: bool,
        limits: &GenomeLimits,
    ) -> Result<(Genome, bool), GenomeError> {
        if !template.has_structure(&neurons, &links, preference) {
            return Genome::new(neurons, links, preference, limits).map(|g| (g, false));
        }
        limits.check(neurons.len(), links.len())?;
        finite_weights(&links)?;
        let genome = Genome {
            neurons,
            links,
            module_width: template.module_width,
            // The same neurons and the same ends.
            hidden_are_ends: template.hidden_are_ends,
        };
        Ok((genome, true))
    }

    /// Whether `other` is this genome with other link weights (only): the
    /// same module width, the same neurons, and links with the same
    /// innovations, ends and flags in the same order. Such a genome's wire
    /// bytes are this one's with each link's weight replaced, which the
    /// master uses for the weight mutants and for the crossover children
    /// whose genes are one parent's (`docs/performance.md` section 3).
    pub fn same_structure(&self, other: &Genome) -> bool {
        self.has_structure(&other.neurons, &other.links, other.module_width == 3)
    }

    /// [`Genome::same_structure`] for a genome's parts.
    fn has_structure(&self, neurons: &[Neuron], links: &[Link], preference: bool) -> bool {
        preference == (self.module_width == 3)
            && neurons == &self.neurons[..]
            && self.has_links_of(links)
    }

    /// Whether `links` are this genome's links with other weights (only):
    /// the same innovations, ends and flags in the same order.
    fn has_links_of(&self, links: &[Link]) -> bool {
        links.len() == self.links.len()
            && links.iter().zip(&self.links).all(|(a, b)| {
                a.innovation == b.innovation
                    && a.source == b.source
                    && a.target == b.target
                    && a.enabled == b.enabled
            })
    }

    /// The genome of `links` whose neurons are `first`'s bias, inputs and
    /// outputs plus every end of a link, taken from `first` where it has
    /// the id, else from `second` (an id neither has is left out, and the
    /// link is refused): a crossover child. The answer is `Genome::new`'s
    /// for those neurons, error included (`tests/genome.rs`,
    /// `child_of_answers_as_new_does`).
    ///
    /// Both parents' neurons are sorted by id, so each link end is marked
    /// where it is found and one merge of the two lists gives the neurons
    /// already in order (the ends were once collected, sorted and
    /// deduplicated, and the neurons sorted again). The same walk proves
    /// the child valid: every end was found, no link goes into an input or
    /// the bias, the innovations ascend, the weights are finite, and
    /// `second` gave no bias or input; no pair repeats in a [`ChildLinks`].
    /// Then the neurons are copies of valid ones in strictly ascending id
    /// with `first`'s one bias and its inputs, so the structural check would
    /// pass and is not run (it was about 2,200 instructions per child). Any
    /// other child gets the full check, which finds its error
    /// (`docs/performance.md` section 3).
    pub fn child_of(
        first: &Genome,
        second: &Genome,
        links: ChildLinks,
        preference: bool,
        limits: &GenomeLimits,
    ) -> Result<Genome, GenomeError> {
        // No pair repeats in a `ChildLinks`.
        let links = links.links;
        let (n1, n2) = (&first.neurons[..], &second.neurons[..]);
        // A vector of marks per child would be the allocation this is here
        // to avoid.
        let mut marks = Marks::new();
        let used = marks.of(n1.len() + n2.len());
        let (used1, used2) = used.split_at_mut(n1.len());
        let (find1, find2) = (NeuronLookup::new(n1), NeuronLookup::new(n2));
        // The kind of the neuron with `id` the child gets, marking it.
        let mut mark = |id: u32| {
            if let Some(k) = find1.position(n1, id) {
                used1[k] = true;
                Some(n1[k].kind)
            } else if let Some(k) = find2.position(n2, id) {
                used2[k] = true;
                Some(n2[k].kind)
            } else {
                None
            }
        };
        let mut valid = true;
        let mut previous = None;
        for l in &links {
            let source = mark(l.source);
            let target = mark(l.target);
            valid &= source.is_some()
                && matches!(target, Some(NeuronKind::Hidden | NeuronKind::Output))
                && previous.is_none_or(|p| l.innovation > p)
                && l.weight.is_finite();
            previous = Some(l.innovation);
        }
        let mut neurons = Vec::with_capacity(n1.len().max(n2.len()));
        let (mut i, mut j) = (0, 0);
        loop {
            // Parent 2's marked neurons are ids parent 1 lacks, so no id comes twice.
            let take_first = match (n1.get(i), n2.get(j)) {
                (None, None) => break,
                (Some(_), None) => true,
                (None, Some(_)) => false,
                (Some(a), Some(b)) => a.id <= b.id,
            };
            if take_first {
                if used1[i] || n1[i].kind != NeuronKind::Hidden {
                    neurons.push(n1[i]);
                }
                i += 1;
            } else {
                if used2[j] {
                    valid &= matches!(n2[j].kind, NeuronKind::Hidden | NeuronKind::Output);
                    neurons.push(n2[j]);
                }
                j += 1;
            }
        }
        if !valid || limits.check(neurons.len(), links.len()).is_err() {
            return Genome::new(neurons, links, preference, limits);
        }
        Ok(Genome {
            neurons,
            links,
            module_width: if preference { 3 } else { 2 },
            // Only the marked (link end) hidden neurons were taken.
            hidden_are_ends: true,
        })
    }

    /// [`Genome::child_of`]`(first, _, links, first's module width, limits)`
    /// when `links` are `first`'s links with other weights (the same
    /// innovations, ends and flags in the same order), as for most
    /// crossover children: then the child's neurons are `first`'s, since
    /// its link ends are `first`'s and every hidden neuron of `first` is
    /// one of them, and every check `child_of` makes holds because it held
    /// for `first`, but the weights', which are checked here. Otherwise, or
    /// when `first` has a hidden neuron that is no link's end (which
    /// `child_of` would leave out), the links come back for `child_of`. The
    /// answer is `child_of`'s (`tests/genome.rs`,
    /// `reweighted_child_answers_as_child_of_does`); it costs a comparison
    /// of the links where `child_of` marked every end and merged the
    /// neurons (`docs/performance.md` section 3, ninth round).
    // The declined links go back by value for `child_of`, as they came:
    // boxing them would be an allocation per declined child.
    #[allow(clippy::result_large_err)]
    pub fn reweighted_child(
        first: &Genome,
        links: ChildLinks,
        limits: &GenomeLimits,
    ) -> Result<Genome, ChildLinks> {
        if !first.reweighted_by(&links.links, limits) {
            return Err(links);
        }
        Ok(first.with_own_links(links.links))
    }

    /// [`Genome::reweighted_child`] for links gathered as a plain list, and
    /// given back when they are not `first` reweighted. When they are, their
    /// pairs are `first`'s, which never repeat, so a [`ChildLinks`] fed them
    /// in order would have kept every one of them as it came: the answer is
    /// the same as `reweighted_child`'s for those links (crossover's
    /// `an_uncombined_child_is_the_general_child`). Crossover's common
    /// child (the other parent's unmatched genes not combined) is gathered
    /// this way, without looking each pair up (`docs/performance.md`
    /// section 3, seventeenth round).
    pub fn reweighted_list(
        first: &Genome,
        links: Vec<Link>,
        limits: &GenomeLimits,
    ) -> Result<Genome, Vec<Link>> {
        if !first.reweighted_by(&links, limits) {
            return Err(links);
        }
        Ok(first.with_own_links(links))
    }

    /// Whether `links` make `first` reweighted: a valid child of `first`'s
    /// neurons (every hidden one an end) whose links differ from `first`'s
    /// in finite weights only.
    fn reweighted_by(&self, links: &[Link], limits: &GenomeLimits) -> bool {
        // The neurons and the module width are `first`'s own, so only the
        // links are compared with `first`'s.
        self.hidden_are_ends
            && limits.check(self.neurons.len(), self.links.len()).is_ok()
            && self.has_links_of(links)
            && finite_weights(links).is_ok()
    }

    /// This genome's neurons and module width with `links` that
    /// [`Genome::reweighted_by`] accepted.
    fn with_own_links(&self, links: Vec<Link>) -> Genome {
        Genome {
            neurons: self.neurons.clone(),
            links,
            module_width: self.module_width,
            hidden_are_ends: true,
        }
    }

    /// This genome with link weights changed by `change`, which is given
    /// the weights and nothing else, so the structure stays this genome's:
    /// a weight mutant. The answer is [`Genome::new_like`]'s for this
    /// genome's parts with those weights, error included (the limits, then
    /// the first weight that is not finite), and it is known to be this
    /// genome reweighted without comparing the parts (`tests/genome.rs`,
    /// `reweighted_answers_as_new_like_does`). The comparison was about 400
    /// instructions per mutant (`docs/performance.md` section 3, tenth
    /// round).
    pub fn reweighted(
        &self,
        limits: &GenomeLimits,
        change: impl FnOnce(&mut Weights<'_>),
    ) -> Result<Genome, GenomeError> {
        let mut links = self.links.clone();
        change(&mut Weights::of(&mut links));
        limits.check(self.neurons.len(), links.len())?;
        finite_weights(&links)?;
        Ok(Genome {
            neurons: self.neurons.clone(),
            links,
            module_width: self.module_width,
            hidden_are_ends: self.hidden_are_ends,
        })
    }

    /// Parses and checks genome JSON. Never panics on any input.
    pub fn from_json(text: &str, limits: &GenomeLimits) -> Result<Genome, GenomeError> {
        let raw: GenomeJson =
            serde_json::from_str(text).map_err(|e| GenomeError::Json(e.to_string()))?;
        Self::from_json_form(raw, limits)
    }

    fn from_json_form(raw: GenomeJson, limits: &GenomeLimits) -> Result<Genome, GenomeError> {
        limits.check(raw.neurons.len(), raw.links.len())?;
        let preference = raw.neurons.iter().any(|n| n.role == Some(Role::Preference));
        let neurons: Vec<Neuron> = raw
            .neurons
            .iter()
            .map(|n| Neuron {
                id: n.id,
                kind: n.kind,
                activation: n.activation,
                input: n.name,
            })
            .collect();
        let links = raw
            .links
            .iter()
            .map(|l| Link {
                innovation: l.innovation,
                source: l.source,
                target: l.target,
                weight: l.weight,
                enabled: l.enabled,
            })
            .collect();
        let g = Genome::new(neurons, links, preference, limits)?;
        // The derived labels must agree with the position rule.
        let k = g.module_width;
        let outputs = g.output_ids();
        let whole = outputs.len() / k;
        if raw.modules != whole {
            return Err(GenomeError::ModuleCount {
                declared: raw.modules,
                outputs: outputs.len(),
                k,
                expected: whole,
            });
        }
        let position: HashMap<u32, usize> =
            outputs.iter().enumerate().map(|(i, &id)| (id, i)).collect();
        for n in &raw.neurons {
            let Some(&pos) = position.get(&n.id) else {
                if n.module.is_some() || n.role.is_some() {
                    return Err(GenomeError::BadNeuron {
                        id: n.id,
                        problem: "only output neurons have a module and role".into(),
                    });
                }
                continue;
            };
            let module = if pos / k < whole { Some(pos / k) } else { None };
            let role = Role::at(pos % k);
            let declared_module = n.module.unwrap_or(None);
            let declared_role = n.role.unwrap_or(role);
            if declared_module != module || declared_role != role {
                return Err(GenomeError::OutputLabel {
                    id: n.id,
                    declared: describe(declared_module, declared_role),
                    expected: describe(module, role),
                });
            }
        }
        Ok(g)
    }

    fn check_structure(&self, limits: &GenomeLimits) -> Result<(), GenomeError> {
        limits.check(self.neurons.len(), self.links.len())?;
        // `new` sorted the neurons by id, so a duplicate id is next to its
        // first occurrence (found at the same neuron as a hash set would find
        // it) and a link's ends are found by binary search, with no table
        // built: this check runs for every genome reproduction makes.
        for (k, n) in self.neurons.iter().enumerate() {
            if k > 0 && self.neurons[k - 1].id == n.id {
                return Err(GenomeError::DuplicateNeuron { id: n.id });
            }
            let bad = |problem: &str| {
                Err(GenomeError::BadNeuron {
                    id: n.id,
                    problem: problem.to_string(),
                })
            };
            match n.kind {
                NeuronKind::Input if n.input.is_none() => {
                    return bad("an input needs a name (x1, y1, x2, y2, z or s)");
                }
                NeuronKind::Input | NeuronKind::Bias if n.activation.is_some() => {
                    return bad("the bias and inputs have no activation function");
                }
                NeuronKind::Output | NeuronKind::Hidden if n.activation.is_none() => {
                    return bad("output and hidden neurons need an activation function");
                }
                NeuronKind::Bias | NeuronKind::Output | NeuronKind::Hidden if n.input.is_some() => {
                    return bad("only inputs have a name");
                }
                _ => {}
            }
        }
        let biases = self
            .neurons
            .iter()
            .filter(|n| n.kind == NeuronKind::Bias)
            .count();
        if biases != 1 {
            return Err(GenomeError::BiasCount { count: biases });
        }
        let mut names = [false; InputName::COUNT];
        for n in self.neurons.iter().filter(|n| n.kind == NeuronKind::Input) {
            if let Some(name) = n.input
                && std::mem::replace(&mut names[name as usize], true)
            {
                return Err(GenomeError::BadNeuron {
                    id: n.id,
                    problem: format!("a second input named {name}"),
                });
            }
        }
        // The first link whose (source, target) an earlier link has; its
        // error comes after the link's other checks, as they are in order.
        let repeated = first_repeated_pair(&self.links);
        let lookup = NeuronLookup::new(&self.neurons);
        let mut previous: Option<u64> = None;
        for (k, l) in self.links.iter().enumerate() {
            if let Some(p) = previous {
                if l.innovation == p {
                    return Err(GenomeError::DuplicateInnovation {
                        innovation: l.innovation,
                    });
                }
                if l.innovation < p {
                    return Err(GenomeError::LinkOrder {
                        innovation: l.innovation,
                        previous: p,
                    });
                }
            }
            previous = Some(l.innovation);
            if lookup.get(&self.neurons, l.source).is_none() {
                return Err(GenomeError::UnknownNeuron {
                    innovation: l.innovation,
                    end: "source",
                    id: l.source,
                });
            }
            match lookup.get(&self.neurons, l.target).map(|n| n.kind) {
                None => {
                    return Err(GenomeError::UnknownNeuron {
                        innovation: l.innovation,
                        end: "target",
                        id: l.target,
                    });
                }
                Some(NeuronKind::Input) => {
                    return Err(GenomeError::LinkIntoInput {
                        innovation: l.innovation,
                        target: l.target,
                        what: "an input neuron",
                    });
                }
                Some(NeuronKind::Bias) => {
                    return Err(GenomeError::LinkIntoInput {
                        innovation: l.innovation,
                        target: l.target,
                        what: "the bias neuron",
                    });
                }
                _ => {}
            }
            if !l.weight.is_finite() {
                return Err(GenomeError::NonFiniteWeight {
                    innovation: l.innovation,
                    weight: l.weight,
                });
            }
            if let Some((at, first)) = repeated
                && at == k
            {
                return Err(GenomeError::DuplicateLink {
                    innovation: l.innovation,
                    first,
                    from: l.source,
                    to: l.target,
                });
            }
        }
        Ok(())
    }

    /// Checks that the genome fits a domain and method: exactly the inputs
    /// x1 y1 x2 y2 [+ z for team patrol] [+ s for SPG], in id order, and the
    /// method's modules (1M/SPG 1, MT 2 or 3, 2M 2, 3M 3 of W, B [, P]; MM any
    /// number of at least one, plus at most one partial group).
    pub fn validate_for(&self, domain: Domain, method: Method) -> Result<(), GenomeError> {
        let found: Vec<InputName> = self.inputs().filter_map(|n| n.input).collect();
        let expected = InputName::expected(domain, method);
        if found != expected {
            let join = |v: &[InputName]| {
                v.iter()
                    .map(|n| n.to_string())
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            return Err(GenomeError::Inputs {
                found: join(&found),
                expected: join(&expected),
                domain,
                method,
            });
        }
        let k = method.outputs_per_module();
        let outputs = self.output_count();
        let ok = if self.module_width != k && outputs > 0 {
            false
        } else {
            match method.fixed_modules(domain) {
                Some(m) => outputs == m * k,
                None => outputs >= k,
            }
        };
        if !ok {
            let roles = if k == 3 { "W, B, P" } else { "W, B" };
            let expected = match method.fixed_modules(domain) {
                Some(m) => format!("{} ({m} module(s) of {roles})", m * k),
                None => {
                    format!("at least {k} (modules of {roles}, plus at most one partial group)")
                }
            };
            return Err(GenomeError::Modules {
                outputs,
                expected,
                domain,
                method,
            });
        }
        Ok(())
    }

    /// The neurons, sorted by id.
    pub fn neurons(&self) -> &[Neuron] {
        &self.neurons
    }

    /// The neuron with this id (binary search: the neurons are sorted by id).
    pub fn neuron(&self, id: u32) -> Option<&Neuron> {
        neuron_by_id(&self.neurons, id)
    }

    /// The links, in ascending innovation order.
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// Outputs per module, K.
    pub fn module_width(&self) -> usize {
        self.module_width
    }

    /// The input neurons, in id order.
    pub fn inputs(&self) -> impl Iterator<Item = &Neuron> {
        self.neurons.iter().filter(|n| n.kind == NeuronKind::Input)
    }

    /// The output neuron ids, sorted (the position rule's order).
    pub fn output_ids(&self) -> Vec<u32> {
        self.neurons
            .iter()
            .filter(|n| n.kind == NeuronKind::Output)
            .map(|n| n.id)
            .collect()
    }

    /// Number of output neurons, O.
    pub fn output_count(&self) -> usize {
        self.neurons
            .iter()
            .filter(|n| n.kind == NeuronKind::Output)
            .count()
    }

    /// Number of hidden neurons, H.
    pub fn hidden_count(&self) -> usize {
        self.neurons
            .iter()
            .filter(|n| n.kind == NeuronKind::Hidden)
            .count()
    }

    /// Whole modules: floor(outputs / K).
    pub fn modules(&self) -> usize {
        self.output_count() / self.module_width
    }

    /// The JSON form of docs/genome.md, with the derived module and role labels.
    pub fn to_json(&self) -> String {
        serde_json::to_string(&self.json_form()).expect("genome JSON form always serialises")
    }

    /// The JSON form, indented.
    pub fn to_json_pretty(&self) -> String {
        serde_json::to_string_pretty(&self.json_form()).expect("genome JSON form always serialises")
    }

    fn json_form(&self) -> GenomeJson {
        let k = self.module_width;
        let outputs = self.output_ids();
        let whole = outputs.len() / k;
        let position: HashMap<u32, usize> =
            outputs.iter().enumerate().map(|(i, &id)| (id, i)).collect();
        GenomeJson {
            modules: whole,
            neurons: self
                .neurons
                .iter()
                .map(|n| {
                    let (module, role) = match position.get(&n.id) {
                        Some(&p) => (
                            Some(if p / k < whole { Some(p / k) } else { None }),
                            Some(Role::at(p % k)),
                        ),
                        None => (None, None),
                    };
                    NeuronJson {
                        id: n.id,
                        kind: n.kind,
                        name: n.input,
                        module,
                        role,
                        activation: n.activation,
                    }
                })
                .collect(),
            links: self
                .links
                .iter()
                .map(|l| LinkJson {
                    innovation: l.innovation,
                    source: l.source,
                    target: l.target,
                    weight: l.weight,
                    enabled: l.enabled,
                })
                .collect(),
        }
    }
}

impl TryFrom<GenomeJson> for Genome {
    type Error = GenomeError;
    fn try_from(raw: GenomeJson) -> Result<Genome, GenomeError> {
        Genome::from_json_form(raw, &GenomeLimits::default())
    }
}

impl From<Genome> for GenomeJson {
    fn from(g: Genome) -> GenomeJson {
        g.json_form()
    }
}

fn describe(module: Option<usize>, role: Role) -> String {
    let role = match role {
        Role::Weight => "weight",
        Role::Bias => "bias",
        Role::Preference => "preference",
    };
    match module {
        Some(m) => format!("module {m} {role}"),
        None => format!("{role} of the partial group (module null)"),
    }
}
