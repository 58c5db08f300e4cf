//! A substrate brain: flat arrays, links in summation order, two synchronous passes per step.
//!
//! `spec/evolution.md` section 2: every non-input neuron (hidden, the three
//! outputs, the optional preference neuron) computes
//! `sigmoid(acc + bias)` with `acc = acc + v_src * w` over its incoming
//! links in the order rangefinders, signal or pie slices, hidden neurons;
//! each step runs two synchronous passes (each pass reads the previous
//! pass's values); neuron values persist across steps and are cleared at
//! the start of each environment. Only inputs and hidden neurons are link
//! sources, so the state is `[inputs | hidden]` and outputs are written
//! apart. Activation allocates nothing.

use crate::profile::Scalar;

/// Substrate passes per step (`spec/evolution.md` section 2).
pub const PASSES_PER_STEP: usize = 2;

/// One decoded brain.
#[derive(Debug, Clone)]
pub struct Brain<N> {
    n_in: usize,
    n_hidden: usize,
    /// Per target (hidden, then outputs, then preference): bias.
    bias: Vec<N>,
    /// CSR offsets into `src`/`w`, one more than the targets.
    offsets: Vec<u32>,
    src: Vec<u16>,
    w: Vec<N>,
    /// `[inputs | hidden]`.
    state: Vec<N>,
    next_hidden: Vec<N>,
    /// left, forward, right, preference.
    out: [N; 4],
}

/// Builds a brain target by target, in the summation order.
#[derive(Debug)]
pub struct BrainBuilder<N> {
    brain: Brain<N>,
    targets: usize,
}

impl<N: Scalar> BrainBuilder<N> {
    /// A builder for `n_in` inputs, `n_hidden` hidden neurons, 3 outputs and
    /// an optional preference neuron.
    pub fn new(n_in: usize, n_hidden: usize, preference: bool) -> Self {
        let targets = n_hidden + 3 + usize::from(preference);
        BrainBuilder {
            brain: Brain {
                n_in,
                n_hidden,
                bias: Vec::with_capacity(targets),
                offsets: vec![0],
                src: Vec::new(),
                w: Vec::new(),
                state: vec![N::ZERO; n_in + n_hidden],
                next_hidden: vec![N::ZERO; n_hidden],
                out: [N::ZERO; 4],
            },
            targets,
        }
    }

    /// Adds the next target with its bias and links `(source, weight)`;
    /// sources index `[inputs | hidden]`.
    pub fn target(&mut self, bias: N, links: impl IntoIterator<Item = (usize, N)>) {
        let b = &mut self.brain;
        b.bias.push(bias);
        for (s, w) in links {
            debug_assert!(s < b.n_in + b.n_hidden);
            b.src.push(s as u16);
            b.w.push(w);
        }
        b.offsets.push(b.src.len() as u32);
    }

    /// The finished brain.
    pub fn finish(self) -> Brain<N> {
        assert_eq!(
            self.brain.bias.len(),
            self.targets,
            "every target needs its links"
        );
        self.brain
    }
}

impl<N: Scalar> Brain<N> {
    /// Clears every neuron value (start of an environment).
    pub fn reset(&mut self) {
        self.state.fill(N::ZERO);
        self.out = [N::ZERO; 4];
    }

    /// Sets the inputs and runs the two synchronous passes of one step.
    #[inline]
    pub fn activate(&mut self, inputs: &[N]) {
        let n_in = self.n_in;
        self.state[..n_in].copy_from_slice(&inputs[..n_in]);
        for _ in 0..PASSES_PER_STEP {
            for t in 0..self.bias.len() {
                let (a, b) = (self.offsets[t] as usize, self.offsets[t + 1] as usize);
                let mut acc = N::ZERO;
                for (&s, &w) in self.src[a..b].iter().zip(&self.w[a..b]) {
                    acc = acc + self.state[s as usize] * w;
                }
                let v = (acc + self.bias[t]).sigmoid();
                if t < self.n_hidden {
                    self.next_hidden[t] = v;
                } else {
                    self.out[t - self.n_hidden] = v;
                }
            }
            self.state[n_in..].copy_from_slice(&self.next_hidden);
        }
    }

    /// The action outputs [left, forward, right] after the last activation.
    #[inline]
    pub fn actions(&self) -> [N; 3] {
        [self.out[0], self.out[1], self.out[2]]
    }

    /// The preference output (0 for a brain without one).
    #[inline]
    pub fn preference(&self) -> N {
        self.out[3]
    }

    /// Output value k of [left, forward, right, preference].
    #[inline]
    pub fn value(&self, k: usize) -> N {
        self.out[k]
    }

    /// Number of substrate links.
    pub fn links(&self) -> usize {
        self.src.len()
    }

    /// The links into target t (hidden, outputs, preference) as (source, weight), and its bias.
    pub fn target_links(&self, t: usize) -> (Vec<(usize, N)>, N) {
        let (a, b) = (self.offsets[t] as usize, self.offsets[t + 1] as usize);
        (
            self.src[a..b]
                .iter()
                .zip(&self.w[a..b])
                .map(|(&s, &w)| (s as usize, w))
                .collect(),
            self.bias[t],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sig(x: f64) -> f64 {
        1.0 / (1.0 + (-4.9 * x).exp())
    }

    #[test]
    fn two_synchronous_passes_by_hand() {
        // 1 input, 1 hidden with a self-link, outputs fed by the hidden neuron.
        let mut b = BrainBuilder::<f64>::new(1, 1, false);
        b.target(0.1, [(0, 2.0), (1, -1.0)]);
        b.target(0.0, [(1, 1.5)]);
        b.target(-0.2, []);
        b.target(0.3, [(1, -0.5)]);
        let mut brain = b.finish();
        brain.activate(&[0.5]);
        // Pass 1 from h = 0; pass 2 from pass 1's h.
        let h1 = sig(0.5 * 2.0 + -0.0 + 0.1);
        let h2 = sig(0.5 * 2.0 + -h1 + 0.1);
        assert_eq!(
            brain.actions(),
            [sig(h1 * 1.5 + 0.0), sig(-0.2), sig(h1 * -0.5 + 0.3)]
        );
        // State carries over to the next step.
        brain.activate(&[0.5]);
        let h3 = sig(0.5 * 2.0 + -h2 + 0.1);
        assert_eq!(brain.actions()[0], sig(h3 * 1.5));
        brain.reset();
        brain.activate(&[0.5]);
        assert_eq!(brain.actions()[0], sig(h1 * 1.5));
    }
}
