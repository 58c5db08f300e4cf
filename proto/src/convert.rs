//! The one place where the evaluation core's types (`common`) and wire messages turn into each other.
//!
//! Every conversion that reads the wire checks what it reads: an enum value
//! that names nothing is a [`BadEnum`] naming its field, and a genome is
//! held to the same [`GenomeLimits`] and structure checks as genome JSON.

use common::evaluate::Evaluation as CoreEvaluation;
use common::genome::{self, Genome as CoreGenome, GenomeError, GenomeLimits};
use common::{Domain, Method, ProfileKind};

use crate::v1;

impl From<Domain> for v1::Domain {
    fn from(d: Domain) -> Self {
        match d {
            Domain::TeamPatrol => v1::Domain::TeamPatrol,
            Domain::LonePatrol => v1::Domain::LonePatrol,
            Domain::DualTask => v1::Domain::DualTask,
            Domain::TwoRooms => v1::Domain::TwoRooms,
        }
    }
}

/// A wire enum value that names nothing (unspecified or unknown).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {value} is not a valid {what}")]
pub struct BadEnum {
    /// The field's name.
    pub field: &'static str,
    /// The raw value.
    pub value: i32,
    /// "domain", "method", ...
    pub what: &'static str,
}

/// Reads a wire domain.
pub fn domain_from_wire(value: i32, field: &'static str) -> Result<Domain, BadEnum> {
    match v1::Domain::try_from(value) {
        Ok(v1::Domain::TeamPatrol) => Ok(Domain::TeamPatrol),
        Ok(v1::Domain::LonePatrol) => Ok(Domain::LonePatrol),
        Ok(v1::Domain::DualTask) => Ok(Domain::DualTask),
        Ok(v1::Domain::TwoRooms) => Ok(Domain::TwoRooms),
        _ => Err(BadEnum {
            field,
            value,
            what: "domain",
        }),
    }
}

impl From<Method> for v1::Method {
    fn from(m: Method) -> Self {
        match m {
            Method::OneModule => v1::Method::Method1m,
            Method::Spg => v1::Method::Spg,
            Method::Mt => v1::Method::Mt,
            Method::TwoModules => v1::Method::Method2m,
            Method::ThreeModules => v1::Method::Method3m,
            Method::MmP => v1::Method::Mmp,
            Method::MmR => v1::Method::Mmr,
            Method::MmD => v1::Method::Mmd,
        }
    }
}

/// Reads a wire method.
pub fn method_from_wire(value: i32, field: &'static str) -> Result<Method, BadEnum> {
    match v1::Method::try_from(value) {
        Ok(v1::Method::Method1m) => Ok(Method::OneModule),
        Ok(v1::Method::Spg) => Ok(Method::Spg),
        Ok(v1::Method::Mt) => Ok(Method::Mt),
        Ok(v1::Method::Method2m) => Ok(Method::TwoModules),
        Ok(v1::Method::Method3m) => Ok(Method::ThreeModules),
        Ok(v1::Method::Mmp) => Ok(Method::MmP),
        Ok(v1::Method::Mmr) => Ok(Method::MmR),
        Ok(v1::Method::Mmd) => Ok(Method::MmD),
        _ => Err(BadEnum {
            field,
            value,
            what: "method",
        }),
    }
}

impl From<ProfileKind> for v1::Profile {
    fn from(p: ProfileKind) -> Self {
        match p {
            ProfileKind::Corrected => v1::Profile::Corrected,
            ProfileKind::Original => v1::Profile::Original,
        }
    }
}

/// Reads a wire profile.
pub fn profile_from_wire(value: i32, field: &'static str) -> Result<ProfileKind, BadEnum> {
    match v1::Profile::try_from(value) {
        Ok(v1::Profile::Corrected) => Ok(ProfileKind::Corrected),
        Ok(v1::Profile::Original) => Ok(ProfileKind::Original),
        _ => Err(BadEnum {
            field,
            value,
            what: "profile",
        }),
    }
}

/// The compact wire form of a genome.
pub fn genome_to_wire(g: &CoreGenome) -> v1::Genome {
    v1::Genome {
        neurons: g.neurons().iter().map(neuron_to_wire).collect(),
        links: g.links().iter().map(link_to_wire).collect(),
    }
}

/// One neuron's wire form.
pub(crate) fn neuron_to_wire(n: &genome::Neuron) -> v1::Neuron {
    use genome::{Activation as A, InputName as I, NeuronKind as K};
    v1::Neuron {
        id: n.id,
        kind: match n.kind {
            K::Bias => v1::NeuronKind::Bias,
            K::Input => v1::NeuronKind::Input,
            K::Output => v1::NeuronKind::Output,
            K::Hidden => v1::NeuronKind::Hidden,
        } as i32,
        activation: match n.activation {
            None => v1::Activation::Unspecified,
            Some(A::BipolarSigmoid) => v1::Activation::BipolarSigmoid,
            Some(A::Gaussian) => v1::Activation::Gaussian,
            Some(A::Abs) => v1::Activation::Abs,
            Some(A::Sine) => v1::Activation::Sine,
        } as i32,
        input: match n.input {
            None => v1::InputName::Unspecified,
            Some(I::X1) => v1::InputName::X1,
            Some(I::Y1) => v1::InputName::Y1,
            Some(I::X2) => v1::InputName::X2,
            Some(I::Y2) => v1::InputName::Y2,
            Some(I::Z) => v1::InputName::Z,
            Some(I::S) => v1::InputName::S,
        } as i32,
    }
}

/// One link's wire form.
pub(crate) fn link_to_wire(l: &genome::Link) -> v1::Link {
    v1::Link {
        innovation: l.innovation,
        source: l.source,
        target: l.target,
        weight: l.weight,
        enabled: l.enabled,
    }
}

/// Reads a wire genome for a method, checking everything genome JSON is checked for.
pub fn genome_from_wire(
    w: &v1::Genome,
    method: Method,
    limits: &GenomeLimits,
) -> Result<CoreGenome, GenomeError> {
    use genome::{Activation as A, InputName as I, NeuronKind as K};
    limits.check(w.neurons.len(), w.links.len())?;
    let mut neurons = Vec::with_capacity(w.neurons.len());
    for n in &w.neurons {
        let bad = |problem: &str| GenomeError::BadNeuron {
            id: n.id,
            problem: problem.to_string(),
        };
        let kind = match v1::NeuronKind::try_from(n.kind) {
            Ok(v1::NeuronKind::Bias) => K::Bias,
            Ok(v1::NeuronKind::Input) => K::Input,
            Ok(v1::NeuronKind::Output) => K::Output,
            Ok(v1::NeuronKind::Hidden) => K::Hidden,
            _ => return Err(bad("kind is not bias, input, output or hidden")),
        };
        let activation = match v1::Activation::try_from(n.activation) {
            Ok(v1::Activation::Unspecified) => None,
            Ok(v1::Activation::BipolarSigmoid) => Some(A::BipolarSigmoid),
            Ok(v1::Activation::Gaussian) => Some(A::Gaussian),
            Ok(v1::Activation::Abs) => Some(A::Abs),
            Ok(v1::Activation::Sine) => Some(A::Sine),
            Err(_) => return Err(bad("unknown activation function")),
        };
        let input = match v1::InputName::try_from(n.input) {
            Ok(v1::InputName::Unspecified) => None,
            Ok(v1::InputName::X1) => Some(I::X1),
            Ok(v1::InputName::Y1) => Some(I::Y1),
            Ok(v1::InputName::X2) => Some(I::X2),
            Ok(v1::InputName::Y2) => Some(I::Y2),
            Ok(v1::InputName::Z) => Some(I::Z),
            Ok(v1::InputName::S) => Some(I::S),
            Err(_) => return Err(bad("unknown input name")),
        };
        neurons.push(genome::Neuron {
            id: n.id,
            kind,
            activation,
            input,
        });
    }
    let links = w
        .links
        .iter()
        .map(|l| genome::Link {
            innovation: l.innovation,
            source: l.source,
            target: l.target,
            weight: l.weight,
            enabled: l.enabled,
        })
        .collect();
    CoreGenome::new(neurons, links, method.has_preference(), limits)
}

/// The wire form of an evaluation (without per-environment detail).
pub fn evaluation_to_wire(e: &CoreEvaluation) -> v1::Evaluation {
    v1::Evaluation {
        fitness: e.fitness,
        per_env: e.per_env.clone(),
        brain_steps: e
            .brain_steps
            .iter()
            .map(|s| v1::BrainSteps { steps: s.clone() })
            .collect(),
        collisions: e.collisions,
        robot_steps: e.robot_steps,
    }
}
