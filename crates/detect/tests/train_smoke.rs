//! Training end to end on a tiny VOC folder written here: the loss is finite and falls over
//! the run (with one replica and with two), the progress hook sees every epoch as the history
//! records it, checkpoints are written and resumed (and extended by more epochs), a checkpoint
//! of another configuration is refused, and the saved model loads back as a detector.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use vservo_detect::train::{ModelSpec, Progress, TrainConfig, train};

/// The backend's random generator (seeded by `train`) is global: tests that train run one at a
/// time so each sees only its own draws.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vservo-detect-train-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write_voc(root: &Path, n: usize) {
    for d in ["Annotations", "ImageSets/Main", "JPEGImages"] {
        std::fs::create_dir_all(root.join(d)).unwrap();
    }
    let (w, h) = (64usize, 48usize);
    let mut list = String::new();
    for i in 0..n {
        let id = format!("{i:06}");
        let (x0, y0) = (4 + 5 * i, 6 + 3 * i);
        let (x1, y1) = (x0 + 20, y0 + 16);
        let mut img = vec![40u8; w * h * 3];
        for y in y0..y1 {
            for x in x0..x1 {
                img[(y * w + x) * 3] = 220;
            }
        }
        let path = root.join("JPEGImages").join(format!("{id}.png"));
        image::save_buffer(
            &path,
            &img,
            w as u32,
            h as u32,
            image::ExtendedColorType::Rgb8,
        )
        .unwrap();
        let xml = format!(
            "<annotation><filename>{id}.png</filename><size><width>{w}</width><height>{h}</height><depth>3</depth></size>\
             <object><name>box</name><difficult>0</difficult><bndbox><xmin>{}</xmin><ymin>{}</ymin><xmax>{x1}</xmax><ymax>{y1}</ymax></bndbox></object></annotation>",
            x0 + 1,
            y0 + 1
        );
        std::fs::write(root.join("Annotations").join(format!("{id}.xml")), xml).unwrap();
        list += &format!("{id}\n");
    }
    std::fs::write(root.join("ImageSets/Main/train.txt"), list).unwrap();
}

/// How much the mean loss of the last two epochs must lie below that of the first two.
/// Measured on this 4-image set with [`tiny`]'s 6 epochs (2 steps each): one replica
/// 10.292 → 9.803 (−0.49, reproducible), two replicas −0.46…−0.49 over three runs (their run
/// is not bit-reproducible: the first epoch's loss varies 11.67…11.73). Without learning (the
/// optimizer's steps at learning rate 0) the same statistic moves by −0.05 (one replica) and
/// −0.13…−0.15 (two) with the augmentation alone; over 2 epochs the trained two-replica loss
/// does not fall yet (11.70 → 11.71), hence 6.
const MIN_FALL: f64 = 0.3;

/// Asserts every epoch's loss is finite and positive, and that the mean of the last two lies
/// `MIN_FALL` below that of the first two.
fn assert_loss_falls(history: &[vservo_detect::train::EpochStats], what: &str) {
    let losses: Vec<f64> = history.iter().map(|s| s.loss).collect();
    eprintln!("{what} losses {losses:?}");
    assert!(
        losses.iter().all(|l| l.is_finite() && *l > 0.0),
        "{what}: {losses:?}"
    );
    let n = losses.len();
    let (first, last) = (
        (losses[0] + losses[1]) / 2.0,
        (losses[n - 2] + losses[n - 1]) / 2.0,
    );
    assert!(
        last < first - MIN_FALL,
        "{what}: the loss fell by {} (< {MIN_FALL}): {losses:?}",
        first - last
    );
}

/// The `Progress::Epoch` stats a training run reports to its hook.
fn epoch_hook(
    epochs: &mut Vec<vservo_detect::train::EpochStats>,
) -> impl FnMut(&Progress) -> ControlFlow<()> + '_ {
    move |p: &Progress| {
        if let Progress::Epoch(s) = p {
            epochs.push(s.clone());
        }
        ControlFlow::Continue(())
    }
}

fn tiny() -> TrainConfig {
    TrainConfig {
        epochs: 6,
        batch_size: 2,
        lr: 1e-3,
        lr_backbone: 1e-4,
        scales: vec![40, 48],
        max_size: 80,
        test_size: 48,
        model: ModelSpec {
            embedding_size: 8,
            hidden_sizes: vec![8, 8, 16, 16],
            depths: vec![1, 1, 1, 1],
            d_model: 16,
            encoder_layers: 1,
            decoder_layers: 2,
            heads: 2,
            ffn_dim: 32,
            num_queries: 5,
            ..ModelSpec::default()
        },
        ..TrainConfig::default()
    }
}

#[test]
fn trains_checkpoints_resumes_and_loads() {
    let _serial = SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let root = tmp("voc");
    write_voc(&root, 4);
    let out = tmp("out");
    let dev = vservo_detect::default_device();
    let mut epochs = Vec::new();
    let rep = train(
        &root,
        &out,
        None,
        &tiny(),
        &dev,
        &mut epoch_hook(&mut epochs),
    )
    .unwrap();
    assert_eq!(rep.history.len(), 6);
    assert_eq!(
        epochs, rep.history,
        "the hook saw each epoch as the history has it"
    );
    assert!(rep.history.iter().enumerate().all(|(i, s)| s.epoch == i));
    assert_loss_falls(&rep.history, "one replica");
    assert!(out.join("checkpoint/state.json").exists());
    // the checkpoint is itself a DETR folder: after the last epoch, the same model as the output
    let ck = vservo_detect::Detr::load(out.join("checkpoint")).unwrap();
    assert_eq!(ck.config.id2label, vec!["box".to_owned()]);
    assert_eq!(
        std::fs::read(out.join("checkpoint/model.safetensors")).unwrap(),
        std::fs::read(out.join("model.safetensors")).unwrap()
    );
    // from scratch, the backbone's batch-norm trained with batch statistics: its running
    // statistics left the identity they start from, and were saved
    let saved = vservo_detect::hf::read_safetensors(&out.join("model.safetensors")).unwrap();
    let (moved, total) = saved
        .iter()
        .filter(|(n, _)| n.ends_with("running_mean"))
        .fold((0, 0), |(m, t), (_, (_, x))| {
            (
                m + usize::from(x.data.iter().any(|v| v.abs() > 1e-6)),
                t + 1,
            )
        });
    assert!(
        total > 0 && moved == total,
        "{moved} of {total} running means moved"
    );
    // resume: two more epochs continue from the checkpoint
    let mut resumed = None;
    let mut hook = |p: &Progress| {
        if let Progress::Resumed { epochs_done } = p {
            resumed = Some(*epochs_done);
        }
        ControlFlow::Continue(())
    };
    let other = TrainConfig { lr: 5e-4, ..tiny() };
    // another configuration is refused...
    let err = train(&root, &out, None, &other, &dev, &mut hook).unwrap_err();
    assert!(err.to_string().contains("another configuration"), "{err}");
    // ...the same one resumes (nothing left to do)
    let rep2 = train(&root, &out, None, &tiny(), &dev, &mut hook).unwrap();
    assert_eq!(resumed, Some(6));
    assert_eq!(rep2.history, rep.history);
    // more epochs extend the run: the first six stay, one more is trained, and the hook sees
    // that one alone
    let more = TrainConfig {
        epochs: 7,
        ..tiny()
    };
    let mut epochs = Vec::new();
    let rep3 = train(&root, &out, None, &more, &dev, &mut epoch_hook(&mut epochs)).unwrap();
    assert_eq!(rep3.history.len(), 7);
    assert_eq!(rep3.history[..6], rep.history[..]);
    assert_eq!(epochs, rep3.history[6..]);
    assert_eq!(epochs[0].epoch, 6);
    // the saved model is a loadable detector with the data's classes
    let detr = vservo_detect::Detr::load(&out).unwrap();
    assert_eq!(detr.config.id2label, vec!["box".to_owned()]);
    let img = image::open(root.join("JPEGImages/000000.png"))
        .unwrap()
        .to_rgb8();
    let dets = detr.detect(img.as_raw(), 64, 48, 0.0).unwrap();
    assert_eq!(dets.len(), 5);
    std::fs::remove_dir_all(&root).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn two_replicas_train_and_save_a_detector() {
    let _serial = SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let root = tmp("voc-replicas");
    write_voc(&root, 4);
    let dev = vservo_detect::default_device();
    let mut cfg = tiny();
    cfg.replicas = 2;
    let out = tmp("replicas");
    let mut epochs = Vec::new();
    let r = train(&root, &out, None, &cfg, &dev, &mut epoch_hook(&mut epochs)).unwrap();
    assert_eq!(r.history.len(), 6);
    assert_eq!(
        epochs, r.history,
        "the hook saw each epoch as the history has it"
    );
    assert_loss_falls(&r.history, "two replicas");
    vservo_detect::Detr::load(&out).unwrap();
    // a batch the replicas cannot share evenly is refused before any work
    cfg.replicas = 3;
    let err = train(&root, &out, None, &cfg, &dev, &mut |_| {
        ControlFlow::Continue(())
    })
    .unwrap_err();
    assert!(err.to_string().contains("replicas"), "{err}");
    for d in [root, out] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn training_only_modules_checkpoint_and_resume_like_an_uninterrupted_run() {
    let _serial = SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let root = tmp("voc-dense");
    write_voc(&root, 4);
    let dev = vservo_detect::default_device();
    let mut cfg = tiny();
    cfg.dense_aux = 1.0;
    cfg.query_groups = 3;
    cfg.model.dropout = 0.0;
    // uninterrupted
    let a = tmp("dense-a");
    let ra = train(&root, &a, None, &cfg, &dev, &mut |_| {
        ControlFlow::Continue(())
    })
    .unwrap();
    assert!(a.join("checkpoint/extras.safetensors").exists());
    // the checkpoint's dense head reads as a one-stage detector (the diagnostic of
    // `vservo detect eval --dense`); a folder without the training-only file is refused by name
    {
        use vservo_detect::voc::Detector;
        let dense = vservo_detect::dense::DenseDetector::load(&a.join("checkpoint"), 0.5).unwrap();
        let img = root.join("JPEGImages/000001.png");
        let dets = dense.detect_file(&img).unwrap();
        assert!(!dets.is_empty());
        assert!(dets.iter().all(|d| d.class == "box"
            && d.score.is_finite()
            && (0.0..=1.0).contains(&d.score)
            && d.bbox.iter().all(|v| v.is_finite())));
        let err = vservo_detect::dense::DenseDetector::load(&a, 0.5).unwrap_err();
        assert!(err.to_string().contains("extras.safetensors"), "{err}");
        let err =
            vservo_detect::dense::DenseDetector::load(&a.join("checkpoint"), f64::NAN).unwrap_err();
        assert!(err.to_string().contains("NMS IoU"), "{err}");
    }
    // the dense head and the extra query groups are training-only: the saved detector has
    // DETR's tensors alone, with one group of queries
    let names = vservo_detect::hf::read_safetensors(&a.join("model.safetensors")).unwrap();
    assert!(
        names
            .keys()
            .all(|n| !n.starts_with("dense.") && !n.starts_with("groups."))
    );
    let extras =
        vservo_detect::hf::read_safetensors(&a.join("checkpoint/extras.safetensors")).unwrap();
    assert_eq!(
        extras["groups.query_position_embeddings"].1.shape,
        vec![2 * 5, 16]
    );
    // interrupted in the second epoch, then resumed from the first epoch's checkpoint
    let b = tmp("dense-b");
    let mut hook = |p: &Progress| match p {
        Progress::Batch { epoch: 1, .. } => ControlFlow::Break(()),
        _ => ControlFlow::Continue(()),
    };
    train(&root, &b, None, &cfg, &dev, &mut hook).unwrap();
    let rb = train(&root, &b, None, &cfg, &dev, &mut |_| {
        ControlFlow::Continue(())
    })
    .unwrap();
    let strip = |h: &[vservo_detect::train::EpochStats]| -> Vec<f64> {
        h.iter()
            .flat_map(|s| [s.loss, s.loss_ce, s.loss_bbox, s.loss_giou])
            .collect()
    };
    assert_eq!(strip(&ra.history), strip(&rb.history));
    assert_eq!(
        std::fs::read(a.join("model.safetensors")).unwrap(),
        std::fs::read(b.join("model.safetensors")).unwrap()
    );
    for d in [root, a, b] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

/// A stream of 64 × 48 images, each one red box placed by `(seed, index)`; it records which
/// indices it was asked for.
struct Boxes {
    seed: u64,
    asked: std::sync::Mutex<Vec<u64>>,
}

impl vservo_detect::source::ImageSource for Boxes {
    fn classes(&self) -> Vec<String> {
        vec!["box".into()]
    }
    fn image(&self, index: u64) -> vservo_detect::Result<vservo_detect::source::LabelledImage> {
        self.asked.lock().unwrap().push(index);
        let (w, h) = (64usize, 48usize);
        let k = (index.wrapping_mul(2_654_435_761) ^ self.seed) as usize;
        let (x0, y0) = (2 + k % 36, 3 + (k / 36) % 26);
        let (x1, y1) = (x0 + 20, y0 + 16);
        let mut rgb = vec![40u8; w * h * 3];
        for y in y0..y1 {
            for x in x0..x1 {
                rgb[(y * w + x) * 3] = 220;
            }
        }
        Ok(vservo_detect::source::LabelledImage {
            rgb,
            width: w,
            height: h,
            objects: vec![vservo_detect::source::LabelledBox {
                class: "box".into(),
                bbox: [x0 as f64, y0 as f64, x1 as f64, y1 as f64],
            }],
        })
    }
    fn describe(&self) -> serde_json::Value {
        serde_json::json!({"boxes": self.seed})
    }
}

fn stream(seed: u64) -> (std::sync::Arc<Boxes>, vservo_detect::train::TrainData) {
    let src = std::sync::Arc::new(Boxes {
        seed,
        asked: std::sync::Mutex::new(Vec::new()),
    });
    let data = vservo_detect::train::TrainData::Stream {
        source: src.clone(),
        images_per_epoch: 4,
        prefetch: 2,
    };
    (src, data)
}

#[test]
fn a_stream_trains_on_new_images_every_epoch_and_resumes_like_an_uninterrupted_run() {
    use vservo_detect::train::train_on;
    let _serial = SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let dev = vservo_detect::default_device();
    let mut cfg = tiny();
    cfg.model.dropout = 0.0;
    cfg.precise_bn = 2;
    let go = |_: &Progress| ControlFlow::Continue(());
    // uninterrupted: epoch e trains on images 4e … 4e + 3, in order, then the statistics pass
    // reads the 2 after the last epoch
    let (src, data) = stream(3);
    let a = tmp("stream-a");
    let ra = train_on(&data, &a, None, &cfg, &dev, &mut { go }).unwrap();
    assert_eq!(ra.history.len(), 6);
    assert_loss_falls(&ra.history, "stream");
    let asked = src.asked.lock().unwrap().clone();
    assert_eq!(asked, (0..26).collect::<Vec<u64>>());
    // interrupted in the third epoch, then resumed: the stream restarts at epoch 2's images
    let (src, data) = stream(3);
    let b = tmp("stream-b");
    let mut hook = |p: &Progress| match p {
        Progress::Batch { epoch: 2, .. } => ControlFlow::Break(()),
        _ => ControlFlow::Continue(()),
    };
    train_on(&data, &b, None, &cfg, &dev, &mut hook).unwrap();
    src.asked.lock().unwrap().clear();
    let rb = train_on(&data, &b, None, &cfg, &dev, &mut { go }).unwrap();
    assert_eq!(src.asked.lock().unwrap()[0], 8);
    let losses =
        |h: &[vservo_detect::train::EpochStats]| -> Vec<f64> { h.iter().map(|s| s.loss).collect() };
    assert_eq!(losses(&ra.history), losses(&rb.history));
    assert_eq!(
        std::fs::read(a.join("model.safetensors")).unwrap(),
        std::fs::read(b.join("model.safetensors")).unwrap()
    );
    // another stream (seed) is another run: its checkpoint is refused
    let (_, other) = stream(4);
    let err = train_on(&other, &b, None, &cfg, &dev, &mut { go }).unwrap_err();
    assert!(err.to_string().contains("another configuration"), "{err}");
    // an empty stream is refused before any work
    let bad = vservo_detect::train::TrainData::Stream {
        source: src,
        images_per_epoch: 0,
        prefetch: 2,
    };
    let c = tmp("stream-c");
    let err = train_on(&bad, &c, None, &cfg, &dev, &mut { go }).unwrap_err();
    assert!(err.to_string().contains("images per epoch"), "{err}");
    for d in [a, b, c] {
        std::fs::remove_dir_all(d).unwrap();
    }
}
