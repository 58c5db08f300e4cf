//! The population and one NEAT generation, step by step as `docs/spec/neat.md` 5.4 says.
//!
//! With this project's departures (`docs/spec/neat.md`, last list): one
//! generator, species walked in ascending id, stable member sorts,
//! population roulette over selectable genomes only, stagnation flags
//! cleared on improvement, crossover copies genes and keeps all of parent
//! 1's outputs, and the population kept at exactly N (largest-remainder
//! targets, `S = T - E - A`).

use rustc_hash::FxHashMap as HashMap;

use common::brain_steps::BrainSteps;
use common::genome::{Genome, GenomeError};
use common::rng::RunRng;
use common::sample::{InitialIds, initial_genome_with};
use common::{Domain, Method};
use serde::{Deserialize, Serialize};

use super::config::NeatConfig;
use super::crossover::crossover;
use super::index::IdIndex;
use super::mutate::{Innovations, ModuleMutation, mutant};
use super::speciate::{Species, closer_than, round_half_even};

/// What an evaluation tells evolution about one genome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalResult {
    /// Fitness, finite and at least 1e-7.
    pub fitness: f64,
    /// Per robot, steps each brain acted (for brain-use statistics); stored
    /// and serialised in the nested form.
    pub brain_steps: BrainSteps,
}

impl EvalResult {
    /// Brains that acted in at least one step, over all robots.
    pub fn brains_used(&self) -> usize {
        self.brain_steps.brains_used(0.0)
    }
}

/// One genome of the population.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Individual {
    /// Genome id, unique within the run.
    pub id: u64,
    /// The CPPN genome.
    pub genome: Genome,
    /// Generations survived.
    pub age: u32,
    /// The species it is in.
    pub species: u64,
    /// Species of its parents when it was created (None: initial, or asexual's second).
    pub parent_species: [Option<u64>; 2],
    /// Its evaluation; None until evaluated. Elites keep theirs (same genome, same bits).
    pub result: Option<EvalResult>,
}

impl Individual {
    /// The fitness (0 before evaluation).
    pub fn fitness(&self) -> f64 {
        self.result.as_ref().map_or(0.0, |r| r.fitness)
    }
}

/// Why reproduction failed: an operator produced an invalid genome (a bug, never input).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("offspring {id} is invalid: {source}")]
pub struct ReproductionError {
    /// The offspring's genome id.
    pub id: u64,
    /// What validation said.
    pub source: GenomeError,
}

/// The population list, the species table and the speciation state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Population {
    /// The population list.
    pub individuals: Vec<Individual>,
    /// The species table, in ascending id.
    pub species: Vec<Species>,
    /// Compatibility threshold.
    pub threshold: f64,
    /// The threshold step.
    pub delta: f64,
    /// Whether a threshold adjustment phase is running.
    pub adjusting: bool,
    /// Mean complexity (neurons + links) of the last statistics pass.
    pub complexity: f32,
    /// The complexity reference for re-speciation.
    pub complexity_ref: f32,
    /// Innovation counter (shared by neurons and links).
    pub innovations: Innovations,
    /// Next genome id.
    pub next_genome: u64,
    /// Next species id.
    pub next_species: u64,
}

/// (E, A, S) of a species with target T and `members` members: elites
/// `min(members, floor(0.2 T))` (1 if that is 0 while T > 1), asexual
/// `max(1, round((T - E) * 0.5))`, sexual `T - E - A`; nothing for T = 0.
pub fn offspring_counts(t: usize, members: usize, cfg: &NeatConfig) -> (usize, usize, usize) {
    if t == 0 {
        return (0, 0, 0);
    }
    let mut e = members.min((cfg.elitism * t as f64).floor() as usize);
    if e == 0 && t > 1 {
        e = 1;
    }
    let a = round_half_even((t - e) as f64 * cfg.asexual).max(1);
    (e, a, t - e - a)
}

/// Largest-remainder apportionment of `n` over weights (`docs/spec/neat.md`,
/// departures): floors, then +1 to the largest fractional parts, ties in order.
pub fn apportion(weights: &[f64], n: usize) -> Vec<usize> {
    let total: f64 = weights.iter().sum();
    let raw: Vec<f64> = weights.iter().map(|w| w / total * n as f64).collect();
    let mut t: Vec<usize> = raw.iter().map(|r| r.floor() as usize).collect();
    let given: usize = t.iter().sum();
    let mut order: Vec<usize> = (0..weights.len()).collect();
    order.sort_by(|&a, &b| (raw[b] - raw[b].floor()).total_cmp(&(raw[a] - raw[a].floor())));
    for &i in order.iter().take(n.saturating_sub(given)) {
        t[i] += 1;
    }
    t
}

/// Where a genome looks for its species: its parent species 1 and 2 (those
/// in the table), then every other species in table order. An iterator, so
/// that speciating a genome allocates nothing.
fn search_order(species: &[Species], parents: &[Option<u64>; 2]) -> impl Iterator<Item = usize> {
    let find = |p: Option<u64>| p.and_then(|id| species.binary_search_by_key(&id, |s| s.id).ok());
    let first = find(parents[0]);
    let second = find(parents[1]).filter(|&k| Some(k) != first);
    first
        .into_iter()
        .chain(second)
        .chain((0..species.len()).filter(move |&k| Some(k) != first && Some(k) != second))
}

impl Population {
    /// N initial genomes (`docs/spec/neat.md` 5.3), ids 0..N-1, not yet evaluated.
    pub fn initial(
        rng: &mut RunRng,
        cfg: &NeatConfig,
        domain: Domain,
        method: Method,
    ) -> Population {
        let modules = method.initial_modules(domain);
        let individuals = (0..cfg.population as u64)
            .map(|id| Individual {
                id,
                genome: initial_genome_with(rng, domain, method, modules),
                age: 0,
                species: 0,
                parent_species: [None, None],
                result: None,
            })
            .collect();
        Population {
            individuals,
            species: Vec::new(),
            threshold: cfg.initial_threshold,
            delta: 0.0,
            adjusting: false,
            complexity: 0.0,
            complexity_ref: 0.0,
            innovations: Innovations::new(InitialIds::new(domain, method, modules).next_innovation),
            next_genome: cfg.population as u64,
            next_species: 0,
        }
    }

    /// Genome ids to their places in the list as it is now.
    fn index(&self) -> IdIndex {
        IdIndex::of(self.individuals.iter().map(|x| x.id))
    }

    /// Initialisation after generation 0 is evaluated: speciate in list
    /// order, statistics and targets, and the complexity reference.
    pub fn initialise(&mut self, rng: &mut RunRng, cfg: &NeatConfig) {
        let mut reps = self.representatives();
        for i in 0..self.individuals.len() {
            self.speciate(i, &mut reps, cfg);
        }
        self.statistics(rng, cfg);
        self.complexity_ref = self.complexity;
    }

    /// Where each species' representative (Members[0]) is in the list, in
    /// table order. A speciation pass finds them once and keeps the list
    /// beside the table as species are founded, instead of looking each
    /// representative's id up at every comparison (`docs/performance.md`
    /// section 3, seventeenth round).
    fn representatives(&self) -> Vec<usize> {
        if self.species.is_empty() {
            return Vec::new();
        }
        let index = self.index();
        self.species.iter().map(|s| index[&s.members[0]]).collect()
    }

    /// The first species in individual i's search order whose
    /// representative is closer than the threshold (`reps`:
    /// [`Population::representatives`]).
    fn compatible(&self, i: usize, reps: &[usize], cfg: &NeatConfig) -> Option<usize> {
        debug_assert_eq!(reps.len(), self.species.len());
        let ind = &self.individuals[i];
        search_order(&self.species, &ind.parent_species).find(|&k| {
            let rep = &self.individuals[reps[k]].genome;
            closer_than(&ind.genome, rep, cfg, self.threshold)
        })
    }

    /// Places individual i in the first compatible species (its parent
    /// species first), or founds a new one at the table's end (and its
    /// representative at the end of `reps`).
    fn speciate(&mut self, i: usize, reps: &mut Vec<usize>, cfg: &NeatConfig) {
        if let Some(k) = self.compatible(i, reps, cfg) {
            let id = self.individuals[i].id;
            self.species[k].members.push(id);
            self.individuals[i].species = self.species[k].id;
            return;
        }
        let sid = self.next_species;
        self.next_species += 1;
        self.individuals[i].species = sid;
        self.species
            .push(Species::founded(sid, self.individuals[i].id));
        reps.push(i);
    }

    /// Step 8: sort members, champion, stagnation and pardon, means, targets, elites, complexity.
    pub fn statistics(&mut self, rng: &mut RunRng, cfg: &NeatConfig) {
        let index = self.index();
        let fit = |id: &u64| self.individuals[index[id]].fitness();
        let age = |id: &u64| self.individuals[index[id]].age;
        // Each member's (fitness, age) looked up once, not at every comparison.
        let mut keyed: Vec<(u64, u32, usize, u64)> = Vec::new();
        for s in self.species.iter_mut() {
            rank(
                &mut keyed,
                s.members.iter().map(|id| (fit(id), age(id), *id)),
            );
            s.members.clear();
            s.members.extend(keyed.iter().map(|k| k.3));
        }
        let champion = self.champion_fitness(&index);
        let mut stagnation_seen = false;
        for s in self.species.iter_mut() {
            let top = fit(&s.members[0]);
            if top > s.best_fitness {
                s.best_fitness = top;
                s.last_improvement = s.age;
                s.stagnant = false;
            } else if s.age - s.last_improvement > cfg.stagnation_age {
                s.stagnant = true;
                stagnation_seen = true;
            }
        }
        if stagnation_seen {
            let champs: Vec<usize> = (0..self.species.len())
                .filter(|&k| fit(&self.species[k].members[0]) == champion)
                .collect();
            let pardon = match champs.as_slice() {
                [one] if self.species[*one].stagnant => Some(*one),
                [_, _, ..] if champs.iter().all(|&k| self.species[k].stagnant) => {
                    Some(champs[rng.below(champs.len())])
                }
                _ => None,
            };
            if let Some(k) = pardon {
                let s = &mut self.species[k];
                s.stagnant = false;
                s.last_improvement = s.age;
            }
        }
        let means: Vec<f64> = self
            .species
            .iter()
            .map(|s| {
                let total: f64 = s.members.iter().map(fit).sum();
                let mean = total / s.members.len() as f64;
                if s.stagnant {
                    mean * cfg.stagnation_penalty
                } else {
                    mean
                }
            })
            .collect();
        let targets = apportion(&means, cfg.population);
        for (s, t) in self.species.iter_mut().zip(targets) {
            s.target = t;
            s.elites = offspring_counts(t, s.members.len(), cfg).0;
        }
        let size: u64 = self
            .individuals
            .iter()
            .map(|x| (x.genome.neurons().len() + x.genome.links().len()) as u64)
            .sum();
        self.complexity = size as f32 / self.individuals.len() as f32;
    }

    /// The champion's fitness: the highest Members[0] fitness (`index`:
    /// [`Population::index`]).
    fn champion_fitness(&self, index: &IdIndex) -> f64 {
        self.species
            .iter()
            .map(|s| self.individuals[index[&s.members[0]]].fitness())
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The champion: Members[0] of the first species (ascending id) whose
    /// Members[0] has strictly the highest fitness.
    pub fn champion(&self) -> &Individual {
        let index = self.index();
        let mut best: Option<&Individual> = None;
        for s in &self.species {
            let m = &self.individuals[index[&s.members[0]]];
            if best.is_none_or(|b| m.fitness() > b.fitness()) {
                best = Some(m);
            }
        }
        best.expect("a population has at least one species")
    }

    /// Rebuilds the population list as species in table order, members in
    /// member order (individuals no member names are dropped). An id the
    /// list holds twice is the later one, and a second member naming it
    /// gets nothing, as a map keyed by id would answer; the places come
    /// from the id index and each individual is taken from its old place,
    /// so no map of individuals is built (`docs/performance.md` section 3,
    /// eleventh round).
    fn rebuild_list(&mut self) {
        let index = self.index();
        let mut old: Vec<Option<Individual>> = self.individuals.drain(..).map(Some).collect();
        for s in &self.species {
            for id in &s.members {
                if let Some(x) = index.get(*id).and_then(|k| old[k].take()) {
                    self.individuals.push(x);
                }
            }
        }
    }

    /// Steps 1 to 6 of a generation: the next population, elites (with their
    /// cached evaluations) followed by unevaluated offspring. Returns the
    /// offspring that differ from a parent in link weights only, as
    /// (child id, parent id) in birth order: the mutants and crossover
    /// children whose neurons and links' innovations, ends and flags are
    /// that parent's ([`Genome::same_structure`]).
    pub fn reproduce(
        &mut self,
        rng: &mut RunRng,
        cfg: &NeatConfig,
        method: Method,
    ) -> Result<Vec<(u64, u64)>, ReproductionError> {
        self.eliminate_species_without_target(rng, cfg);
        self.innovations.clear_tables();
        let mut births = Births {
            innovations: std::mem::take(&mut self.innovations),
            next_genome: self.next_genome,
            // At most a population's worth: the vectors never grow (moving
            // every newborn so far at each doubling).
            offspring: Vec::with_capacity(cfg.population),
            reweighted: Vec::with_capacity(cfg.population),
        };
        {
            let index = self.index();
            let parents = Parents::new(self, &index, cfg, ModuleMutation::of(method));
            parents.asexual_offspring(rng, &mut births)?;
            parents.sexual_offspring(rng, &mut births)?;
        }
        self.innovations = births.innovations;
        self.next_genome = births.next_genome;
        self.trim_to_elites();
        self.add_offspring(births.offspring, cfg);
        self.adjust_threshold(cfg);
        Ok(births.reweighted)
    }

    /// Step 1: species whose target is 0 are eliminated (and the statistics
    /// recomputed over the rest).
    fn eliminate_species_without_target(&mut self, rng: &mut RunRng, cfg: &NeatConfig) {
        let before = self.species.len();
        self.species.retain(|s| s.target > 0);
        if self.species.len() != before {
            self.rebuild_list();
            self.statistics(rng, cfg);
        }
    }

    /// Step 4: every species keeps only its elites; species without elites go.
    fn trim_to_elites(&mut self) {
        self.species.retain(|s| s.elites > 0);
        for s in self.species.iter_mut() {
            s.members.truncate(s.elites);
        }
        self.rebuild_list();
    }

    /// Step 5: the offspring join the list in birth order, each speciated
    /// as it arrives (the list only grows here).
    fn add_offspring(&mut self, offspring: Vec<Individual>, cfg: &NeatConfig) {
        let mut reps = self.representatives();
        for o in offspring {
            self.individuals.push(o);
            self.speciate(self.individuals.len() - 1, &mut reps, cfg);
        }
    }

    /// Step 6: move the threshold towards the target species count, or
    /// re-speciate when the complexity drifted.
    fn adjust_threshold(&mut self, cfg: &NeatConfig) {
        let count = self.species.len();
        let step = cfg
            .min_threshold_delta
            .max(cfg.threshold_delta_fraction * self.threshold);
        if count < cfg.target_species_min {
            if self.adjusting {
                self.delta *= if self.delta < 0.0 {
                    cfg.threshold_delta_growth
                } else {
                    cfg.threshold_delta_reversal
                };
            } else {
                self.adjusting = true;
                self.delta = -step;
            }
            self.threshold = cfg.min_threshold.max(self.threshold + self.delta);
            self.respeciate(cfg);
        } else if count > cfg.target_species_max {
            if self.adjusting {
                self.delta *= if self.delta > 0.0 {
                    cfg.threshold_delta_growth
                } else {
                    cfg.threshold_delta_reversal
                };
            } else {
                self.adjusting = true;
                self.delta = step;
            }
            self.threshold += self.delta;
            self.respeciate(cfg);
        } else {
            self.adjusting = false;
            let drift =
                (self.complexity - self.complexity_ref).abs() as f64 / self.complexity_ref as f64;
            if drift > cfg.complexity_tolerance {
                self.respeciate(cfg);
                self.complexity_ref = self.complexity;
            }
        }
    }

    /// Re-assigns every genome, in list order, into a new table.
    fn respeciate(&mut self, cfg: &NeatConfig) {
        let old: HashMap<u64, Species> = self.species.drain(..).map(|s| (s.id, s)).collect();
        let mut reps = Vec::new();
        for i in 0..self.individuals.len() {
            if let Some(k) = self.compatible(i, &reps, cfg) {
                self.species[k].members.push(self.individuals[i].id);
                self.individuals[i].species = self.species[k].id;
                continue;
            }
            let current = self.individuals[i].species;
            let id = self.individuals[i].id;
            let new = match (
                old.get(&current),
                self.species.binary_search_by_key(&current, |s| s.id),
            ) {
                (Some(s), Err(_)) => Species {
                    members: vec![id],
                    ..s.clone()
                },
                _ => {
                    let sid = self.next_species;
                    self.next_species += 1;
                    Species::founded(sid, id)
                }
            };
            self.individuals[i].species = new.id;
            let at = self.species.partition_point(|s| s.id < new.id);
            self.species.insert(at, new);
            reps.insert(at, i);
        }
    }

    /// Step 9: genome and species ages + 1.
    pub fn age(&mut self) {
        for x in self.individuals.iter_mut() {
            x.age += 1;
        }
        for s in self.species.iter_mut() {
            s.age += 1;
        }
    }

    /// Mean fitness of the population list.
    pub fn mean_fitness(&self) -> f64 {
        self.individuals
            .iter()
            .map(Individual::fitness)
            .sum::<f64>()
            / self.individuals.len() as f64
    }
}

/// A fitness as an integer that orders as `b.total_cmp(&a)` orders `a`
/// before `b` (highest first, NaNs by sign at the ends): `f64::total_cmp`'s
/// own mapping of the bits to a signed order, made unsigned and reversed.
/// A species' members are sorted on integer keys, which compare in one
/// instruction where the float comparison and its tie-break were a call
/// each (`docs/performance.md` section 3, ninth round).
fn descending(fitness: f64) -> u64 {
    let bits = fitness.to_bits() as i64;
    let ordered = bits ^ (((bits >> 63) as u64) >> 1) as i64;
    !((ordered as u64) ^ (1 << 63))
}

/// Ranks (fitness, age, id) triples into `keyed` (scratch, reused across
/// species; the ids are `k.3` in order): fitness highest first by
/// `total_cmp`, then the younger, ties in both keeping their order, as a
/// stable sort keeps them. The place in the input makes every key
/// distinct, so the unstable sort is the stable one.
fn rank(keyed: &mut Vec<(u64, u32, usize, u64)>, members: impl Iterator<Item = (f64, u32, u64)>) {
    keyed.clear();
    keyed.extend(
        members
            .enumerate()
            .map(|(place, (fitness, age, id))| (descending(fitness), age, place, id)),
    );
    keyed.sort_unstable();
}

/// What steps 2 and 3 produce: the offspring in birth order, with the
/// innovation tables and the genome id counter they advanced, and which
/// offspring differ from a parent in link weights only.
struct Births {
    innovations: Innovations,
    next_genome: u64,
    offspring: Vec<Individual>,
    reweighted: Vec<(u64, u64)>,
}

impl Births {
    /// The next genome id.
    fn id(&mut self) -> u64 {
        let id = self.next_genome;
        self.next_genome += 1;
        id
    }

    /// A newborn: age 0, not yet speciated or evaluated.
    fn push(&mut self, id: u64, genome: Genome, parent_species: [Option<u64>; 2]) {
        self.offspring.push(Individual {
            id,
            genome,
            age: 0,
            species: 0,
            parent_species,
            result: None,
        });
    }
}

/// Parent selection over the current population (steps 2 and 3): roulette
/// wheels over each species' selectable members and over the whole
/// population's, and the two ways of making a child.
struct Parents<'a> {
    individuals: &'a [Individual],
    index: &'a IdIndex,
    species: &'a [Species],
    /// Each species' selectable members, species in table order.
    wheels: Vec<Wheel>,
    /// Every species' selectable members, species in table order.
    pool: Wheel,
    cfg: &'a NeatConfig,
    mm: Option<ModuleMutation>,
}

/// A roulette wheel over fixed ids: each id's running fitness sum, summed
/// left to right from 0 as the linear scan of `docs/spec/neat.md` sums
/// them. Fitness does not change during reproduction, so the sums are made
/// once per generation instead of once per draw (a spin was a scan over
/// the population with a map lookup per member: 13% of the master's CPU).
struct Wheel {
    ids: Vec<u64>,
    sums: Vec<f64>,
}

impl Wheel {
    fn new(ids: Vec<u64>, fitness: impl Fn(u64) -> f64) -> Wheel {
        let mut total = 0.0;
        let sums = ids
            .iter()
            .map(|&m| {
                total += fitness(m);
                total
            })
            .collect();
        Wheel { ids, sums }
    }

    /// One uniform draw `u`: the first id whose running sum reaches
    /// `u x total`, as the scan picks it. Fitness is positive, so the sums
    /// never decrease and a binary search finds the same id; the total is
    /// the last running sum, bit for bit the scan's left-to-right total.
    fn spin(&self, rng: &mut RunRng) -> u64 {
        let total = self.sums.last().copied().unwrap_or(0.0);
        let t = rng.uniform() * total;
        let i = self.sums.partition_point(|&c| c < t);
        self.ids[i.min(self.ids.len() - 1)]
    }
}

impl<'a> Parents<'a> {
    fn new(
        p: &'a Population,
        index: &'a IdIndex,
        cfg: &'a NeatConfig,
        mm: Option<ModuleMutation>,
    ) -> Parents<'a> {
        let mut parents = Parents {
            individuals: &p.individuals,
            index,
            species: &p.species,
            wheels: Vec::new(),
            pool: Wheel::new(Vec::new(), |_| 0.0),
            cfg,
            mm,
        };
        let fitness = |m: u64| p.individuals[index[&m]].fitness();
        parents.wheels = p
            .species
            .iter()
            .map(|s| Wheel::new(s.members[..parents.selectable(s)].to_vec(), fitness))
            .collect();
        parents.pool = Wheel::new(
            parents
                .wheels
                .iter()
                .flat_map(|w| w.ids.iter().copied())
                .collect(),
            fitness,
        );
        parents
    }

    fn individual(&self, id: u64) -> &'a Individual {
        &self.individuals[self.index[&id]]
    }

    /// The members of a species that may be selected: the best
    /// round-half-even(members x selection), at least one.
    fn selectable(&self, s: &Species) -> usize {
        round_half_even(s.members.len() as f64 * self.cfg.selection).max(1)
    }

    /// Fitness-proportionate choice among species `k`'s selectable members.
    fn species_roulette(&self, rng: &mut RunRng, k: usize) -> u64 {
        self.wheels[k].spin(rng)
    }

    /// Fitness-proportionate choice among every species' selectable members.
    fn population_roulette(&self, rng: &mut RunRng) -> u64 {
        self.pool.spin(rng)
    }

    /// A second parent: drawn again while it is the first, up to
    /// `parent_attempts` draws in all.
    fn second(&self, rng: &mut RunRng, p1: u64, draw: impl Fn(&mut RunRng) -> u64) -> u64 {
        let mut p2 = draw(rng);
        for _ in 1..self.cfg.parent_attempts {
            if p2 != p1 {
                break;
            }
            p2 = draw(rng);
        }
        p2
    }

    /// A mutated copy of `parent`.
    fn mutant(
        &self,
        rng: &mut RunRng,
        births: &mut Births,
        parent: u64,
    ) -> Result<(), ReproductionError> {
        let p = self.individual(parent);
        let id = births.id();
        let (genome, weights_only) =
            mutant(rng, &p.genome, &mut births.innovations, self.cfg, self.mm)
                .map_err(|source| ReproductionError { id, source })?;
        if weights_only {
            births.reweighted.push((id, parent));
        }
        births.push(id, genome, [Some(p.species), None]);
        Ok(())
    }

    /// The crossover child of two different parents.
    fn child(
        &self,
        rng: &mut RunRng,
        births: &mut Births,
        p1: u64,
        p2: u64,
    ) -> Result<(), ReproductionError> {
        let (a, b) = (self.individual(p1), self.individual(p2));
        let id = births.id();
        let (genome, like_first) = crossover(
            rng,
            &a.genome,
            a.fitness(),
            &b.genome,
            b.fitness(),
            self.cfg.combine_disjoint_excess,
        )
        .map_err(|source| ReproductionError { id, source })?;
        // Most children take every gene from one parent (the populations
        // converge in structure), and then differ from it in weights only.
        if like_first {
            births.reweighted.push((id, p1));
        } else if b.genome.same_structure(&genome) {
            births.reweighted.push((id, p2));
        }
        births.push(id, genome, [Some(a.species), Some(b.species)]);
        Ok(())
    }

    /// Step 2: each species' asexual offspring, species in table order,
    /// each parent by the species roulette.
    fn asexual_offspring(
        &self,
        rng: &mut RunRng,
        births: &mut Births,
    ) -> Result<(), ReproductionError> {
        for (k, s) in self.species.iter().enumerate() {
            let (_, asexual, _) = offspring_counts(s.target, s.members.len(), self.cfg);
            for _ in 0..asexual {
                let parent = self.species_roulette(rng, k);
                self.mutant(rng, births, parent)?;
            }
        }
        Ok(())
    }

    /// Step 3: each species' sexual offspring. With probability
    /// `interspecies` the second parent comes from the whole population;
    /// a species of one or two members mates them without a draw; a child
    /// whose parents are the same genome is a mutant instead.
    fn sexual_offspring(
        &self,
        rng: &mut RunRng,
        births: &mut Births,
    ) -> Result<(), ReproductionError> {
        for (k, s) in self.species.iter().enumerate() {
            let (_, _, sexual) = offspring_counts(s.target, s.members.len(), self.cfg);
            for _ in 0..sexual {
                let (p1, p2) = if rng.uniform() < self.cfg.interspecies {
                    let p1 = if s.members.len() == 1 {
                        s.members[0]
                    } else {
                        self.species_roulette(rng, k)
                    };
                    (
                        p1,
                        self.second(rng, p1, |rng| self.population_roulette(rng)),
                    )
                } else {
                    match s.members.len() {
                        1 => (s.members[0], s.members[0]),
                        2 => (s.members[0], s.members[1]),
                        _ => {
                            let p1 = self.species_roulette(rng, k);
                            (
                                p1,
                                self.second(rng, p1, |rng| self.species_roulette(rng, k)),
                            )
                        }
                    }
                };
                if p1 == p2 {
                    self.mutant(rng, births, p1)?;
                } else {
                    self.child(rng, births, p1, p2)?;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `rank` (on `descending` keys and the place) is the stable sort by
    /// `b.total_cmp(a)` then age: members drawn from a few fitness values
    /// (many ties), both zeros, NaNs of both signs, infinities, subnormals.
    #[test]
    fn integer_keys_sort_members_as_the_stable_float_sort_does() {
        let mut rng = RunRng::new(12);
        let values = [
            0.0,
            -0.0,
            f64::NAN,
            -f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE / 4.0,
            -f64::MIN_POSITIVE / 4.0,
            1e-7,
            0.5,
            0.5f64.next_up(),
            -3.0,
        ];
        for n in [0, 1, 2, 5, 20, 40, 300] {
            for _ in 0..50 {
                let members: Vec<(f64, u32, u64)> = (0..n as u64)
                    .map(|id| {
                        let f = if rng.uniform() < 0.7 {
                            values[rng.below(values.len())]
                        } else {
                            rng.uniform()
                        };
                        (f, rng.below(3) as u32, 1000 + id)
                    })
                    .collect();
                let mut want = members.clone();
                want.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
                let mut keyed = vec![(0, 0, 0, 0)];
                rank(&mut keyed, members.iter().copied());
                let got: Vec<u64> = keyed.iter().map(|k| k.3).collect();
                let want: Vec<u64> = want.iter().map(|m| m.2).collect();
                assert_eq!(got, want, "{members:?}");
            }
        }
    }

    #[test]
    fn elite_asexual_and_sexual_counts_for_t_1_to_13() {
        let cfg = NeatConfig::default();
        let want = [
            (0, 1, 0),
            (1, 1, 0),
            (1, 1, 1),
            (1, 2, 1),
            (1, 2, 2),
            (1, 2, 3),
            (1, 3, 3),
            (1, 4, 3),
            (1, 4, 4),
            (2, 4, 4),
            (2, 4, 5),
            (2, 5, 5),
            (2, 6, 5),
        ];
        for (t, &w) in (1..=13).zip(&want) {
            let c = offspring_counts(t, 100, &cfg);
            assert_eq!(c, w, "T = {t}");
            assert_eq!(c.0 + c.1 + c.2, t, "the project's row: E + A + S = T");
        }
        // E is capped by the member count.
        assert_eq!(offspring_counts(13, 1, &cfg), (1, 6, 6));
        assert_eq!(offspring_counts(0, 5, &cfg), (0, 0, 0));
    }

    #[test]
    fn largest_remainder_targets_sum_to_n() {
        assert_eq!(apportion(&[1.0, 1.0, 1.0], 10), vec![4, 3, 3]);
        assert_eq!(apportion(&[0.5, 0.25, 0.25], 300), vec![150, 75, 75]);
        assert_eq!(apportion(&[1.0, 0.001], 300), vec![300, 0]);
        let w: Vec<f64> = (1..=49).map(|k| (k as f64).sqrt()).collect();
        assert_eq!(apportion(&w, 500).iter().sum::<usize>(), 500);
    }

    fn population_with_species(count: usize) -> Population {
        let cfg = NeatConfig::default();
        let mut rng = RunRng::new(1);
        let mut p = Population::initial(
            &mut rng,
            &NeatConfig {
                population: 60,
                ..cfg
            },
            Domain::DualTask,
            Method::OneModule,
        );
        p.species = (0..count as u64)
            .map(|k| Species::founded(k, k % 60))
            .collect();
        p.complexity = 10.0;
        p.complexity_ref = 10.0;
        p
    }

    /// `rebuild_list` answers as the map of individuals by id it replaced:
    /// species in table order, members in member order, the later of two
    /// individuals with one id, nothing for a member named twice or not
    /// in the list, the rest dropped. Ids old and new, as populations hold.
    #[test]
    fn rebuild_list_answers_as_a_map_by_id_does() {
        let mut rng = RunRng::new(3);
        for case in 0..200 {
            let mut p = population_with_species(1);
            let newest = 10_000 + rng.below(5_000) as u64;
            for (k, x) in p.individuals.iter_mut().enumerate() {
                x.id = match rng.below(8) {
                    0 => rng.below(newest as usize) as u64,
                    _ => newest - rng.below(150) as u64,
                };
                x.age = k as u32; // tells two individuals of one id apart
            }
            let ids: Vec<u64> = p.individuals.iter().map(|x| x.id).collect();
            p.species = (0..1 + rng.below(8) as u64)
                .map(|sid| Species {
                    members: (0..rng.below(20))
                        .map(|_| match rng.below(6) {
                            0 => newest + 1 + rng.below(50) as u64, // in no list
                            _ => ids[rng.below(ids.len())],
                        })
                        .collect(),
                    ..Species::founded(sid, 0)
                })
                .collect();
            let mut by_id: HashMap<u64, (u64, u32)> = p
                .individuals
                .iter()
                .map(|x| (x.id, (x.id, x.age)))
                .collect();
            let want: Vec<(u64, u32)> = p
                .species
                .iter()
                .flat_map(|s| s.members.iter())
                .filter_map(|id| by_id.remove(id))
                .collect();
            p.rebuild_list();
            let got: Vec<(u64, u32)> = p.individuals.iter().map(|x| (x.id, x.age)).collect();
            assert_eq!(got, want, "case {case}");
        }
    }

    #[test]
    fn threshold_delta_rules() {
        let cfg = NeatConfig::default();
        // Too few species: a new phase starts with delta = -max(0.1, 1% of 8) = -0.1.
        let mut p = population_with_species(10);
        p.adjust_threshold(&cfg);
        assert!(p.adjusting);
        assert_eq!(p.delta, -0.1);
        assert_eq!(p.threshold, 8.0 - 0.1);
        // Still too few while running: a negative delta grows by 1.05.
        p.species = (0..10u64).map(|k| Species::founded(k, k)).collect();
        p.adjust_threshold(&cfg);
        assert_eq!(p.delta, -0.1 * 1.05);
        // Overshoot: too many while delta is negative reverses it (x -0.5).
        p.species = (0..60u64).map(|k| Species::founded(k, k)).collect();
        let before = p.threshold;
        p.adjust_threshold(&cfg);
        assert_eq!(p.delta, -0.1 * 1.05 * -0.5);
        assert_eq!(p.threshold, before + p.delta);
        // In range: the phase ends, delta keeps its value.
        p.species = (0..49u64).map(|k| Species::founded(k, k)).collect();
        let (t, d) = (p.threshold, p.delta);
        p.adjust_threshold(&cfg);
        assert!(!p.adjusting);
        assert_eq!((p.threshold, p.delta), (t, d));
        // Too many from a fresh phase: delta = +max(0.1, 1% of threshold).
        let mut q = population_with_species(60);
        q.threshold = 20.0;
        q.adjust_threshold(&cfg);
        assert_eq!(q.delta, 0.2);
        assert_eq!(q.threshold, 20.2);
        // The threshold never goes below 0.01.
        let mut r = population_with_species(1);
        r.threshold = 0.05;
        r.adjust_threshold(&cfg);
        assert_eq!(r.threshold, 0.01);
    }
}
