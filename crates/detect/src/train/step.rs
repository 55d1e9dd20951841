//! One batch's loss and its gradient: DETR's set loss on the final and auxiliary decoder
//! outputs ([`crate::loss`]), the Group-DETR groups, the denoising queries
//! ([`crate::denoise`]) and the dense head's loss, the batch split over data-parallel replicas
//! by DETR's multi-GPU rule (module doc of [`super`]).

use super::*;
use crate::denoise::{self, DnImage, DnNoise};

pub(super) struct LossParts {
    pub(super) total: Tensor<1>,
    pub(super) ce: f64,
    pub(super) bbox: f64,
    pub(super) giou: f64,
}

/// The loss of pre-processed images, box terms divided by `num_boxes`; `dn`, one per image,
/// the denoising queries (with `dn_groups > 0`).
#[allow(clippy::too_many_arguments)]
pub(super) fn batch_loss(
    model: &DetrModel,
    extras: &Extras,
    processed: &[Processed],
    targets: &[Target],
    dn: Option<&[DnImage]>,
    num_boxes: f32,
    cfg: &TrainConfig,
    device: &Device,
) -> Result<LossParts> {
    let batch = pad_batch(processed);
    let x: Tensor<4> = Tensor::from_data(
        TensorData::new(
            batch.pixel_values,
            [batch.batch, 3, batch.height, batch.width],
        ),
        device,
    );
    let mask = PixelMask {
        batch: batch.batch,
        height: batch.height,
        width: batch.width,
        data: batch.pixel_mask,
    };
    let any_pad = mask.data.iter().any(|&m| !m);
    let enc = model.encode(x, any_pad.then_some(&mask))?;
    let nb = processed.len();
    let q = model.query_position_embeddings.val();
    let (last, aux) = model.decode(&enc, q.unsqueeze::<3>().repeat_dim(0, nb), cfg.aux_loss);
    let (mut total, parts) = set_loss(&last, targets, &cfg.criterion(), num_boxes, device)?;
    for a in &aux {
        let (t, _) = set_loss(a, targets, &cfg.criterion(), num_boxes, device)?;
        total = total + t;
    }
    if let Some(gq) = &extras.groups {
        // groups stacked along the batch, group-major; the loss is the sum over groups
        let g = cfg.query_groups - 1;
        let [n, d] = gq.dims();
        let nq = n / g;
        let qp = gq
            .val()
            .reshape([g, 1, nq, d])
            .repeat_dim(1, nb)
            .reshape([g * nb, nq, d]);
        let (glast, gaux) = model.decode(&enc.repeat(g), qp, cfg.aux_loss);
        let gt: Vec<_> = (0..g).flat_map(|_| targets.iter().cloned()).collect();
        let gn = num_boxes * g as f32;
        for p in std::iter::once(&glast).chain(&gaux) {
            let (t, _) = set_loss(p, &gt, &cfg.criterion(), gn, device)?;
            total = total + t.mul_scalar(g as f32);
        }
    }
    if let (Some(embed), Some(dn)) = (&extras.dn, dn)
        && let Some(l) = denoise::layout(dn, targets, cfg.dn_groups, model.d_model)
    {
        let (dlast, daux) = denoise::decode(model, embed, &enc, &l, cfg.aux_loss);
        let w = [
            cfg.loss_ce as f32,
            cfg.loss_bbox as f32,
            cfg.loss_giou as f32,
        ];
        let norm = num_boxes * cfg.dn_groups as f32;
        for p in std::iter::once(&dlast).chain(&daux) {
            total = total + denoise::loss(p, &l, w, norm, device);
        }
    }
    if let Some(head) = &extras.dense {
        let images: Vec<_> = processed
            .iter()
            .zip(targets)
            .map(|(p, t)| DenseImage {
                size: (p.width, p.height),
                labels: &t.0,
                boxes: &t.1,
            })
            .collect();
        let w = DenseWeights {
            eos_coef: cfg.eos_coef as f32,
            ce: cfg.loss_ce as f32,
            l1: cfg.loss_bbox as f32,
            giou: cfg.loss_giou as f32,
            absolute: cfg.dense_absolute,
        };
        let stride = model.backbone.stride();
        let d = dense_loss(head, enc.memory, enc.grid, stride, &images, w, device);
        total = total + d.mul_scalar(cfg.dense_aux as f32);
    }
    Ok(LossParts {
        total,
        ce: parts[0],
        bbox: parts[1],
        giou: parts[2],
    })
}

/// One step's loss and its gradients, split into the backbone group, the training-only
/// modules and the rest of the detector.
pub(super) struct StepGrads {
    pub(super) loss: f64,
    pub(super) parts: [f64; 3],
    pub(super) g_bb: GradientsParams,
    pub(super) g_extra: GradientsParams,
    pub(super) g_rest: GradientsParams,
}

/// One step's gradients: the batch split over `pools` (one replica each; one pool = the
/// whole batch on the calling thread).
#[allow(clippy::too_many_arguments)]
pub(super) fn step_grads(
    model: &DetrModel,
    extras: &Extras,
    bb_ids: &[ParamId],
    samples: &[&Sample],
    cfg: &TrainConfig,
    rng: &mut ChaCha8Rng,
    pools: &[rayon::ThreadPool],
    device: &Device,
) -> Result<StepGrads> {
    let (processed, targets) = prepare_batch(samples, cfg, rng)?;
    // the denoising queries are drawn for the whole batch, so they do not depend on `pools`
    let dn: Option<Vec<DnImage>> = extras.dn.as_ref().map(|embed| {
        let noise = DnNoise {
            groups: cfg.dn_groups,
            box_noise: cfg.dn_box_noise,
            label_noise: cfg.dn_label_noise,
            classes: embed.label.dims()[0],
        };
        targets
            .iter()
            .map(|t| denoise::noise_image(&t.0, &t.1, &noise, rng))
            .collect()
    });
    let boxes = targets.iter().map(|t| t.0.len()).sum::<usize>();
    if pools.len() <= 1 {
        let num_boxes = boxes.max(1) as f32;
        return replica_grads(
            model,
            extras,
            bb_ids,
            &processed,
            &targets,
            dn.as_deref(),
            num_boxes,
            cfg,
            device,
        );
    }
    // DETR's distributed rule: each replica divides its box terms by the batch's boxes per
    // replica, and the replicas' gradients are averaged.
    let per = processed.len().div_ceil(pools.len());
    // replicas that get images (a short last batch may leave one idle)
    let r = processed.len().div_ceil(per);
    let dn_chunks: Vec<Option<&[DnImage]>> = match &dn {
        Some(d) => d.chunks(per).map(Some).collect(),
        None => vec![None; r],
    };
    let num_boxes = (boxes as f32 / r as f32).max(1.0);
    let parts: Vec<Result<StepGrads>> = std::thread::scope(|scope| {
        let handles: Vec<_> = pools
            .iter()
            .zip(processed.chunks(per).zip(targets.chunks(per)))
            .zip(dn_chunks)
            .map(|((pool, (p, t)), dn)| {
                scope.spawn(move || {
                    pool.install(|| {
                        // fresh autodiff leaves: each replica records its own graph
                        let m = model.clone().fork(device);
                        let x = extras.clone().fork(device);
                        replica_grads(&m, &x, bb_ids, p, t, dn, num_boxes, cfg, device)
                    })
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    let mut parts = parts.into_iter().collect::<Result<Vec<_>>>()?.into_iter();
    let mut acc = parts.next().ok_or_else(|| Error::Invalid {
        what: "batch".into(),
        value: "0 images".into(),
        expected: "at least one".into(),
    })?;
    let n = 1 + parts.len();
    for p in parts {
        acc.loss += p.loss;
        for (a, b) in acc.parts.iter_mut().zip(p.parts) {
            *a += b;
        }
        vservo_train::accumulate(model, &mut acc.g_bb, p.g_bb);
        vservo_train::accumulate(model, &mut acc.g_rest, p.g_rest);
        vservo_train::accumulate(extras, &mut acc.g_extra, p.g_extra);
    }
    let inv = 1.0 / n as f32;
    acc.loss /= n as f64;
    for a in &mut acc.parts {
        *a /= n as f64;
    }
    for g in [&mut acc.g_bb, &mut acc.g_rest] {
        vservo_train::scale(model, g, inv);
    }
    vservo_train::scale(extras, &mut acc.g_extra, inv);
    Ok(acc)
}

/// One replica's loss and gradients on its share of the batch.
#[allow(clippy::too_many_arguments)]
pub(super) fn replica_grads(
    model: &DetrModel,
    extras: &Extras,
    bb_ids: &[ParamId],
    processed: &[Processed],
    targets: &[Target],
    dn: Option<&[DnImage]>,
    num_boxes: f32,
    cfg: &TrainConfig,
    device: &Device,
) -> Result<StepGrads> {
    let parts = batch_loss(
        model, extras, processed, targets, dn, num_boxes, cfg, device,
    )?;
    let loss = f64::from(parts.total.clone().detach().into_scalar::<f32>());
    let mut grads = parts.total.backward();
    let g_bb = GradientsParams::from_params(&mut grads, model, bb_ids);
    let g_extra = GradientsParams::from_module(&mut grads, extras);
    let g_rest = GradientsParams::from_grads(grads, model);
    Ok(StepGrads {
        loss,
        parts: [parts.ce, parts.bbox, parts.giou],
        g_bb,
        g_extra,
        g_rest,
    })
}
