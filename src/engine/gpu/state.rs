//! The kernel's state vector, defined once: the order and length of its blocks ([`BLOCKS`]),
//! from which the host converts states to and from words ([`kernel_state`], [`from_words`]) and
//! [`wgsl`] generates the shader's offsets (`STATE_Q` … `STATE_LEN`) and the accessors that move
//! the state between a buffer and the invocation's private arrays (`load_state`, `store_state`;
//! [`wgsl_row_accessors`] for the probes' rows). Neither the WGSL nor the host spells an offset.
//!
//! The order is the CPU integrator's `State::flatten` (q, v, η, η̇, ξ, ξ̇, reaction) without
//! the layers' horizontal positions ξ: no output reads them (velocities, amplitudes and forces do
//! not depend on them), so the kernel neither integrates, loads nor stores them.
//!
//! The lowest module of `engine::gpu` beside `error`: it reads the model only.

use crate::model::body::BodyState;
use crate::model::feed::FeedState;
use crate::model::State;
use std::fmt::Write;

/// One block of the state vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Block {
    /// The body's positions q (x, y, α, φ, f1, f2: `model::body::X` …).
    Q,
    /// The body's velocities v.
    V,
    /// Every layer's vertical position η (layer (j, k) at k·n_l + j).
    Eta,
    /// Every layer's vertical velocity η̇.
    EtaDot,
    /// Every layer's horizontal velocity ξ̇.
    XiDot,
    /// The feed's reaction on (x, y, α) over the last implicit step (`FeedState::reaction`).
    Reaction,
}

/// The blocks in state order.
pub const BLOCKS: [Block; 6] = [
    Block::Q,
    Block::V,
    Block::Eta,
    Block::EtaDot,
    Block::XiDot,
    Block::Reaction,
];

/// Reals of the body's q (and of its v).
const BODY_WORDS: usize = 6;
/// Reals of the feed's reaction.
const REACTION_WORDS: usize = 3;

impl Block {
    /// Reals of this block for `layers_total` feed layers.
    pub fn len(self, layers_total: usize) -> usize {
        match self {
            Block::Q | Block::V => BODY_WORDS,
            Block::Eta | Block::EtaDot | Block::XiDot => layers_total,
            Block::Reaction => REACTION_WORDS,
        }
    }

    /// The block's first word.
    pub fn offset(self, layers_total: usize) -> usize {
        BLOCKS
            .iter()
            .take_while(|&&b| b != self)
            .map(|b| b.len(layers_total))
            .sum()
    }

    /// Name of the WGSL constant holding [`Block::offset`].
    pub fn wgsl_offset(self) -> &'static str {
        match self {
            Block::Q => "STATE_Q",
            Block::V => "STATE_V",
            Block::Eta => "STATE_ETA",
            Block::EtaDot => "STATE_ETA_DOT",
            Block::XiDot => "STATE_XI_DOT",
            Block::Reaction => "STATE_REACTION",
        }
    }

    /// The kernel's private array that holds the block during a dispatch.
    pub fn wgsl_private(self) -> &'static str {
        match self {
            Block::Q => "q",
            Block::V => "v",
            Block::Eta => "eta",
            Block::EtaDot => "eta_dot",
            Block::XiDot => "xi_dot",
            Block::Reaction => "reaction",
        }
    }

    /// The loop bound of the block in WGSL (a literal or a constant the unroll pass knows).
    fn wgsl_len(self) -> &'static str {
        match self {
            Block::Q | Block::V => "6u",
            Block::Eta | Block::EtaDot | Block::XiDot => "LAYERS_TOTAL",
            Block::Reaction => "3u",
        }
    }

    /// The block's reals in a CPU state.
    pub fn of(self, s: &State) -> &[f64] {
        match self {
            Block::Q => &s.body.q,
            Block::V => &s.body.v,
            Block::Eta => &s.feed.eta,
            Block::EtaDot => &s.feed.eta_dot,
            Block::XiDot => &s.feed.xi_dot,
            Block::Reaction => &s.feed.reaction,
        }
    }

    fn of_mut(self, s: &mut State) -> &mut [f64] {
        match self {
            Block::Q => &mut s.body.q,
            Block::V => &mut s.body.v,
            Block::Eta => &mut s.feed.eta,
            Block::EtaDot => &mut s.feed.eta_dot,
            Block::XiDot => &mut s.feed.xi_dot,
            Block::Reaction => &mut s.feed.reaction,
        }
    }
}

/// Number of reals per instance in the state array (15 + 3 · layers).
pub fn state_len(layers_total: usize) -> usize {
    BLOCKS.iter().map(|b| b.len(layers_total)).sum()
}

/// A state as the kernel holds it ([`state_len`] reals in [`BLOCKS`] order).
pub fn kernel_state(s: &State) -> Vec<f64> {
    let mut y = Vec::with_capacity(state_len(s.feed.eta.len()));
    for b in BLOCKS {
        y.extend_from_slice(b.of(s));
    }
    y
}

/// The state whose word `e` is `word(e)` ([`kernel_state`]'s inverse). ξ is not carried: it
/// comes back NaN, so that no one mistakes it for a position.
pub fn from_words(layers_total: usize, word: impl Fn(usize) -> f64) -> State {
    let mut s = State {
        body: BodyState::default(),
        feed: FeedState::at_rest(layers_total),
    };
    s.feed.xi = vec![f64::NAN; layers_total];
    for b in BLOCKS {
        let at = b.offset(layers_total);
        for (e, x) in b.of_mut(&mut s).iter_mut().enumerate() {
            *x = word(at + e);
        }
    }
    s
}

/// The WGSL of the state layout for `layers_total` layers: one offset constant per block and
/// `STATE_LEN`, then `load_state(idx)` and `store_state(idx)`, which move instance `idx` between
/// the structure-of-arrays `state` binding (word e of instance i at e · run.n_instances + i) and
/// the private arrays. Its loops are counted loops, unrolled with the kernel.
pub fn wgsl(layers_total: usize) -> String {
    let mut s = String::new();
    writeln!(
        s,
        "// The state's layout (engine::gpu::state::BLOCKS): q, v, η, η̇, ξ̇, reaction."
    )
    .unwrap();
    for b in BLOCKS {
        writeln!(
            s,
            "const {}: u32 = {}u;",
            b.wgsl_offset(),
            b.offset(layers_total)
        )
        .unwrap();
    }
    writeln!(s, "const STATE_LEN: u32 = {}u;", state_len(layers_total)).unwrap();
    s.push_str(&accessor(
        "/// Instance idx of the `state` binding into the private arrays.\nfn load_state(idx: u32) {\n    let n = run.n_instances;\n",
        |w, var| format!("{var} = state[({w}) * n + idx];"),
    ));
    s.push_str(&accessor(
        "/// The private arrays into instance idx of the `state` binding.\nfn store_state(idx: u32) {\n    let n = run.n_instances;\n",
        |w, var| format!("state[({w}) * n + idx] = {var};"),
    ));
    s
}

/// The probes' accessors (shaders/probe.wgsl): `load_state_row(base)` reads the private arrays
/// from `probe_in[base ..]`, `put_state(at)` writes them to result words `at ..` with `put`, both
/// in the state order.
pub fn wgsl_row_accessors() -> String {
    let mut s = accessor(
        "/// The private arrays from probe_in[base ..] (the state order).\nfn load_state_row(base: u32) {\n",
        |w, var| format!("{var} = probe_in[base + {w}];"),
    );
    s.push_str(&accessor(
        "/// The private arrays into result words at .. (the state order).\nfn put_state(at: u32) {\n",
        |w, var| format!("put(at + {w}, {var});"),
    ));
    s
}

/// A WGSL function of `head` (its doc comment, signature and first lines) with one counted
/// loop per block; `line(word, private)` is the loop's statement for word expression `word` and
/// private element `private`.
fn accessor(head: &str, line: impl Fn(&str, &str) -> String) -> String {
    let mut s = head.to_string();
    for b in BLOCKS {
        let word = format!("{} + e", b.wgsl_offset());
        let private = format!("{}[e]", b.wgsl_private());
        writeln!(
            s,
            "    for (var e = 0u; e < {}; e++) {{\n        {}\n    }}",
            b.wgsl_len(),
            line(&word, &private)
        )
        .unwrap();
    }
    s.push_str("}\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Conveyor, Params};

    #[test]
    fn the_blocks_tile_the_state_in_flatten_order_without_xi() {
        let c = Conveyor::new(&Params::default());
        let mut s = c.initial_state(140.0, 1.0);
        s.feed.eta[3] = 0.5;
        s.feed.xi[2] = 7.0;
        s.feed.xi_dot[19] = -2.0;
        s.feed.reaction = [1.0, 2.0, 3.0];
        let words = kernel_state(&s);
        assert_eq!(words.len(), state_len(20));
        assert_eq!(state_len(20), 75);
        // State::flatten with the ξ block cut out.
        let mut flat = s.flatten();
        flat.drain(12 + 2 * 20..12 + 3 * 20);
        assert_eq!(words, flat);
        let back = from_words(20, |e| words[e]);
        assert!(back.feed.xi.iter().all(|x| x.is_nan()), "ξ is not carried");
        let mut expected = s.clone();
        expected.feed.xi = back.feed.xi.clone();
        assert_eq!(back.body, expected.body);
        assert_eq!(back.feed.eta, expected.feed.eta);
        assert_eq!(back.feed.eta_dot, expected.feed.eta_dot);
        assert_eq!(back.feed.xi_dot, expected.feed.xi_dot);
        assert_eq!(back.feed.reaction, expected.feed.reaction);
    }

    #[test]
    fn the_wgsl_offsets_are_the_hosts() {
        let w = wgsl(20);
        for b in BLOCKS {
            let line = format!("const {}: u32 = {}u;", b.wgsl_offset(), b.offset(20));
            assert!(w.contains(&line), "{line}");
        }
        assert!(w.contains("const STATE_LEN: u32 = 75u;"));
        assert!(w.contains("fn load_state(idx: u32)") && w.contains("fn store_state(idx: u32)"));
    }
}
