//! The training-step case: one dual-branch self-supervised step of a stereo preset under the main
//! job's objective and optimiser (smf-train's `steps::self_supervised`, backward, AdamW with
//! clipping, the EMA key encoder, the queue push) against scripts/train_step_ref.py on the same
//! weights and inputs. Both sides return the first step's photometric, smoothness and teacher
//! terms: the continuous ones (the contrastive term samples its own pixels on each side, and L_ild
//! sits behind the 3-px left-right mask, where float noise flips a few pixels: 1.5e-3 apart on the
//! main job's network, up to 2e-2 on the random `tiny` one).

use super::{read_tensors, take, Forward};
use crate::options::BenchOptions;
use rand::SeedableRng;
use smf_core::{Error, Result};
use smf_losses::KeyQueue;
use smf_stereo::StereoConfig;
use smf_train::network::TrainNet;
use smf_train::steps::{self_supervised, Pair};
use smf_train::{AdamW, TrainConfig};
use std::path::Path;
use tch::Tensor;

/// The terms both sides report, in order.
const TERMS: [&str; 3] = ["photo", "smooth", "teacher"];

/// The main job's network for `preset` with the worker's weights, its optimiser and a full queue;
/// the step's forward passes under autocast to `autocast` when given (as `[<stage>] precision`).
pub(super) fn train_step(preset: &str, dir: &Path, opts: &BenchOptions, autocast: Option<tch::Kind>) -> Result<Forward> {
    let cfg = smf_stereo::reference::reference_config(&StereoConfig::preset(preset)?)?;
    let net = TrainNet::new(&cfg, opts.device)?;
    smf_stereo::reference::load_weights(&net.vs, &net.model, &dir.join("weights.safetensors"), &dir.join(smf_stereo::reference::VFM_FILE))?;
    net.ema.copy_from_online()?;
    let main_job = TrainConfig::load(None)?;
    let mut opt: AdamW = smf_train::optim::for_network(&main_job, &net)?;
    let fine = main_job.finetune.as_ref().ok_or_else(|| Error::invalid("configs/train/default.toml", "the main job has no [finetune] stage"))?;
    let (losses, lr, bn_train) = (main_job.losses.clone(), fine.schedule.lr, fine.batchnorm.is_batch());
    let mut queue = KeyQueue::new(losses.contrastive.queue_size, net.contrastive_dim(), opts.device)?;
    queue.enqueue(&Tensor::randn([losses.contrastive.queue_size as i64, net.contrastive_dim()], (tch::Kind::Float, opts.device)))?;
    let mut inputs = read_tensors(dir, "inputs")?;
    let mut input = |k: &str| take(&mut inputs, k, "inputs", opts.device);
    let (left, right, aug_left, aug_right, teacher) = (input("left")?, input("right")?, input("aug_left")?, input("aug_right")?, input("teacher")?);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let opts_device = opts.device;
    Ok(Box::new(move || {
        opt.zero_grad();
        let out = smf_core::autocast::maybe(opts_device, autocast, || {
            let (standard, augmented) = (Pair { left: &left, right: &right }, Pair { left: &aug_left, right: &aug_right });
            self_supervised(&net, &queue, standard, augmented, Some(&teacher), &losses, bn_train, &mut rng)
        })?;
        out.objective.total.backward();
        if !opt.step(lr).applied {
            return Err(Error::invalid("train_step", "the optimiser skipped the step (a non-finite gradient)"));
        }
        net.ema.update(losses.contrastive.momentum)?;
        queue.enqueue(&out.new_keys.f_to_kind(tch::Kind::Float)?)?;
        let value = |k: &str| out.objective.values.iter().find(|(n, _)| *n == k).map(|(_, v)| Tensor::from_slice(&[*v as f32]));
        TERMS.iter().map(|k| value(k).ok_or_else(|| Error::invalid("train_step", format!("no {k} term")))).collect()
    }))
}
