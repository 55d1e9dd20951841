#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

//! End-to-end tests of `vservo ros …` that need no network: recording the simulator to a bag,
//! the settings round trip, bad input.

use std::process::{Command, Output};

fn vservo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(args)
        .output()
        .expect("vservo runs")
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("vservo-roscli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn sim_records_a_bag_offline() {
    let d = tmp("record");
    let bag = d.join("sim.mcap");
    let o = vservo(&[
        "ros",
        "sim",
        "--no-dds",
        "--seconds",
        "0.2",
        "--real-time-factor",
        "0",
        "--record",
        bag.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["steps"], 6);
    assert_eq!(v["record"]["messages"]["/camera/hand/image_raw"], 6);
    let bytes = std::fs::read(&bag).unwrap();
    assert_eq!(&bytes[..8], b"\x89MCAP0\r\n");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn config_round_trip_and_bad_input() {
    let d = tmp("config");
    let o = vservo(&["ros", "sim", "--print-config", "--domain", "17"]);
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.contains("domain_id = 17"), "{text}");
    let path = d.join("ros.toml");
    std::fs::write(&path, text.replace("\"/tf\"", "\"tf\"")).unwrap();
    let o = vservo(&[
        "ros",
        "sim",
        "--config",
        path.to_str().unwrap(),
        "--print-config",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("topics.tf") && err.contains("absolute"),
        "{err}"
    );
    let o = vservo(&["ros", "sim", "--no-dds"]);
    assert_eq!(o.status.code(), Some(2));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn servo_refuses_bad_choices_before_touching_dds() {
    let o = vservo(&["ros", "servo", "--detector", "oracle"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("ground truth") && e.contains("topic"), "{e}");
    let o = vservo(&["ros", "servo", "--command", "effort"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("velocity, trajectory or twist"));
    let o = vservo(&["ros", "servo", "--desired-scale=-1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("scale"));
    let o = vservo(&["ros", "servo", "--joint-topic", "joints"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("absolute"));
    // The scenario file's own [ros] section is read (here: an invalid domain id).
    let d = tmp("servo-scenario");
    let f = d.join("s.toml");
    std::fs::write(&f, "name = \"mine\"\n[ros]\ndomain_id = 300\n").unwrap();
    let o = vservo(&["ros", "servo", "--scenario", f.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("domain_id") && e.contains("300"), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}
