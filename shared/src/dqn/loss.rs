//! The maths of one learn step on a batch (or a thread's share of one): TD targets
//! (Double DQN, n-step discounts, a dueling head), the weighted Huber loss and its
//! gradient through the network. `Agent::learn` runs it and applies Adam.

use super::DqnError;
use super::replay::Batch;
use super::td::{argmax, discount, q_of, taken};
use crate::dqn::config::DqnConfig;
use crate::nn::{DeepSets, DuelingHead, Mlp, MlpWorkspace, huber_selected_weighted};

/// Scratch buffers reused across calls; rebuilt lazily after deserialisation.
#[derive(Clone, Debug, Default)]
pub(super) struct Workspace {
    /// Online network on s (kept for backward), and on s' for Double DQN.
    pub(super) online: MlpWorkspace,
    /// Target network on s'.
    pub(super) target: MlpWorkspace,
    /// Online network for action selection, so acting never clobbers a learn step.
    pub(super) act: MlpWorkspace,
    /// TD targets y, one per sample.
    pub(super) targets: Vec<f32>,
    /// |y - Q(s, a)| of the last learn step, one per sample.
    pub(super) td_abs: Vec<f32>,
    /// Dueling Q-values formed from raw outputs: target on s', online on s' (Double
    /// DQN), online on s (the learn step), and for acting.
    pub(super) q_target: Vec<f32>,
    pub(super) q_next: Vec<f32>,
    pub(super) q_online: Vec<f32>,
    pub(super) q_act: Vec<f32>,
    /// dLoss/dQ before the dueling head's chain rule.
    pub(super) grad_q: Vec<f32>,
}

/// What a learn step reads of the agent, shared by every thread of it.
pub(super) struct Nets<'a> {
    pub(super) online: &'a Mlp,
    pub(super) target: &'a Mlp,
    pub(super) head: Option<DuelingHead>,
    pub(super) sets: Option<&'a DeepSets>,
    pub(super) n_actions: usize,
    pub(super) gamma: f32,
    pub(super) huber_beta: f32,
    pub(super) double_dqn: bool,
}

impl<'a> Nets<'a> {
    pub(super) fn of(
        online: &'a Mlp,
        target: &'a Mlp,
        head: Option<DuelingHead>,
        sets: Option<&'a DeepSets>,
        config: &DqnConfig,
    ) -> Self {
        Self {
            online,
            target,
            head,
            sets,
            n_actions: online.output_dim() - usize::from(head.is_some()),
            gamma: config.gamma as f32,
            huber_beta: config.huber_beta as f32,
            double_dqn: config.double_dqn,
        }
    }
}

/// TD targets of `batch` into `ws.targets` (see [`Agent::td_targets`]).
pub(super) fn compute_targets(
    nets: &Nets<'_>,
    batch: &Batch,
    ws: &mut Workspace,
) -> Result<(), DqnError> {
    let n = batch.len();
    let k = nets.n_actions;
    let gamma = nets.gamma;
    let head = nets.head;
    ws.targets.resize(n, 0.0);
    nets.target.forward(batch.next_obs(), n, &mut ws.target)?;
    let qt = q_of(head, &ws.target, n, &mut ws.q_target)?;
    let bootstrap = batch
        .rewards()
        .iter()
        .zip(batch.dones())
        .zip(batch.horizons())
        .zip(&mut ws.targets);
    if nets.double_dqn {
        nets.online.forward(batch.next_obs(), n, &mut ws.online)?;
        let qo = q_of(head, &ws.online, n, &mut ws.q_next)?;
        let cols = qo.chunks_exact(k).zip(qt.chunks_exact(k));
        for ((((&r, &d), &h), y), (co, ct)) in bootstrap.zip(cols) {
            *y = r + discount(gamma, h) * (1.0 - d) * ct[argmax(co)];
        }
    } else {
        for ((((&r, &d), &h), y), ct) in bootstrap.zip(qt.chunks_exact(k)) {
            *y = r + discount(gamma, h) * (1.0 - d) * ct[argmax(ct)];
        }
    }
    Ok(())
}

/// TD targets, Huber loss and backpropagation of `batch`, a share of a learn
/// step's `total` samples: leaves dLoss/dParams of the whole step's mean loss
/// restricted to these samples in `ws.online.grads()` and their |TD errors| in
/// `ws.td_abs`. Returns this share's mean loss and its summed Q of taken actions.
pub(super) fn gradient(
    nets: &Nets<'_>,
    batch: &Batch,
    total: usize,
    ws: &mut Workspace,
) -> Result<(f32, f64), DqnError> {
    compute_targets(nets, batch, ws)?;
    let n = batch.len();
    let k = nets.n_actions;
    nets.online.forward(batch.obs(), n, &mut ws.online)?;
    let beta = nets.huber_beta;
    let (loss, q_taken) = match nets.head {
        None => {
            let (q, grad) = ws.online.output_and_grad_mut();
            let loss = huber_selected_weighted(
                q,
                k,
                batch.actions(),
                &ws.targets,
                batch.weights(),
                beta,
                grad,
            )?;
            (
                loss,
                taken(q, k, batch.actions(), &ws.targets, &mut ws.td_abs),
            )
        }
        Some(h) => {
            h.combine(ws.online.output_slice(), n, &mut ws.q_online)?;
            ws.grad_q.resize(k * n, 0.0);
            let loss = huber_selected_weighted(
                &ws.q_online,
                k,
                batch.actions(),
                &ws.targets,
                batch.weights(),
                beta,
                &mut ws.grad_q,
            )?;
            h.combine_backward(&ws.grad_q, n, ws.online.output_grad_mut())?;
            let q_taken = taken(
                &ws.q_online,
                k,
                batch.actions(),
                &ws.targets,
                &mut ws.td_abs,
            );
            (loss, q_taken)
        }
    };
    if n != total {
        // The loss is a mean over this share; the step's is over all `total` samples.
        let share = n as f32 / total as f32;
        ws.online
            .output_grad_mut()
            .iter_mut()
            .for_each(|g| *g *= share);
    }
    nets.online.backward(batch.obs(), &mut ws.online)?;
    if let Some(h) = nets.head {
        // The cross-stream weights start at zero; a zero gradient keeps Adam from moving them.
        h.zero_masked_grads(nets.online, ws.online.grads_mut())?;
    }
    if let Some(s) = nets.sets {
        // Tied blocks start equal; one shared gradient keeps Adam's copies equal.
        s.tie_grads(nets.online, ws.online.grads_mut())?;
    }
    Ok((loss, q_taken))
}
