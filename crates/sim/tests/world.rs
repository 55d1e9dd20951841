#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

//! The simulated cameras against the camera model, determinism, ground truth, VOC output.

use std::path::Path;
use vservo_robot::math::Vec3;
use vservo_sim::scene::{MotionConfig, ObjectConfig};
use vservo_sim::{CameraId, SceneConfig, World, voc};
use vservo_vision::render::Frame;

fn box_scene() -> SceneConfig {
    let mut s = SceneConfig::default();
    s.objects.clear();
    s.objects.push(ObjectConfig {
        name: "cube".into(),
        class: vservo_sim::scene::ObjectClass::Box,
        size: Some([0.1, 0.1, 0.1]),
        position: [1.2, -0.05, 0.75],
        yaw: 0.3,
        ..ObjectConfig::default()
    });
    s
}

#[test]
fn rendered_box_corners_land_where_the_camera_model_projects_them() {
    let mut world = World::new(box_scene(), Path::new("t.toml"), None).unwrap();
    for cam in [CameraId::Hand, CameraId::Side] {
        let intr = world.intrinsics(cam).unwrap();
        let mut frame = Frame::new(&intr);
        world.render(cam, &mut frame).unwrap();
        let w_m_c = world.camera_pose(cam).unwrap();
        let w_m_o = world.object_pose(0).unwrap();
        // Top corners of the cube (z = 0.1 in the object frame): each lands inside the image,
        // and the cube pixels around it that see the top face have the depth of that face along
        // their centre's ray, `Z = (n · p₀) / (n · d)` with `d = ((u − cx)/fx, (v − cy)/fy, 1)`.
        let c_m_o = w_m_c.inverse() * w_m_o;
        let p0 = c_m_o
            .transform_point(&nalgebra::Point3::new(0.0, 0.0, 0.1))
            .coords;
        let n = c_m_o.rotation * Vec3::z();
        let mut seen = 0;
        let mut worst: f64 = 0.0;
        for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            let p = w_m_o.transform_point(&nalgebra::Point3::new(0.05 * sx, 0.05 * sy, 0.1));
            let c = w_m_c.inverse_transform_point(&p);
            let pr = intr.project(&c.coords).unwrap();
            if !pr.inside {
                continue;
            }
            let (u, v) = (pr.pixel.x.floor() as i64, pr.pixel.y.floor() as i64);
            let mut on_top = 0;
            for dy in -2..=2 {
                for dx in -2..=2 {
                    let (x, y) = (u + dx, v + dy);
                    if x < 0 || y < 0 || x >= frame.width as i64 || y >= frame.height as i64 {
                        continue;
                    }
                    let i = y as usize * frame.width + x as usize;
                    if frame.ids[i] != vservo_sim::world::OBJECT_ID0 {
                        continue;
                    }
                    let d = Vec3::new(
                        (x as f64 + 0.5 - intr.cx_px) / intr.fx_px,
                        (y as f64 + 0.5 - intr.cy_px) / intr.fy_px,
                        1.0,
                    );
                    let z = n.dot(&p0) / n.dot(&d);
                    let hit = c_m_o.inverse_transform_point(&nalgebra::Point3::from(d * z));
                    // Only centres whose ray meets the top face inside its square (others see a
                    // side face), a little inside the edge to stay clear of the silhouette.
                    if hit.x.abs() > 0.049 || hit.y.abs() > 0.049 {
                        continue;
                    }
                    on_top += 1;
                    worst = worst.max((f64::from(frame.depth[i]) - z).abs());
                }
            }
            if on_top > 0 {
                seen += 1;
            }
        }
        // f32 depth at ~2 m has a resolution of 0.24 µm; the rasteriser interpolates 1/Z.
        assert!(worst < 1e-4, "{cam:?}: top-face depth off by {worst} m");
        assert!(seen >= 2, "{cam:?} sees {seen} corners");
    }
}

#[test]
fn same_scene_same_bytes() {
    let mut cfg = SceneConfig::default();
    cfg.sensor.pixel_noise = 2.0;
    cfg.sensor.depth_noise = 0.001;
    cfg.sensor.seed = 9;
    let render = |cfg: &SceneConfig| {
        let mut w = World::new(cfg.clone(), Path::new("t.toml"), None).unwrap();
        let mut f = Frame::new(&w.intrinsics(CameraId::Side).unwrap());
        w.render(CameraId::Side, &mut f).unwrap();
        f
    };
    let (a, b) = (render(&cfg), render(&cfg));
    assert_eq!(a, b);
    cfg.sensor.seed = 10;
    assert_ne!(a.rgb, render(&cfg).rgb, "another seed, other noise");
}

#[test]
fn noise_depends_on_camera_and_time_not_on_render_count() {
    let mut cfg = SceneConfig::default();
    cfg.sensor.pixel_noise = 2.0;
    cfg.sensor.seed = 9;
    let mut w = World::new(cfg, Path::new("t.toml"), None).unwrap();
    let mut f = Frame::new(&w.intrinsics(CameraId::Side).unwrap());
    let mut side = |w: &mut World| {
        w.render(CameraId::Side, &mut f).unwrap();
        f.clone()
    };
    let first = side(&mut w);
    let mut hand = Frame::new(&w.intrinsics(CameraId::Hand).unwrap());
    w.render(CameraId::Hand, &mut hand).unwrap();
    assert_eq!(side(&mut w), first, "same camera, same time: same noise");
    w.set_time(1.0 / 30.0).unwrap();
    let later = side(&mut w);
    w.set_time(0.0).unwrap();
    assert_eq!(side(&mut w), first, "back at t = 0: the first frame again");
    // The default scene's side view is static, so only the noise can differ over time.
    assert_ne!(later.rgb, first.rgb, "another time, other noise");
}

#[test]
fn moving_target_and_truth() {
    let mut cfg = box_scene();
    cfg.objects[0].motion = MotionConfig::Waypoints {
        points: vec![[1.2, 0.15, 0.75]],
        speed: 0.1,
        cyclic: false,
    };
    let mut world = World::new(cfg, Path::new("t.toml"), None).unwrap();
    world.set_time(1.0).unwrap();
    let p = world.object_pose(0).unwrap().translation.vector;
    assert!((p - Vec3::new(1.2, 0.05, 0.75)).norm() < 1e-12, "{p}");
    world.set_time(10.0).unwrap();
    assert!(
        (world.object_pose(0).unwrap().translation.vector - Vec3::new(1.2, 0.15, 0.75)).norm()
            < 1e-12
    );
    world.set_time(0.0).unwrap();
    let mut f = Frame::new(&world.intrinsics(CameraId::Hand).unwrap());
    world.render(CameraId::Hand, &mut f).unwrap();
    let truth = world.truth(CameraId::Hand, &f).unwrap();
    assert_eq!(truth.len(), 1);
    let t = &truth[0];
    let b = t.bbox.unwrap();
    assert!(t.pixels > 1000 && b[2] > b[0] && b[3] > b[1]);
    assert!(t.visible_fraction > 0.99, "{}", t.visible_fraction);
    assert!(t.c_t_o[2] > 0.3, "in front of the hand camera");
}

#[test]
fn voc_sample_is_deterministic_and_consistent() {
    let (f1, a1) = voc::render_sample(3, 5, &voc::Variation::default()).unwrap();
    let (f2, a2) = voc::render_sample(3, 5, &voc::Variation::default()).unwrap();
    assert_eq!(f1, f2);
    assert_eq!(a1, a2);
    assert!(!a1.is_empty());
    for a in &a1 {
        let [x0, y0, x1, y1] = a.bndbox;
        assert!(
            x0 >= 1 && y0 >= 1 && x1 <= f1.width && y1 <= f1.height && x0 <= x1 && y0 <= y1,
            "{a:?}"
        );
        assert!(vservo_sim::scene::CLASSES.contains(&a.name.as_str()));
    }
    let xml = voc::annotation_xml("000005.jpg", f1.width, f1.height, &a1).unwrap();
    let parsed = parse_voc_xml(&xml);
    assert_eq!(parsed.filename, "000005.jpg");
    assert_eq!((parsed.width, parsed.height), (640, 480));
    assert_eq!(parsed.objects, a1);
}

/// One annotation file as a VOC reader sees it.
#[derive(Debug, Default)]
struct VocXml {
    filename: String,
    width: usize,
    height: usize,
    objects: Vec<voc::Annotation>,
}

/// Parses a VOC annotation with quick-xml's pull parser (not our writer's string layout).
fn parse_voc_xml(xml: &str) -> VocXml {
    use quick_xml::events::Event;
    let mut reader = quick_xml::Reader::from_str(xml);
    reader.config_mut().trim_text(true);
    let mut path: Vec<String> = Vec::new();
    let mut out = VocXml::default();
    let mut obj: Option<voc::Annotation> = None;
    loop {
        match reader.read_event().unwrap() {
            Event::Start(e) => {
                let name = String::from_utf8(e.name().as_ref().to_vec()).unwrap();
                if name == "object" {
                    obj = Some(voc::Annotation {
                        name: String::new(),
                        bndbox: [0; 4],
                        truncated: false,
                        difficult: false,
                    });
                }
                path.push(name);
            }
            Event::End(e) => {
                assert_eq!(path.pop().unwrap().as_bytes(), e.name().as_ref());
                if e.name().as_ref() == b"object" {
                    out.objects.push(obj.take().unwrap());
                }
            }
            Event::Text(t) => {
                let v = t.decode().unwrap().into_owned();
                let p: Vec<&str> = path.iter().map(String::as_str).collect();
                match p.as_slice() {
                    ["annotation", "filename"] => out.filename = v,
                    ["annotation", "size", "width"] => out.width = v.parse().unwrap(),
                    ["annotation", "size", "height"] => out.height = v.parse().unwrap(),
                    ["annotation", "size", "depth"] => assert_eq!(v, "3"),
                    ["annotation", "object", field] => {
                        let o = obj.as_mut().unwrap();
                        match *field {
                            "name" => o.name = v,
                            "truncated" => o.truncated = v == "1",
                            "difficult" => o.difficult = v == "1",
                            "pose" => assert_eq!(v, "Unspecified"),
                            other => panic!("unexpected object field {other}"),
                        }
                    }
                    ["annotation", "object", "bndbox", c] => {
                        let k = ["xmin", "ymin", "xmax", "ymax"]
                            .iter()
                            .position(|n| n == c)
                            .unwrap();
                        obj.as_mut().unwrap().bndbox[k] = v.parse().unwrap();
                    }
                    _ => {}
                }
            }
            Event::Eof => break,
            _ => {}
        }
    }
    assert!(path.is_empty(), "every element is closed");
    out
}

/// Reads a written data set back as a VOC loader would: the ImageSets lists, each id's XML
/// through a real XML parser, and the image its `<filename>` names, decoded.
fn check_dataset_reads_back(dir: &Path, images: usize, seed: u64, ext: &str) {
    let mut listed = Vec::new();
    for (name, share) in [("train", 70), ("val", 15), ("test", 15)] {
        let text = std::fs::read_to_string(dir.join(format!("ImageSets/Main/{name}.txt"))).unwrap();
        let ids: Vec<String> = text.lines().map(str::to_owned).collect();
        if name != "test" {
            assert_eq!(ids.len(), images * share / 100, "{name} split size");
        }
        listed.extend(ids);
    }
    listed.sort();
    let all: Vec<String> = (0..images).map(|i| format!("{i:06}")).collect();
    assert_eq!(listed, all, "the splits are disjoint and cover every image");
    for (i, id) in all.iter().enumerate() {
        let xml = std::fs::read_to_string(dir.join(format!("Annotations/{id}.xml"))).unwrap();
        let ann = parse_voc_xml(&xml);
        assert_eq!(ann.filename, format!("{id}.{ext}"));
        let img = image::open(dir.join("JPEGImages").join(&ann.filename))
            .unwrap()
            .to_rgb8();
        assert_eq!(
            (img.width() as usize, img.height() as usize),
            (ann.width, ann.height)
        );
        let (frame, truth) =
            voc::render_sample(seed, i as u64, &voc::Variation::default()).unwrap();
        assert_eq!(
            ann.objects, truth,
            "{id}: the XML holds the rendered ground truth"
        );
        // PNG is lossless; JPEG of quality 95 stays within a few grey levels on average.
        let diff: u64 = img
            .as_raw()
            .iter()
            .zip(&frame.rgb)
            .map(|(a, b)| u64::from(a.abs_diff(*b)))
            .sum();
        let mean = diff as f64 / frame.rgb.len() as f64;
        if ext == "png" {
            assert_eq!(mean, 0.0);
        } else {
            assert!(mean < 2.0, "{id}: mean JPEG error {mean} grey levels");
        }
    }
}

#[test]
fn dataset_folder_reads_back_as_voc() {
    let dir = std::env::temp_dir().join(format!("vservo-voc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = voc::DatasetConfig {
        images: 6,
        seed: 1,
        format: voc::ImageFormat::Jpeg,
        variation: voc::Variation::default(),
    };
    let s = voc::write_dataset(&dir, &cfg, &|_| {}).unwrap();
    assert_eq!(s.images, 6);
    assert_eq!(s.split, [4, 0, 2]);
    check_dataset_reads_back(&dir, 6, 1, "jpg");
    let pngs = dir.join("png");
    let cfg = voc::DatasetConfig {
        images: 3,
        seed: 1,
        format: voc::ImageFormat::Png,
        variation: voc::Variation::default(),
    };
    voc::write_dataset(&pngs, &cfg, &|_| {}).unwrap();
    check_dataset_reads_back(&pngs, 3, 1, "png");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_scenes_fail_with_file_and_line() {
    let dir = std::env::temp_dir().join(format!("vservo-scene-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("bad.toml");
    std::fs::write(&f, "[table]\nheight = 0.7\n\n[[objects]]\nname = \"m\"\nclass = \"mesh\"\nmesh = \"gone.obj\"\n").unwrap();
    let e = SceneConfig::from_file(&f).unwrap_err().to_string();
    assert!(e.contains("bad.toml:4:") && e.contains("gone.obj"), "{e}");
    let e = SceneConfig::from_file(&dir.join("none.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("none.toml"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn domain_randomisation_varies_the_look_not_the_layout_and_never_labels_a_distractor() {
    let plain = voc::Variation::default();
    let dr = voc::Variation {
        domain_randomization: true,
        ..plain
    };
    let (mut distractors, mut seen_distractor) = (0, false);
    for i in 0..12 {
        let a = voc::random_scene(4, i, &plain);
        let b = voc::random_scene(4, i, &dr);
        assert_eq!(b, voc::random_scene(4, i, &dr), "a seed fixes the draw");
        // the layout is the base draw's: same objects in the same places, same camera
        let labelled: Vec<_> = b.objects.iter().filter(|o| !o.distractor).collect();
        assert_eq!(labelled.len(), a.objects.len());
        for (x, y) in a.objects.iter().zip(&labelled) {
            assert_eq!((x.class, x.position, x.yaw), (y.class, y.position, y.yaw));
            assert!((0.7..1.3).contains(&y.scale));
        }
        assert_eq!(a.side_camera, b.side_camera);
        assert_ne!(a.floor.colours, b.floor.colours);
        assert!(b.sensor.pixel_noise < 3.0);
        let n = b.objects.len() - labelled.len();
        assert!(n <= 3);
        distractors += n;
        // a distractor is drawn (it has pixels) but not in the annotations
        let (frame, ann) = voc::render_sample(4, i, &dr).unwrap();
        let mut world = World::new(b.clone(), Path::new("x.toml"), None).unwrap();
        let truth = world.truth(CameraId::Side, &frame).unwrap();
        for t in truth.iter().filter(|t| t.distractor) {
            seen_distractor |= t.pixels >= voc::MIN_PIXELS;
        }
        let want = truth
            .iter()
            .filter(|t| !t.distractor && t.pixels >= voc::MIN_PIXELS && t.bbox.is_some())
            .count();
        assert_eq!(ann.len(), want, "image {i}");
    }
    assert!(distractors >= 6, "{distractors} distractors in 12 scenes");
    assert!(seen_distractor, "some distractor is in view");
}
