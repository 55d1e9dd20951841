#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

//! End-to-end tests of `vservo run`, the closed loop.

use std::path::PathBuf;
use std::process::{Command, Output};

mod common;
use common::Scratch;

/// `vservo ARGS`; a `run` that names no detector gets the oracle (fast and exact: these tests
/// are about the loop, not the detector), except through [`vservo_default`].
fn vservo(args: &[&str]) -> Output {
    let mut a: Vec<&str> = args.to_vec();
    if a.first() == Some(&"run") && !a.contains(&"--detector") && !a.contains(&"--merge") {
        a.extend(["--detector", "oracle"]);
    }
    vservo_default(&a)
}

/// `vservo ARGS` as given.
fn vservo_default(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(args)
        .output()
        .expect("vservo runs")
}

fn tmp(name: &str) -> Scratch {
    Scratch::new("vservo-run-cli", name)
}

/// Runs the scenario `toml` (written as `NAME.toml`) without animation; its JSON report and
/// its run folder (inside the scratch folder, which lives as long as the third value).
fn run_scenario(name: &str, toml: &str) -> (serde_json::Value, PathBuf, Scratch) {
    let d = tmp(name);
    let f = d.join(format!("{name}.toml"));
    std::fs::write(&f, toml).unwrap();
    let out = d.join("run");
    let r = report(&vservo(&[
        "run",
        "--scenario",
        f.to_str().unwrap(),
        "--no-animation",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]));
    (r, out, d)
}

/// Whether the report `r` has an event of `kind`.
fn has_event(r: &serde_json::Value, kind: &str) -> bool {
    r["events"]
        .as_array()
        .is_some_and(|es| es.iter().any(|e| e["kind"] == kind))
}

fn report(o: &Output) -> serde_json::Value {
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn the_default_run_converges_and_writes_its_folder() {
    // The default is the paper's loop: the committed DETR on every frame. The side camera's
    // tiles find the bottle, the approach re-aims at the hand camera's fix, the hand camera's
    // window tracks it with its boxes refined on the depth image, and the law converges on the
    // detector's own boxes (`s*` taught with the detector). The true box must end within the
    // goal's 1 px of the true desired box (0.00 px on this seed when this test was written;
    // 12.4 px on average before the refinement, docs/results/closed-loop.md).
    let d = tmp("default");
    let out = d.join("run");
    let r = report(&vservo_default(&[
        "run",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]));
    assert_eq!(r["detector"], "small-detr", "{r}");
    assert!(has_event(&r, "reaim"), "{r}");
    let detect = &r["stage_ms"]["detect"];
    assert!(detect["calls"].as_u64().unwrap() > 300, "{detect}");
    assert_eq!(r["converged"], true, "{r}");
    let fin = r["final_error_px"].as_f64().unwrap();
    assert!(fin < 1.0, "final error {fin} px");
    assert!(r["rms_error_px"].as_f64().unwrap() < 1.0, "{r}");
    assert_eq!(r["joint_limit_hits"], 0);
    assert_eq!(r["frames_lost"], 0);
    for k in [
        "time_to_converge_s",
        "p95_error_px",
        "max_error_px",
        "real_time_factor",
        "stage_ms",
    ] {
        assert!(!r[k].is_null(), "{k} missing in {r}");
    }
    for f in [
        "report.json",
        "trace.json",
        "error.png",
        "twist.png",
        "joints.png",
        "image_paths.png",
        "prediction.png",
        "hand_side.png",
    ] {
        let p = out.join(f);
        assert!(p.metadata().unwrap().len() > 100, "{}", p.display());
    }
    // The written report is the printed one.
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(written["final_error_px"], r["final_error_px"]);
}

#[test]
fn the_same_seed_gives_the_same_report() {
    let d = tmp("seed");
    let run = |k: &str| {
        let mut r = report(&vservo(&[
            "run",
            "--seed",
            "7",
            "--seconds",
            "5",
            "--no-animation",
            "--predictor",
            "const-vel",
            "--latency",
            "1",
            "--out",
            d.join(k).to_str().unwrap(),
            "--json",
        ]));
        for k in ["real_time_factor", "wall_s", "stage_ms"] {
            r.as_object_mut().unwrap().remove(k);
        }
        r
    };
    let (a, b) = (run("a"), run("b"));
    assert_eq!(a, b);
    assert_eq!(a["seed"], 7);
    let c = {
        let mut r = report(&vservo(&[
            "run",
            "--seed",
            "8",
            "--seconds",
            "5",
            "--no-animation",
            "--out",
            d.join("c").to_str().unwrap(),
            "--json",
        ]));
        r.as_object_mut().unwrap().remove("wall_s");
        r
    };
    // Another seed draws another start and target offset: the side camera finds the target
    // elsewhere (the desired box is taught relative to the target, so it stays the same).
    assert_ne!(a["events"], c["events"]);
}

#[test]
fn a_malformed_scenario_names_its_file_and_line() {
    let d = tmp("bad");
    let f = d.join("bad.toml");
    std::fs::write(&f, "name = \"x\"\n[clocks]\ncamera_hz = \"thirty\"\n").unwrap();
    let o = vservo(&["run", "--scenario", f.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains(&format!("{}:3:", f.display())), "{e}");
    // An out-of-range value names the file and the key.
    std::fs::write(&f, "seconds = -2\n").unwrap();
    let e = String::from_utf8_lossy(&vservo(&["run", "--scenario", f.to_str().unwrap()]).stderr)
        .to_string();
    assert!(e.contains("bad.toml") && e.contains("seconds"), "{e}");
    let e = String::from_utf8_lossy(&vservo(&["run", "--scenario", "nope"]).stderr).to_string();
    assert!(e.contains("static, moving, moving-fast"), "{e}");
}

#[test]
fn a_predictor_that_does_not_fit_is_a_clear_error() {
    let d = tmp("model");
    let m = d.join("broken-model");
    std::fs::create_dir_all(&m).unwrap();
    std::fs::write(m.join("model.vsm"), b"not a model").unwrap();
    let o = vservo(&["run", "--predictor", m.to_str().unwrap(), "--seconds", "2"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("broken-model"), "{e}");
    let o = vservo(&["run", "--predictor", "no-such-predictor"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("no-such-predictor") && e.contains("kalman"),
        "{e}"
    );
}

#[test]
fn a_detector_that_does_not_fit_is_a_clear_error() {
    // Not a detector name nor a DETR folder.
    let o = vservo(&["run", "--detector", "no-such-detector", "--seconds", "2"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("no-such-detector") && e.contains("oracle"),
        "{e}"
    );
    // A real DETR folder (random weights of the parity fixture) runs in the loop: its boxes are
    // noise, so the run does not converge, but it finishes with a report.
    let detr =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../detect/tests/fixtures/basic_resize");
    let d = tmp("detr");
    let out = d.join("run");
    let r = report(&vservo(&[
        "run",
        "--detector",
        detr.to_str().unwrap(),
        "--seconds",
        "1",
        "--no-animation",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]));
    assert_eq!(r["detector"], "basic_resize", "{r}");
    // random weights see no bottle in the desired view: s* falls back to the ground truth's box,
    // and the report says so (`detection.teach = "auto"`)
    assert!(
        r["events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["kind"] == "teach" && e["t"] == 0.0),
        "{r}"
    );
    assert!(
        r["stage_ms"]["detect"]["calls"].as_u64().unwrap() > 0,
        "{r}"
    );
    // The same model with classes that do not include the target's.
    let other = d.join("other-classes");
    std::fs::create_dir_all(&other).unwrap();
    for f in ["model.safetensors", "preprocessor_config.json"] {
        std::fs::copy(detr.join(f), other.join(f)).unwrap();
    }
    let cfg = std::fs::read_to_string(detr.join("config.json")).unwrap();
    std::fs::write(
        other.join("config.json"),
        cfg.replace("\"bottle\"", "\"cat\""),
    )
    .unwrap();
    let o = vservo(&[
        "run",
        "--detector",
        other.to_str().unwrap(),
        "--seconds",
        "1",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("does not know the target's class"), "{e}");
    // A corrupt weights file names the file.
    let bad = d.join("bad-detr");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::copy(detr.join("config.json"), bad.join("config.json")).unwrap();
    std::fs::write(bad.join("model.safetensors"), b"not safetensors").unwrap();
    let o = vservo(&["run", "--detector", bad.to_str().unwrap(), "--seconds", "2"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("model.safetensors"), "{e}");
}

#[test]
fn a_target_that_leaves_the_view_is_recorded_as_lost_and_the_run_finishes() {
    // Once tracked, the bottle flies off sideways at 3 m/s: no arm can follow.
    let (r, out, _scratch) = run_scenario(
        "leave",
        "name = \"leave\"\nseconds = 11\n[target.motion]\nkind = \"waypoints\"\npoints = [[1.2, 3.5, 0.75]]\nspeed = 3.0\n",
    );
    assert_eq!(
        r["converged"], true,
        "it converged before the target left: {r}"
    );
    assert!(r["frames_lost"].as_u64().unwrap() > 0, "{r}");
    let events = r["events"].as_array().unwrap();
    assert!(
        events
            .iter()
            .any(|e| e["kind"] == "lost" || e["kind"] == "hold"),
        "{r}"
    );
    assert!(out.join("report.json").exists());
}

#[test]
fn a_target_lost_while_tracked_is_found_again_and_its_motion_does_not_restart() {
    // Once tracked, the bottle hops 0.6 m sideways at 4 m/s and stays there: the hand camera
    // loses it, the side camera finds it again.
    let (r, out, _scratch) = run_scenario(
        "hop",
        "name = \"hop\"\nseconds = 16\n[target.motion]\nkind = \"waypoints\"\npoints = [[1.2, 0.6, 0.75]]\nspeed = 4.0\n",
    );
    let events = r["events"].as_array().unwrap();
    let phases: Vec<(f64, &str)> = events
        .iter()
        .filter(|e| e["kind"] == "phase")
        .map(|e| (e["t"].as_f64().unwrap(), e["detail"].as_str().unwrap()))
        .collect();
    let tracks: Vec<f64> = phases
        .iter()
        .filter(|p| p.1 == "track")
        .map(|p| p.0)
        .collect();
    assert!(events.iter().any(|e| e["kind"] == "lost"), "{r}");
    assert_eq!(tracks.len(), 2, "tracked, lost, tracked again: {phases:?}");
    assert_eq!(
        phases.iter().filter(|p| p.1 == "servo").count(),
        1,
        "no second servo phase on a moving target: {phases:?}"
    );
    // the tracking phase (and the target's clock) start at the first convergence
    assert_eq!(r["time_to_converge_s"].as_f64().unwrap(), tracks[0]);
    // the target only ever moves forward along its path: no jump back to its start
    let trace: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("trace.json")).unwrap()).unwrap();
    let ys: Vec<f64> = trace["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["true_target"][1].as_f64().unwrap())
        .collect();
    assert!(
        ys.windows(2).all(|w| w[1] >= w[0] - 1e-9),
        "target y went back"
    );
    assert!(
        ys[ys.len() - 1] - ys[0] > 0.5,
        "{} → {}",
        ys[0],
        ys[ys.len() - 1]
    );
    assert!(
        r["final_error_px"].as_f64().unwrap() < 1.0,
        "tracked again: {r}"
    );
}

#[test]
fn record_writes_a_ros2_bag_and_the_same_seed_gives_the_same_bytes() {
    let d = tmp("record");
    let bag = |name: &str| {
        let path = d.join(name);
        let o = vservo(&[
            "run",
            "--seconds",
            "0.5",
            "--no-animation",
            "--out",
            d.join("run").to_str().unwrap(),
            "--record",
            path.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        // 0.5 s at 30 Hz, both ends included: 16 frames × 7 topics (joint states, tf, image,
        // camera info, depth, depth camera info, detections).
        assert!(text.contains("recorded 112 messages on 7 topics"), "{text}");
        std::fs::read(&path).unwrap()
    };
    let a = bag("a.mcap");
    assert_eq!(&a[..8], b"\x89MCAP0\r\n");
    assert_eq!(&a[a.len() - 8..], b"\x89MCAP0\r\n");
    assert!(
        a == bag("b.mcap"),
        "two runs of the same seed wrote different bags"
    );
    // A folder that cannot be written is a clear error, not a panic.
    let o = vservo(&[
        "run",
        "--seconds",
        "0.5",
        "--record",
        "/proc/no-such-dir/x.mcap",
    ]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn a_copied_binary_finds_the_committed_models_from_any_directory() {
    // The binary alone in a folder of its own, run from another one, with no models folder
    // and no VSERVO_MODELS: the models come from the copies built into it.
    let d = tmp("copied");
    let bin = d.join("bin").join("vservo");
    std::fs::create_dir_all(bin.parent().unwrap()).unwrap();
    std::fs::copy(env!("CARGO_BIN_EXE_vservo"), &bin).unwrap();
    let cwd = d.join("elsewhere");
    std::fs::create_dir_all(&cwd).unwrap();
    let o = Command::new(&bin)
        .current_dir(&cwd)
        .env_remove("VSERVO_MODELS")
        .env("VSERVO_CACHE", d.join("cache"))
        .args([
            "run",
            "--detector",
            "small-detr",
            "--predictor",
            "bilstm-kan",
            "--seconds",
            "1",
            "--no-animation",
            "--json",
        ])
        .output()
        .unwrap();
    let r = report(&o);
    assert_eq!(r["detector"], "small-detr", "{r}");
    assert_eq!(r["predictor"], "bilstm-kan", "{r}");
    // each written once to the cache, as models/<hash>/<name>/
    for m in ["small-detr", "bilstm-kan"] {
        let found = std::fs::read_dir(d.join("cache").join("models"))
            .unwrap()
            .any(|e| e.unwrap().path().join(m).is_dir());
        assert!(found, "{m} not written to the cache");
    }
    // a name that is no model is still a clear error
    let o = Command::new(&bin)
        .current_dir(&cwd)
        .args(["run", "--predictor", "no-such-model", "--seconds", "1"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("no-such-model") && e.contains("bilstm-kan"),
        "{e}"
    );
}
