//! Parity with Hugging Face transformers 5 + PyTorch on small random-weight DETRs saved by
//! `save_pretrained` (fixtures from `tools/detect/make_fixtures.sh`): pixel values, logits,
//! boxes and post-processed detections, single images and padded batches. The cases: basic
//! and bottleneck 4-stage ResNets (stride 32) on resized, unresized and upsampled images, and
//! `basic_stride16`, a 3-stage ResNet (`out_features: ["stage3"]`, stride 16, the shape of
//! `tools/detect/small-detr-s16.toml`) whose transformer weights are drawn wide enough that
//! the outputs differ across queries and images (transformers' own init leaves them equal to
//! ~1e-5, below the tolerance, in the other cases).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use burn::tensor::{Tensor, TensorData};
use vservo_detect::model::PixelMask;
use vservo_detect::preprocess::{pad_batch, preprocess};
use vservo_detect::{Detr, postprocess};

const CASES: [&str; 4] = [
    "basic_resize",
    "bottleneck_noresize",
    "basic_upsample",
    "basic_stride16",
];

fn dir(case: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(case)
}

fn expected(case: &str) -> HashMap<String, (Vec<usize>, Vec<f32>)> {
    vservo_detect::hf::read_safetensors(&dir(case).join("expected.safetensors"))
        .unwrap()
        .into_iter()
        .map(|(k, (_, t))| (k, (t.shape, t.data)))
        .collect()
}

fn load_rgb(path: &Path) -> (Vec<u8>, usize, usize) {
    let img = image::open(path).unwrap().to_rgb8();
    let (w, h) = img.dimensions();
    (img.into_raw(), w as usize, h as usize)
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "length");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn meta(case: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir(case).join("expected.json")).unwrap())
        .unwrap()
}

#[test]
fn single_images_match_transformers() {
    for case in CASES {
        let detr = Detr::load(dir(case)).unwrap();
        let exp = expected(case);
        let m = meta(case);
        for (k, im) in m["images"].as_array().unwrap().iter().enumerate() {
            let (rgb, w, h) = load_rgb(&dir(case).join(im["file"].as_str().unwrap()));
            let p = preprocess(&rgb, w, h, &detr.processor).unwrap();
            let (shape, pv) = &exp[&format!("single{k}_pixel_values")];
            assert_eq!(shape, &vec![3, p.height, p.width], "{case} image {k} size");
            let d = max_abs(&p.pixel_values, pv);
            assert!(d <= 1e-3, "{case} image {k}: pixel values differ by {d}");
            // logits and boxes on HF's own pixel values
            let out = detr.forward_pixels(pv, p.width, p.height).unwrap();
            let dl = max_abs(&out.logits, &exp[&format!("single{k}_logits")].1);
            let db = max_abs(&out.boxes, &exp[&format!("single{k}_boxes")].1);
            eprintln!(
                "{case} image {k} {}x{}: pixel values {d:.2e}, logits {dl:.2e}, boxes {db:.2e}",
                p.width, p.height
            );
            assert!(dl <= 1e-4, "{case} image {k}: logits differ by {dl}");
            assert!(db <= 1e-4, "{case} image {k}: boxes differ by {db}");
        }
    }
}

#[test]
fn padded_batches_and_detections_match_transformers() {
    for case in CASES {
        let detr = Detr::load(dir(case)).unwrap();
        let exp = expected(case);
        let m = meta(case);
        let imgs: Vec<_> = m["images"]
            .as_array()
            .unwrap()
            .iter()
            .map(|im| load_rgb(&dir(case).join(im["file"].as_str().unwrap())))
            .collect();
        let processed: Vec<_> = imgs
            .iter()
            .map(|(rgb, w, h)| preprocess(rgb, *w, *h, &detr.processor).unwrap())
            .collect();
        let batch = pad_batch(&processed);
        let (shape, pv) = &exp["pixel_values"];
        assert_eq!(
            shape,
            &vec![batch.batch, 3, batch.height, batch.width],
            "{case}"
        );
        let d = max_abs(&batch.pixel_values, pv);
        assert!(d <= 1e-3, "{case}: batch pixel values differ by {d}");
        let (_, hf_mask) = &exp["pixel_mask"];
        let ours: Vec<f32> = batch
            .pixel_mask
            .iter()
            .map(|&b| f32::from(u8::from(b)))
            .collect();
        assert_eq!(&ours, hf_mask, "{case}: pixel mask");
        let dev = vservo_detect::default_device();
        let x: Tensor<4> = Tensor::from_data(
            TensorData::new(pv.clone(), [batch.batch, 3, batch.height, batch.width]),
            &dev,
        );
        let mask = PixelMask {
            batch: batch.batch,
            height: batch.height,
            width: batch.width,
            data: batch.pixel_mask.clone(),
        };
        let out = detr.model().forward(x, Some(&mask), false).unwrap();
        let logits: Vec<f32> = out.last.logits.into_data().try_to_vec().unwrap();
        let boxes: Vec<f32> = out.last.boxes.into_data().try_to_vec().unwrap();
        let dl = max_abs(&logits, &exp["logits"].1);
        let db = max_abs(&boxes, &exp["pred_boxes"].1);
        eprintln!("{case} batch: pixel values {d:.2e}, logits {dl:.2e}, boxes {db:.2e}");
        assert!(dl <= 1e-4, "{case}: batch logits differ by {dl}");
        assert!(db <= 1e-4, "{case}: batch boxes differ by {db}");
        // detections from our outputs, at HF's threshold and the original sizes
        let c1 = exp["logits"].0[2];
        let q = exp["logits"].0[1];
        let thr = m["threshold"].as_f64().unwrap() as f32;
        for (k, (_, w, h)) in imgs.iter().enumerate() {
            let dets = postprocess::post_process(
                &logits[k * q * c1..(k + 1) * q * c1],
                &boxes[k * q * 4..(k + 1) * q * 4],
                c1,
                *w,
                *h,
                thr,
                &detr.config.id2label,
            );
            let hf = &m["detections"][k];
            // Scores within f32 rounding of the threshold may fall on either side of it (the
            // random-weight fixtures give near-uniform scores): compare the clear-cut ones.
            const MARGIN: f32 = 1e-5;
            let ours: Vec<_> = dets.iter().filter(|d| d.score > thr + MARGIN).collect();
            let theirs: Vec<usize> = (0..hf["labels"].as_array().unwrap().len())
                .filter(|&i| hf["scores"][i].as_f64().unwrap() as f32 > thr + MARGIN)
                .collect();
            assert_eq!(
                ours.len(),
                theirs.len(),
                "{case} image {k}: number of detections clearly above the threshold"
            );
            for (det, &i) in ours.iter().zip(&theirs) {
                assert_eq!(
                    det.label as u64,
                    hf["labels"][i].as_u64().unwrap(),
                    "{case} image {k} det {i}"
                );
                let s = hf["scores"][i].as_f64().unwrap() as f32;
                assert!(
                    (det.score - s).abs() < 1e-5,
                    "{case} image {k} det {i} score"
                );
                for c in 0..4 {
                    let b = hf["boxes"][i][c].as_f64().unwrap() as f32;
                    assert!(
                        (det.box_xyxy[c] - b).abs() < 1e-3,
                        "{case} image {k} det {i} box"
                    );
                }
            }
        }
    }
}

/// Every query's score (the largest class probability, no-object left out: transformers'
/// `post_process_object_detection`) against the softmax of the fixture's logits, for every
/// case: the detections compared above are only those clear of the threshold, and the
/// near-uniform scores of `bottleneck_noresize` leave none there.
#[test]
fn every_query_score_matches_the_softmax_of_the_transformers_logits() {
    let mut bad = Vec::new();
    for case in CASES {
        let detr = Detr::load(dir(case)).unwrap();
        let exp = expected(case);
        for (k, im) in meta(case)["images"].as_array().unwrap().iter().enumerate() {
            let (w, h) = (
                im["width"].as_u64().unwrap() as usize,
                im["height"].as_u64().unwrap() as usize,
            );
            let (p_shape, pv) = &exp[&format!("single{k}_pixel_values")];
            let out = detr.forward_pixels(pv, p_shape[2], p_shape[1]).unwrap();
            let (shape, hf_logits) = &exp[&format!("single{k}_logits")];
            let (q, c1) = (shape[0], shape[1]);
            let dets = postprocess::post_process(
                &out.logits,
                &out.boxes,
                c1,
                w,
                h,
                0.0,
                &detr.config.id2label,
            );
            assert_eq!(dets.len(), q, "{case} image {k}: every query kept");
            let want: Vec<f64> = hf_logits
                .chunks(c1)
                .map(|row| {
                    let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    let e: Vec<f64> = row.iter().map(|&x| f64::from(x - m).exp()).collect();
                    let sum: f64 = e.iter().sum();
                    e[..c1 - 1].iter().copied().fold(0.0, f64::max) / sum
                })
                .collect();
            // Our logits are within 1e-4 of theirs (`single_images_match_transformers`), which moves a softmax
            // probability p by at most p·(e^(2·1e-4) − 1) ≈ 2e-4·p; 1e-6 for f32 rounding.
            let mut worst = 0.0f64;
            for d in &dets {
                let s = want[d.query];
                let e = (f64::from(d.score) - s).abs();
                worst = worst.max(e);
                if e > 2e-4 * s + 1e-6 {
                    bad.push(format!(
                        "{case} image {k} query {}: {} vs {s}",
                        d.query, d.score
                    ));
                }
            }
            eprintln!("{case} image {k}: {q} query scores within {worst:.2e}");
        }
    }
    assert!(bad.is_empty(), "query scores differ:\n{}", bad.join("\n"));
}

#[test]
fn saved_folder_reloads_identically() {
    let case = "bottleneck_noresize";
    let detr = Detr::load(dir(case)).unwrap();
    let tmp = std::env::temp_dir().join(format!("vservo-detect-save-{}", std::process::id()));
    detr.save(&tmp).unwrap();
    let back = Detr::load(&tmp).unwrap();
    let a = vservo_detect::hf::read_safetensors(&dir(case).join("model.safetensors")).unwrap();
    let b = vservo_detect::hf::read_safetensors(&tmp.join("model.safetensors")).unwrap();
    assert_eq!(a.len(), b.len());
    for (k, (_, t)) in &a {
        assert_eq!(&b[k].1, t, "{k}");
    }
    assert_eq!(back.config, detr.config);
    assert_eq!(back.processor, detr.processor);
    std::fs::remove_dir_all(&tmp).unwrap();
}
