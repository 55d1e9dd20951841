//! What a training step takes: the training images (a VOC split loaded once, or the
//! simulator's stream), their augmentation (a scale or a random crop, a flip) and
//! pre-processing into padded batches with normalised `(cx, cy, w, h)` targets.

use super::*;

pub(crate) struct Sample {
    pub(crate) rgb: Vec<u8>,
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(super) labels: Vec<usize>,
    /// Normalised `(cx, cy, w, h)`.
    pub(super) boxes: Vec<[f32; 4]>,
}

pub(crate) fn load_samples(
    split: &VocSplit,
    classes: &[String],
    max: usize,
) -> Result<Vec<Sample>> {
    let mut out = Vec::new();
    for ann in &split.annotations {
        if max > 0 && out.len() >= max {
            break;
        }
        let path = split.image_path(ann)?;
        let (rgb, w, h) = read_rgb(&path)?;
        out.push(sample_from(
            rgb,
            (w, h),
            &mut ann.objects.iter().map(|o| (o.name.as_str(), o.bbox)),
            classes,
            &|| ann.id.clone(),
        )?);
    }
    Ok(out)
}

pub(super) fn hflip(s: &Sample) -> (Vec<u8>, Vec<[f32; 4]>) {
    let (w, h) = (s.width, s.height);
    let mut rgb = vec![0u8; s.rgb.len()];
    for y in 0..h {
        for x in 0..w {
            let (a, b) = ((y * w + x) * 3, (y * w + (w - 1 - x)) * 3);
            rgb[a..a + 3].copy_from_slice(&s.rgb[b..b + 3]);
        }
    }
    let boxes = s
        .boxes
        .iter()
        .map(|b| [1.0 - b[0], b[1], b[2], b[3]])
        .collect();
    (rgb, boxes)
}

/// Labels and normalised `(cx, cy, w, h)` boxes of one image.
pub(super) type Target = (Vec<usize>, Vec<[f32; 4]>);

/// A batch's augmentation (one scale, or a random crop per image, and a flip per image, from
/// `rng`) and pre-processing.
pub(super) fn prepare_batch(
    samples: &[&Sample],
    cfg: &TrainConfig,
    rng: &mut ChaCha8Rng,
) -> Result<(Vec<Processed>, Vec<Target>)> {
    let size = match &cfg.crop {
        Some(c) => SizeRule::Exact {
            height: c.size[1],
            width: c.size[0],
        },
        None => SizeRule::ShortestLongest {
            shortest_edge: cfg.scales[rng.random_range(0..cfg.scales.len())],
            longest_edge: cfg.max_size,
        },
    };
    let proc = ProcessorConfig {
        size,
        ..ProcessorConfig::default()
    };
    let mut processed = Vec::with_capacity(samples.len());
    let mut targets = Vec::with_capacity(samples.len());
    for &s in samples {
        let cropped = cfg.crop.as_ref().map(|c| crop_sample(s, c, rng));
        let s = cropped.as_ref().unwrap_or(s);
        let (p, boxes) = if rng.random_bool(cfg.hflip) {
            let (rgb, boxes) = hflip(s);
            (preprocess(&rgb, s.width, s.height, &proc)?, boxes)
        } else {
            (
                preprocess(&s.rgb, s.width, s.height, &proc)?,
                s.boxes.clone(),
            )
        };
        processed.push(p);
        targets.push((s.labels.clone(), boxes));
    }
    Ok((processed, targets))
}

/// A random crop of `s` ([`crate::crop`]), its targets those inside the window.
pub(super) fn crop_sample(s: &Sample, c: &CropConfig, rng: &mut ChaCha8Rng) -> Sample {
    let image = (s.width, s.height);
    let win = draw_window(c, image, &s.boxes, rng);
    let (labels, boxes) = crop_targets(&s.labels, &s.boxes, image, &win, c.min_visible);
    Sample {
        rgb: crop_rgb(&s.rgb, s.width, &win),
        width: win.width,
        height: win.height,
        labels,
        boxes,
    }
}

/// Where the training images come from.
#[derive(Clone)]
pub enum TrainData {
    /// A VOC folder: the images of `TrainConfig::split`, loaded once, shuffled every epoch.
    Voc(PathBuf),
    /// A seeded stream ([`crate::source`]): epoch `e` trains on its images `e·n … e·n + n − 1`,
    /// in order, rendered up to `prefetch` images ahead on a background thread.
    Stream {
        /// The images.
        source: Arc<dyn ImageSource>,
        /// `n`, images per epoch (≥ 1).
        images_per_epoch: usize,
        /// Images rendered ahead of the step (≥ 1).
        prefetch: usize,
    },
}

impl std::fmt::Debug for TrainData {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Voc(p) => f.debug_tuple("Voc").field(p).finish(),
            Self::Stream {
                source,
                images_per_epoch,
                prefetch,
            } => f
                .debug_struct("Stream")
                .field("source", &source.describe())
                .field("images_per_epoch", images_per_epoch)
                .field("prefetch", prefetch)
                .finish(),
        }
    }
}

impl TrainData {
    /// What a checkpoint records of the data: the folder, or the stream's settings (the
    /// look-ahead, which changes nothing, left out).
    pub(super) fn fingerprint(&self) -> serde_json::Value {
        match self {
            Self::Voc(p) => serde_json::json!(p),
            Self::Stream {
                source,
                images_per_epoch,
                ..
            } => {
                serde_json::json!({"stream": source.describe(), "images_per_epoch": images_per_epoch})
            }
        }
    }

    /// The label set and, for a folder, its split (loaded once).
    pub(super) fn open(&self, cfg: &TrainConfig) -> Result<(Vec<String>, Option<VocSplit>)> {
        match self {
            Self::Voc(dir) => {
                let split = VocSplit::load(dir, &cfg.split)?;
                Ok((split.classes(), Some(split)))
            }
            Self::Stream {
                source,
                images_per_epoch,
                prefetch,
            } => {
                if *images_per_epoch == 0 || *prefetch == 0 {
                    return Err(Error::Invalid {
                        what: "the training stream".into(),
                        value: format!("{images_per_epoch} images per epoch, {prefetch} ahead"),
                        expected: "at least one of each".into(),
                    });
                }
                Ok((source.classes(), None))
            }
        }
    }
}

/// A sample from a labelled image: boxes clipped to the image, empty ones dropped, classes
/// numbered by `classes`.
pub(super) fn sample_from(
    rgb: Vec<u8>,
    (w, h): (usize, usize),
    objects: &mut dyn Iterator<Item = (&str, [f64; 4])>,
    classes: &[String],
    what: &dyn Fn() -> String,
) -> Result<Sample> {
    let (fw, fh) = (w as f32, h as f32);
    let mut labels = Vec::new();
    let mut boxes = Vec::new();
    for (name, bbox) in objects {
        let Some(c) = classes.iter().position(|n| n == name) else {
            return Err(Error::Invalid {
                what: format!("class of an object in {}", what()),
                value: name.to_owned(),
                expected: format!("one of the model's classes {classes:?}"),
            });
        };
        let [x0, y0, x1, y1] = bbox.map(|v| v as f32);
        let (x0, x1) = (x0.clamp(0.0, fw), x1.clamp(0.0, fw));
        let (y0, y1) = (y0.clamp(0.0, fh), y1.clamp(0.0, fh));
        if x1 <= x0 || y1 <= y0 {
            continue;
        }
        labels.push(c);
        boxes.push([
            (x0 + x1) / 2.0 / fw,
            (y0 + y1) / 2.0 / fh,
            (x1 - x0) / fw,
            (y1 - y0) / fh,
        ]);
    }
    Ok(Sample {
        rgb,
        width: w,
        height: h,
        labels,
        boxes,
    })
}

/// A stream image as a sample.
pub(super) fn stream_sample(
    image: LabelledImage,
    index: u64,
    classes: &[String],
) -> Result<Sample> {
    let LabelledImage {
        rgb,
        width,
        height,
        objects,
    } = image;
    if rgb.len() != width * height * 3 {
        return Err(Error::Invalid {
            what: format!("stream image {index}"),
            value: format!("{} bytes for {width} × {height}", rgb.len()),
            expected: "width × height × 3 RGB bytes".into(),
        });
    }
    sample_from(
        rgb,
        (width, height),
        &mut objects.iter().map(|o| (o.class.as_str(), o.bbox)),
        classes,
        &|| format!("stream image {index}"),
    )
}

/// The images an epoch trains on.
pub(super) enum Images {
    /// A folder's samples, shuffled per epoch.
    Fixed(Vec<Sample>),
    /// A stream, `per_epoch` images an epoch.
    Stream {
        source: Arc<dyn ImageSource>,
        per_epoch: usize,
        prefetch: usize,
        classes: Vec<String>,
    },
}

/// One epoch's batches.
pub(super) enum Feed<'a> {
    Fixed {
        samples: &'a [Sample],
        order: Vec<usize>,
        at: usize,
    },
    Stream {
        images: Prefetch,
        next: u64,
        classes: &'a [String],
    },
}

/// A batch: borrowed from a folder's samples, or owned from a stream.
pub(super) enum Batch<'a> {
    Borrowed(Vec<&'a Sample>),
    Owned(Vec<Sample>),
}

impl Batch<'_> {
    pub(super) fn refs(&self) -> Vec<&Sample> {
        match self {
            Self::Borrowed(v) => v.clone(),
            Self::Owned(v) => v.iter().collect(),
        }
    }
}

impl Images {
    pub(super) fn load(
        data: &TrainData,
        split: Option<&VocSplit>,
        classes: &[String],
        cfg: &TrainConfig,
    ) -> Result<Self> {
        let images = match (data, split) {
            (
                TrainData::Stream {
                    source,
                    images_per_epoch,
                    prefetch,
                },
                _,
            ) => Self::Stream {
                source: source.clone(),
                per_epoch: *images_per_epoch,
                prefetch: *prefetch,
                classes: classes.to_vec(),
            },
            (TrainData::Voc(_), Some(split)) => {
                Self::Fixed(load_samples(split, classes, cfg.max_images)?)
            }
            (TrainData::Voc(dir), None) => Self::Fixed(load_samples(
                &VocSplit::load(dir, &cfg.split)?,
                classes,
                cfg.max_images,
            )?),
        };
        if images.per_epoch() == 0 {
            return Err(Error::Invalid {
                what: format!("split {}", cfg.split),
                value: "0 images".into(),
                expected: "at least one training image".into(),
            });
        }
        Ok(images)
    }

    pub(super) fn per_epoch(&self) -> usize {
        match self {
            Self::Fixed(s) => s.len(),
            Self::Stream { per_epoch, .. } => *per_epoch,
        }
    }

    /// Epoch `epoch`'s feed: a folder shuffled by `rng`, or the stream's images of the epoch.
    pub(super) fn epoch(&self, epoch: usize, rng: &mut ChaCha8Rng) -> Result<Feed<'_>> {
        Ok(match self {
            Self::Fixed(samples) => {
                let mut order: Vec<usize> = (0..samples.len()).collect();
                order.shuffle(rng);
                Feed::Fixed {
                    samples,
                    order,
                    at: 0,
                }
            }
            Self::Stream {
                source,
                per_epoch,
                prefetch,
                classes,
            } => {
                let first = (epoch * per_epoch) as u64;
                Feed::Stream {
                    images: Prefetch::start(
                        source.clone(),
                        first..first + *per_epoch as u64,
                        *prefetch,
                    )?,
                    next: first,
                    classes,
                }
            }
        })
    }

    /// Up to `n` images for the precise batch-norm pass: a folder's first ones, or the stream's
    /// next `n` after the last epoch's.
    pub(super) fn for_statistics(&self, n: usize, epochs: usize) -> Result<Batch<'_>> {
        Ok(match self {
            Self::Fixed(s) => Batch::Borrowed(s.iter().take(n).collect()),
            Self::Stream {
                source,
                per_epoch,
                prefetch,
                classes,
            } => {
                let first = (epochs * per_epoch) as u64;
                let images = Prefetch::start(source.clone(), first..first + n as u64, *prefetch)?;
                let mut feed = Feed::Stream {
                    images,
                    next: first,
                    classes,
                };
                feed.batch(n)?.unwrap_or(Batch::Owned(Vec::new()))
            }
        })
    }
}

impl<'a> Feed<'a> {
    /// The next batch of up to `n` images; `None` at the end of the epoch.
    pub(super) fn batch(&mut self, n: usize) -> Result<Option<Batch<'a>>> {
        match self {
            Self::Fixed { samples, order, at } => {
                if *at >= order.len() {
                    return Ok(None);
                }
                let end = (*at + n).min(order.len());
                let b = order[*at..end].iter().map(|&i| &samples[i]).collect();
                *at = end;
                Ok(Some(Batch::Borrowed(b)))
            }
            Self::Stream {
                images,
                next,
                classes,
            } => {
                let mut b = Vec::with_capacity(n);
                while b.len() < n {
                    let Some(image) = images.next() else { break };
                    b.push(stream_sample(image?, *next, classes)?);
                    *next += 1;
                }
                Ok((!b.is_empty()).then_some(Batch::Owned(b)))
            }
        }
    }
}
