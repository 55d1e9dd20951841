#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

//! End-to-end tests of `vservo sim …`.

use std::process::{Command, Output};

fn vservo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(args)
        .output()
        .expect("vservo runs")
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("vservo-simcli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn render_writes_png_depth_and_truth() {
    let d = tmp("render");
    let (rgb, depth) = (d.join("side.png"), d.join("depth.png"));
    let o = vservo(&[
        "sim",
        "render",
        "--camera",
        "side",
        "--out",
        rgb.to_str().unwrap(),
        "--depth",
        depth.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        v["objects"]
            .as_array()
            .unwrap()
            .iter()
            .any(|o| o["bbox"].is_array())
    );
    let img = image::open(&rgb).unwrap();
    assert_eq!((img.width(), img.height()), (640, 480));
    let dimg = image::open(&depth).unwrap();
    assert!(matches!(dimg.color(), image::ColorType::L16));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn scene_file_round_trip_and_play() {
    let d = tmp("play");
    let scene = d.join("scene.toml");
    assert!(
        vservo(&["sim", "scene", "--out", scene.to_str().unwrap()])
            .status
            .success()
    );
    let o = vservo(&[
        "sim",
        "play",
        "--scene",
        scene.to_str().unwrap(),
        "--seconds",
        "0.1",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(d.join("hand/00000.png").is_file() && d.join("side/00002.png").is_file());
    let apng = std::fs::read(d.join("play.png")).unwrap();
    assert!(apng.windows(4).any(|w| w == b"acTL"), "an animated PNG");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn bad_scene_is_one_line_with_file_and_line() {
    let d = tmp("bad");
    let scene = d.join("bad.toml");
    std::fs::write(&scene, "[robot]\nq = [0, 0, 0]\n").unwrap();
    let o = vservo(&[
        "sim",
        "render",
        "--scene",
        scene.to_str().unwrap(),
        "--out",
        d.join("x.png").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("bad.toml:2") && e.trim_end().lines().count() == 1,
        "{e}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn dataset_writes_jpeg_by_default_and_png_on_request() {
    let d = tmp("dataset");
    for (flag, ext, format) in [
        (None, "jpg", image::ImageFormat::Jpeg),
        (Some("--png"), "png", image::ImageFormat::Png),
    ] {
        let out = d.join(ext);
        let mut args = vec![
            "sim",
            "dataset",
            "--images",
            "2",
            "--seed",
            "3",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(flag);
        let o = vservo(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        for id in ["000000", "000001"] {
            let file = out.join("JPEGImages").join(format!("{id}.{ext}"));
            let bytes = std::fs::read(&file).unwrap();
            assert_eq!(
                image::guess_format(&bytes).unwrap(),
                format,
                "{}",
                file.display()
            );
            let xml = std::fs::read_to_string(out.join(format!("Annotations/{id}.xml"))).unwrap();
            assert!(
                xml.contains(&format!("<filename>{id}.{ext}</filename>")),
                "{xml}"
            );
        }
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_dataset_folder_loads_through_the_detection_crates_voc_reader() {
    // What torchvision's VOCDetection does: ImageSets/Main/<split>.txt, then
    // Annotations/<id>.xml and JPEGImages/<filename> by name.
    let d = tmp("dataset-voc");
    let o = vservo(&[
        "sim",
        "dataset",
        "--images",
        "10",
        "--seed",
        "5",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap();
    let mut ids = std::collections::BTreeSet::new();
    let mut objects = 0;
    for (k, split) in ["train", "val", "test"].into_iter().enumerate() {
        let voc = vservo_detect::voc::VocSplit::load(&d, split).unwrap();
        assert_eq!(
            voc.annotations.len() as u64,
            summary["split"][k].as_u64().unwrap(),
            "{split}"
        );
        for ann in &voc.annotations {
            assert!(ids.insert(ann.id.clone()), "{} in two splits", ann.id);
            let path = voc.image_path(ann).unwrap();
            assert_eq!(path, d.join("JPEGImages").join(format!("{}.jpg", ann.id)));
            let img = image::open(&path).unwrap();
            assert_eq!((img.width(), img.height()), (ann.width, ann.height));
            for obj in &ann.objects {
                assert!(
                    summary["objects"][&obj.name].as_u64().unwrap() > 0,
                    "{}",
                    obj.name
                );
                let [x0, y0, x1, y1] = obj.bbox;
                assert!(
                    0.0 <= x0 && x0 < x1 && x1 <= f64::from(ann.width),
                    "{obj:?}"
                );
                assert!(
                    0.0 <= y0 && y0 < y1 && y1 <= f64::from(ann.height),
                    "{obj:?}"
                );
                objects += 1;
            }
        }
    }
    assert_eq!(ids.len(), 10);
    let total: u64 = summary["objects"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(objects, total);
    std::fs::remove_dir_all(&d).unwrap();
}
