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
    s.objects.push(toml::Spanned::new(
        0..0,
        ObjectConfig {
            name: "cube".into(),
            class: "box".into(),
            size: Some([0.1, 0.1, 0.1]),
            position: [1.2, -0.05, 0.75],
            yaw: 0.3,
            ..ObjectConfig::default()
        },
    ));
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
        // Top corners of the cube (z = 0.1 in the object frame): each lands inside the image on
        // a pixel whose depth equals the corner's camera-frame Z (up to the pixel's slope).
        let mut seen = 0;
        for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            let p = w_m_o.transform_point(&nalgebra::Point3::new(0.05 * sx, 0.05 * sy, 0.1));
            let c = w_m_c.inverse_transform_point(&p);
            let pr = intr.project(&c.coords).unwrap();
            if !pr.inside {
                continue;
            }
            seen += 1;
            // Pixels around the corner that belong to the cube have depth within 1 mm of the
            // corner's Z plus the depth change over one pixel on the top face.
            let (u, v) = (pr.pixel.x.floor() as i64, pr.pixel.y.floor() as i64);
            let mut best = f64::INFINITY;
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (x, y) = (u + dx, v + dy);
                    if x < 0 || y < 0 || x >= frame.width as i64 || y >= frame.height as i64 {
                        continue;
                    }
                    let i = y as usize * frame.width + x as usize;
                    if frame.ids[i] == vservo_sim::world::OBJECT_ID0 {
                        best = best.min((f64::from(frame.depth[i]) - c.z).abs());
                    }
                }
            }
            assert!(
                best < 0.01,
                "{cam:?}: corner at ({u}, {v}) has no cube pixel at its depth (best {best})"
            );
        }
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
fn moving_target_and_truth() {
    let mut cfg = box_scene();
    cfg.objects[0].get_mut().motion = MotionConfig::Waypoints {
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
    let (f1, a1) = voc::render_sample(3, 5).unwrap();
    let (f2, a2) = voc::render_sample(3, 5).unwrap();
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
    let xml = voc::annotation_xml("000005", f1.width, f1.height, &a1);
    assert!(xml.contains("<width>640</width>") && xml.matches("<object>").count() == a1.len());
}

#[test]
fn dataset_folder_layout() {
    let dir = std::env::temp_dir().join(format!("vservo-voc-{}", std::process::id()));
    let s = voc::write_dataset(&dir, 6, 1, &|_| {}).unwrap();
    assert_eq!(s.images, 6);
    assert_eq!(s.split.iter().sum::<usize>(), 6);
    for i in 0..6 {
        assert!(dir.join(format!("JPEGImages/{i:06}.png")).is_file());
        assert!(dir.join(format!("Annotations/{i:06}.xml")).is_file());
    }
    let train = std::fs::read_to_string(dir.join("ImageSets/Main/train.txt")).unwrap();
    assert_eq!(train.lines().count(), s.split[0]);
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
