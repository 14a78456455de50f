//! TD arithmetic shared by the learn step and the actors: Q-values of a forward pass
//! (dueling or plain), n-step discounts, and the |TD errors| that seed prioritised replay.

use super::DqnError;
use super::replay::Batch;
use crate::nn::{DuelingHead, Mlp, MlpWorkspace};

/// The Q-values of a forward pass: the raw outputs, or the dueling combination
/// written into `buf`.
pub(super) fn q_of<'a>(
    head: Option<DuelingHead>,
    ws: &'a MlpWorkspace,
    n: usize,
    buf: &'a mut Vec<f32>,
) -> Result<&'a [f32], DqnError> {
    match head {
        None => Ok(ws.output_slice()),
        Some(h) => {
            h.combine(ws.output_slice(), n, buf)?;
            Ok(buf)
        }
    }
}

/// gamma^h; gamma^1 is gamma itself, so one-step targets are bit-identical to plain DQN's.
pub(super) fn discount(gamma: f32, h: u8) -> f32 {
    if h == 1 {
        gamma
    } else {
        gamma.powi(i32::from(h))
    }
}

/// Sum of the taken actions' Q-values; writes each sample's |y - Q(s, a)| to `td_abs`.
pub(super) fn taken(
    q: &[f32],
    k: usize,
    actions: &[u8],
    targets: &[f32],
    td_abs: &mut Vec<f32>,
) -> f64 {
    td_abs.clear();
    let mut sum = 0.0f64;
    for ((c, &a), &y) in q.chunks_exact(k).zip(actions).zip(targets) {
        let v = c[usize::from(a)];
        td_abs.push((y - v).abs());
        sum += f64::from(v);
    }
    sum
}

/// The |TD errors| `|r + gamma^k (1 - done) max_a Q(s', a) - Q(s, a)|` of `batch`
/// under one network (`head` applied to its raw outputs under dueling): the initial
/// replay priorities an actor computes with its copy of the policy (Ape-X).
pub fn td_errors(
    net: &Mlp,
    head: Option<DuelingHead>,
    gamma: f32,
    batch: &Batch,
    ws: &mut MlpWorkspace,
    buf: &mut Vec<f32>,
    out: &mut Vec<f32>,
) -> Result<(), DqnError> {
    let n = batch.len();
    out.clear();
    if n == 0 {
        return Ok(());
    }
    let k = net.output_dim() - usize::from(head.is_some());
    net.forward(batch.next_obs(), n, ws)?;
    let q_next = q_of(head, ws, n, buf)?;
    for (((c, &r), &d), &h) in q_next
        .chunks_exact(k)
        .zip(batch.rewards())
        .zip(batch.dones())
        .zip(batch.horizons())
    {
        out.push(r + discount(gamma, h) * (1.0 - d) * c[argmax(c)]);
    }
    net.forward(batch.obs(), n, ws)?;
    let q = q_of(head, ws, n, buf)?;
    for ((y, c), &a) in out.iter_mut().zip(q.chunks_exact(k)).zip(batch.actions()) {
        let v = *c
            .get(usize::from(a))
            .ok_or(crate::nn::NnError::ActionOutOfRange {
                action: a,
                row: 0,
                outputs: k,
            })?;
        *y = (*y - v).abs();
    }
    Ok(())
}

/// Index of the largest entry, the first one on ties.
pub(super) fn argmax(col: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in col.iter().enumerate().skip(1) {
        if v > col[best] {
            best = i;
        }
    }
    best
}
