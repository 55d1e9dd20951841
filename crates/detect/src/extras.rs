//! The training-only modules of a DETR run (the dense head of [`crate::dense`], the query
//! positions of the extra Group-DETR groups and the denoising queries' embeddings of
//! [`crate::denoise`]), kept in a checkpoint's `extras.safetensors` and never in the detector's
//! folder. Tensor names: `dense.hidden.*`, `dense.out.*`, `groups.query_position_embeddings`
//! (`[(G − 1)·Q, d]`), `dn.label_embeddings` (`[C, d]`), `dn.size.*`.

use std::path::Path;

use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor};

use crate::denoise::DnEmbed;
use crate::dense::DenseHead;
use crate::error::{Error, Result};
use crate::hf::{Loader, Saver, Visitor, read_safetensors, safetensors_bytes, visit_linear};

/// Training-only modules, saved in the checkpoint (`extras.safetensors`), never in the
/// detector.
#[derive(Module, Debug)]
pub struct Extras {
    /// The dense head on the encoder tokens (`dense_aux > 0`).
    pub dense: Option<DenseHead>,
    /// Query positions of groups 2… (`query_groups > 1`), `[(G − 1)·Q, d]`.
    pub groups: Option<Param<Tensor<2>>>,
    /// The denoising queries' label and size embeddings (`dn_groups > 0`).
    pub dn: Option<DnEmbed>,
}

impl Extras {
    /// A dense head when `dense`, query positions for `groups − 1` extra groups when
    /// `groups > 1`, the denoising embeddings when `dn`.
    pub(crate) fn new(
        dense: bool,
        groups: usize,
        dn: bool,
        d: usize,
        queries: usize,
        classes: usize,
        device: &Device,
    ) -> Self {
        Self {
            dense: dense.then(|| DenseHead::new(d, classes, device)),
            groups: (groups > 1).then(|| {
                Param::from_tensor(Tensor::random(
                    [(groups - 1) * queries, d],
                    burn::tensor::Distribution::Normal(0.0, 1.0),
                    device,
                ))
            }),
            dn: dn.then(|| DnEmbed::new(d, classes, device)),
        }
    }
}

fn visit_extras(v: &mut dyn Visitor, x: &mut Extras) -> Result<()> {
    if let Some(head) = x.dense.as_mut() {
        visit_linear(v, "dense.hidden", &mut head.hidden)?;
        visit_linear(v, "dense.out", &mut head.out)?;
    }
    if let Some(g) = x.groups.as_mut() {
        v.t2("groups.query_position_embeddings", g, false)?;
    }
    if let Some(dn) = x.dn.as_mut() {
        v.t2("dn.label_embeddings", &mut dn.label, false)?;
        visit_linear(v, "dn.size", &mut dn.size)?;
    }
    Ok(())
}

/// Save the training-only modules ([`Extras`]) as a safetensors file.
pub(crate) fn save_extras(x: &Extras, path: &Path) -> Result<()> {
    let mut x = x.clone();
    let mut saver = Saver { out: Vec::new() };
    visit_extras(&mut saver, &mut x)?;
    Ok(vservo_io::write_atomic(
        path,
        &safetensors_bytes(&saver.out, path)?,
    )?)
}

/// Load what [`save_extras`] wrote; every tensor must fit.
pub(crate) fn load_extras(x: &mut Extras, path: &Path, device: &Device) -> Result<()> {
    let mut loader = Loader {
        path,
        map: read_safetensors(path)?,
        device: device.clone(),
    };
    visit_extras(&mut loader, x)?;
    if let Some((_, (stored, _))) = loader.map.iter().next() {
        return Err(Error::UnexpectedTensor {
            path: path.to_path_buf(),
            name: stored.clone(),
            more: String::new(),
        });
    }
    Ok(())
}
