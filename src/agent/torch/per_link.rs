//! The `per-link` actor's reading of a row (issue #26 §1; [`ActorShape::PerLink`]): one head
//! shared by every candidate out-link, so that one policy file scores the links of any
//! junction — the grid's four compass directions or a city's five-way junction alike.
//!
//! A row `[own, block_0, …, block_{w−1}]` becomes `w` link-head inputs `[own, block_k]` and one
//! RB-head input `[own, mean of the filled blocks]` ([`split`]); the heads' outputs are put
//! back as `[score_0, …, score_{w−1}, rb]` ([`join`]), the layout of the dense actor's output,
//! so the critics, the replay and the decoders see a `per-link` agent exactly as a dense one.
//! Paper §III-A's actor gives per CV four direction scores and an RB output; this is that
//! actor with its direction outputs computed by one head per candidate (a permutation-
//! equivariant "deep sets" reading, Zaheer et al. 2017).

use crate::agent::config::ActorShape;
use tch::{Kind, Tensor};

/// The sizes of a `per-link` row (`own`, `per_link`, `width`); `None` for a dense actor.
pub fn parts(shape: ActorShape) -> Option<(i64, i64, i64)> {
    match shape {
        ActorShape::Dense => None,
        ActorShape::PerLink {
            own,
            per_link,
            width,
        } => Some((own as i64, per_link as i64, width as i64)),
    }
}

/// `[n, own + w·per]` → (`[n·w, own + per]` link-head inputs, `[n, own + per]` RB-head inputs).
/// A block is filled when its first feature exceeds ½ (the encodings write 1 there); the RB
/// head sees the mean of the filled blocks (zeros if none is).
pub fn split(obs: &Tensor, (own, per, w): (i64, i64, i64)) -> (Tensor, Tensor) {
    let n = obs.size()[0];
    let head = obs.narrow(1, 0, own);
    let blocks = obs.narrow(1, own, w * per).reshape([n, w, per]);
    let link_in = Tensor::cat(
        &[
            head.unsqueeze(1).expand([n, w, own], false),
            blocks.shallow_clone(),
        ],
        2,
    )
    .reshape([n * w, own + per]);
    let filled = blocks.narrow(2, 0, 1).gt(0.5).to_kind(Kind::Float); // [n, w, 1]
    let count = filled.sum_dim_intlist(1, false, Kind::Float).clamp_min(1.0); // [n, 1]
    let mean = (&blocks * &filled).sum_dim_intlist(1, false, Kind::Float) / count; // [n, per]
    let rb_in = Tensor::cat(&[head, mean], 1);
    (link_in, rb_in)
}

/// (`[n·w, 1]` link scores, `[n, 1]` RB outputs) → `[n, w + 1]`.
pub fn join(link: &Tensor, rb: &Tensor, w: i64) -> Tensor {
    let n = rb.size()[0];
    Tensor::cat(&[link.reshape([n, w]), rb.reshape([n, 1])], 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_splits_into_one_input_per_block_and_an_rb_input_of_the_filled_blocks_mean() {
        // own = [9, 8]; blocks (per = 2): [1, 3], [0, 0] (empty), [1, 5].
        let row = [9.0f32, 8.0, 1.0, 3.0, 0.0, 0.0, 1.0, 5.0];
        let obs = Tensor::from_slice(&row).view([1, 8]);
        let (l, r) = split(&obs, (2, 2, 3));
        assert_eq!(l.size(), [3, 4]);
        let l: Vec<f32> = Vec::try_from(l.flatten(0, -1)).unwrap();
        assert_eq!(
            l,
            [9.0, 8.0, 1.0, 3.0, 9.0, 8.0, 0.0, 0.0, 9.0, 8.0, 1.0, 5.0]
        );
        let r: Vec<f32> = Vec::try_from(r.flatten(0, -1)).unwrap();
        assert_eq!(r, [9.0, 8.0, 1.0, 4.0]);
        let j = join(
            &Tensor::from_slice(&[1.0f32, 2.0, 3.0]).view([3, 1]),
            &Tensor::from_slice(&[7.0f32]).view([1, 1]),
            3,
        );
        let j: Vec<f32> = Vec::try_from(j.flatten(0, -1)).unwrap();
        assert_eq!(j, [1.0, 2.0, 3.0, 7.0]);
    }
}
