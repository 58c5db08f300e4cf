//! A genome's networks as data for drawing: the CPPN graph, each robot's decoded substrate brains on their coordinates, and an episode's neuron activations step by step.
//!
//! Nothing here changes evaluation: [`trace`] runs the same decode and the
//! same episode as [`crate::evaluate::evaluate`] (its fitness is the same
//! bits, tested), with each robot's mind wrapped in an agent that copies
//! the acting brain's neuron values after every step.

use serde::Serialize;

use crate::brain::Brain;
use crate::domain::{Agent, Body, EnvOutcome, Mind};
use crate::evaluate::{EvalError, Evaluation, build_minds, simulate, summarise};
use crate::genome::{Activation, Genome, NeuronKind, Role};
use crate::names::{Domain, Method, ProfileKind};
use crate::profile::{Corrected, Original, Profile, Scalar};
use crate::substrate::Layout;

/// One CPPN neuron as drawn.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CppnNode {
    /// Its id.
    pub id: u32,
    /// Bias, input, output or hidden.
    pub kind: NeuronKind,
    /// Its activation function (None for the bias and inputs).
    pub activation: Option<Activation>,
    /// `bias`, the input's name, `W0`/`B0`/`P0` for module 0's outputs, or
    /// the hidden neuron's function.
    pub label: String,
    /// Its layer: 0 for the bias and inputs, the outputs on the top layer,
    /// a hidden neuron one above its deepest source (back edges left out,
    /// as the query leaves them out).
    pub layer: u32,
}

/// One CPPN link.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CppnLink {
    /// Source neuron id.
    pub source: u32,
    /// Target neuron id.
    pub target: u32,
    /// Weight.
    pub weight: f64,
    /// Whether evaluation uses it.
    pub enabled: bool,
}

/// The CPPN as a graph.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CppnView {
    /// Every neuron, in id order.
    pub nodes: Vec<CppnNode>,
    /// Every link, in innovation order.
    pub links: Vec<CppnLink>,
}

/// What a substrate neuron is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SubstrateRole {
    /// A rangefinder, the signal or a pie slice.
    Input,
    /// A hidden neuron.
    Hidden,
    /// Left, forward or right.
    Output,
    /// The preference neuron.
    Preference,
}

/// One substrate neuron as drawn.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubstrateNeuron {
    /// Substrate x.
    pub x: f64,
    /// Substrate y.
    pub y: f64,
    /// What it is.
    pub role: SubstrateRole,
    /// `r0`..: rangefinders; `signal`; `pie0`..; `h0`..; `left`,
    /// `forward`, `right`; `pref`.
    pub label: String,
    /// Its bias (None for inputs).
    pub bias: Option<f64>,
}

/// One substrate link.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubstrateLink {
    /// Index of the source in [`BrainView::neurons`].
    pub source: usize,
    /// Index of the target.
    pub target: usize,
    /// Weight.
    pub weight: f64,
}

/// One decoded brain on its substrate. Neurons are in the order inputs,
/// hidden, outputs, preference: the order of [`RobotStep::values`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BrainView {
    /// Every neuron.
    pub neurons: Vec<SubstrateNeuron>,
    /// Every expressed link, by target then source.
    pub links: Vec<SubstrateLink>,
}

/// A genome's networks: the CPPN and, per robot, its brains.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NetworkView {
    /// The CPPN.
    pub cppn: CppnView,
    /// Per robot (team patrol's robots differ in the z input), its brains.
    pub robots: Vec<Vec<BrainView>>,
}

/// One robot in one step of a traced episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobotStep {
    /// The brain that acted.
    pub brain: u32,
    /// That brain's neuron values after the step, in [`BrainView`] order
    /// (inputs as sensed, then hidden, outputs, preference).
    pub values: Vec<f64>,
    /// Every brain's preference output (preference methods), else empty.
    pub preferences: Vec<f64>,
}

/// A traced episode: the evaluation, with per environment, per step, per
/// robot the activations.
#[derive(Debug, Clone)]
pub struct Trace {
    /// The evaluation (trajectories recorded).
    pub evaluation: Evaluation,
    /// Per environment, per step, per robot.
    pub steps: Vec<Vec<Vec<RobotStep>>>,
}

fn cppn_view(genome: &Genome) -> CppnView {
    let k = genome.module_width();
    let whole = genome.modules();
    let mut out_pos = 0;
    let mut nodes: Vec<CppnNode> = genome
        .neurons()
        .iter()
        .map(|n| {
            let label = match n.kind {
                NeuronKind::Bias => "bias".to_string(),
                NeuronKind::Input => n.input.map_or("input".into(), |i| i.to_string()),
                NeuronKind::Output => {
                    let pos = out_pos;
                    out_pos += 1;
                    let role = match Role::at(pos % k) {
                        Role::Weight => "W",
                        Role::Bias => "B",
                        Role::Preference => "P",
                    };
                    if pos / k < whole {
                        format!("{role}{}", pos / k)
                    } else {
                        format!("{role}-")
                    }
                }
                NeuronKind::Hidden => match n.activation {
                    Some(Activation::BipolarSigmoid) => "sigmoid",
                    Some(Activation::Gaussian) => "gauss",
                    Some(Activation::Abs) => "abs",
                    Some(Activation::Sine) => "sine",
                    None => "hidden",
                }
                .to_string(),
            };
            CppnNode {
                id: n.id,
                kind: n.kind,
                activation: n.activation,
                label,
                layer: 0,
            }
        })
        .collect();
    // Layers: longest path from the inputs over the links a query follows
    // (depth-first from each neuron; a source on the stack is a back edge).
    let index = |id: u32| genome.neurons().binary_search_by_key(&id, |n| n.id).ok();
    let mut incoming: Vec<Vec<usize>> = vec![Vec::new(); nodes.len()];
    for l in genome.links().iter().filter(|l| l.enabled) {
        if let (Some(s), Some(t)) = (index(l.source), index(l.target)) {
            incoming[t].push(s);
        }
    }
    const UNSET: u32 = u32::MAX;
    let mut depth = vec![UNSET; nodes.len()];
    let mut on_stack = vec![false; nodes.len()];
    for start in 0..nodes.len() {
        // An explicit stack: a hostile genome may be deep.
        let mut stack = vec![(start, 0usize)];
        while let Some(&mut (v, ref mut next)) = stack.last_mut() {
            if depth[v] != UNSET {
                stack.pop();
                continue;
            }
            on_stack[v] = true;
            if let Some(&s) = incoming[v].get(*next) {
                *next += 1;
                if depth[s] == UNSET && !on_stack[s] {
                    stack.push((s, 0));
                }
                continue;
            }
            let d = incoming[v]
                .iter()
                .filter(|&&s| depth[s] != UNSET)
                .map(|&s| depth[s] + 1)
                .max()
                .unwrap_or(0);
            depth[v] = if matches!(nodes[v].kind, NeuronKind::Bias | NeuronKind::Input) {
                0
            } else {
                d.max(1)
            };
            on_stack[v] = false;
            stack.pop();
        }
    }
    let top = nodes
        .iter()
        .zip(&depth)
        .filter(|(n, _)| n.kind == NeuronKind::Hidden)
        .map(|(_, &d)| d + 1)
        .max()
        .unwrap_or(1);
    for (n, d) in nodes.iter_mut().zip(depth) {
        n.layer = if n.kind == NeuronKind::Output { top } else { d };
    }
    CppnView {
        nodes,
        links: genome
            .links()
            .iter()
            .map(|l| CppnLink {
                source: l.source,
                target: l.target,
                weight: l.weight,
                enabled: l.enabled,
            })
            .collect(),
    }
}

fn input_labels(domain: Domain, n_in: usize) -> Vec<String> {
    let rangefinders = if domain.is_patrol() {
        crate::substrate::PATROL_RANGEFINDERS
    } else {
        crate::substrate::MAZE_RANGEFINDERS
    };
    (0..n_in)
        .map(|i| {
            if i < rangefinders {
                format!("r{i}")
            } else if domain.is_patrol() {
                "signal".to_string()
            } else {
                format!("pie{}", i - rangefinders)
            }
        })
        .collect()
}

fn brain_view<N: Scalar>(layout: &Layout<N>, brain: &Brain<N>, domain: Domain) -> BrainView {
    let n_in = brain.input_count();
    let mut neurons = Vec::with_capacity(n_in + brain.target_count());
    for ((x, y), label) in layout.inputs.iter().zip(input_labels(domain, n_in)) {
        neurons.push((x.to_f64(), y.to_f64(), SubstrateRole::Input, label));
    }
    for (i, (x, y)) in layout.hidden.iter().enumerate() {
        neurons.push((
            x.to_f64(),
            y.to_f64(),
            SubstrateRole::Hidden,
            format!("h{i}"),
        ));
    }
    for ((x, y), label) in layout.outputs.iter().zip(["left", "forward", "right"]) {
        neurons.push((x.to_f64(), y.to_f64(), SubstrateRole::Output, label.into()));
    }
    if let Some((x, y)) = layout.preference {
        neurons.push((
            x.to_f64(),
            y.to_f64(),
            SubstrateRole::Preference,
            "pref".into(),
        ));
    }
    let mut links = Vec::with_capacity(brain.links());
    let mut biases = vec![None; neurons.len()];
    for t in 0..brain.target_count() {
        let (ins, bias) = brain.target_links(t);
        biases[n_in + t] = Some(bias.to_f64());
        links.extend(ins.into_iter().map(|(s, w)| SubstrateLink {
            source: s,
            target: n_in + t,
            weight: w.to_f64(),
        }));
    }
    BrainView {
        neurons: neurons
            .into_iter()
            .zip(biases)
            .map(|((x, y, role, label), bias)| SubstrateNeuron {
                x,
                y,
                role,
                label,
                bias,
            })
            .collect(),
        links,
    }
}

/// A mind that copies its acting brain's values after every step.
struct Tracing<N> {
    mind: Mind<N>,
    preference: bool,
    /// Per environment (a reset starts one), per step.
    envs: Vec<Vec<RobotStep>>,
}

impl<N: Scalar> Agent<N> for Tracing<N> {
    fn reset(&mut self) {
        self.mind.reset();
        self.envs.push(Vec::new());
    }

    fn inputs_mut(&mut self) -> &mut [N] {
        self.mind.inputs_mut()
    }

    fn inputs(&self) -> &[N] {
        self.mind.inputs()
    }

    fn think(&mut self, task_brain: usize, body: &Body) -> usize {
        let acting = self.mind.think(task_brain, body);
        let b = &self.mind.brains[acting];
        let mut values: Vec<f64> = self.mind.inputs.iter().map(|v| v.to_f64()).collect();
        values.extend(b.hidden().iter().map(|v| v.to_f64()));
        let outs = b.target_count() - b.hidden_count();
        values.extend((0..outs).map(|k| b.value(k).to_f64()));
        let preferences = if self.preference {
            self.mind
                .brains
                .iter()
                .map(|b| b.preference().to_f64())
                .collect()
        } else {
            Vec::new()
        };
        if let Some(env) = self.envs.last_mut() {
            env.push(RobotStep {
                brain: acting as u32,
                values,
                preferences,
            });
        }
        acting
    }

    fn value(&self, m: usize, k: usize) -> N {
        self.mind.value(m, k)
    }

    fn brain_steps(&self) -> &[u64] {
        self.mind.brain_steps()
    }
}

fn trace_with<P: Profile>(genome: &Genome, domain: Domain, method: Method) -> (NetworkView, Trace) {
    let layout = Layout::new::<P>(domain, method);
    let minds = build_minds::<P>(genome, domain, method);
    let network = NetworkView {
        cppn: cppn_view(genome),
        robots: minds
            .iter()
            .map(|m| {
                m.brains
                    .iter()
                    .map(|b| brain_view(&layout, b, domain))
                    .collect()
            })
            .collect(),
    };
    let mut agents: Vec<Tracing<P::Net>> = minds
        .into_iter()
        .map(|mind| Tracing {
            mind,
            preference: method.has_preference(),
            envs: Vec::new(),
        })
        .collect();
    let envs: Vec<EnvOutcome> = simulate::<P, _>(&mut agents, domain, method, true);
    let steps = (0..envs.len())
        .map(|e| {
            let n = agents
                .iter()
                .map(|a| a.envs.get(e).map_or(0, Vec::len))
                .min()
                .unwrap_or(0);
            (0..n)
                .map(|t| agents.iter().map(|a| a.envs[e][t].clone()).collect())
                .collect()
        })
        .collect();
    (
        network,
        Trace {
            evaluation: summarise(envs),
            steps,
        },
    )
}

/// A genome's networks, and its episode traced step by step.
pub fn trace(
    genome: &Genome,
    domain: Domain,
    method: Method,
    profile: ProfileKind,
) -> Result<(NetworkView, Trace), EvalError> {
    genome.validate_for(domain, method)?;
    Ok(match profile {
        ProfileKind::Corrected => trace_with::<Corrected>(genome, domain, method),
        ProfileKind::Original => trace_with::<Original>(genome, domain, method),
    })
}
