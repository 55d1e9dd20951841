//! The servo node against a robot over DDS: `vservo ros sim`'s world (`live::run_sim`) is the
//! robot, `servo_node::run_servo` drives it with velocity commands from the simulator's
//! detections, both in this process but talking only through DDS.
//!
//! - `servo_centres_the_target_over_dds`: from the default scene's start (the bottle ~84 px RMS
//!   off the centred box) the node brings the box to the centre to within 1.5 px (the
//!   simulator's boxes are whole pixels) and reaches the track phase; every command was a law command or a hold, none dropped;
//! - `servo_holds_then_stops_without_a_robot`: with nobody publishing, the node holds (zero
//!   commands) and stops after `stop_after` with the reason, instead of hanging.
//!
//! DDS discovery needs multicast: ignored by default, run by `.ci/run` inside `unshare -n` (see
//! `dds_interop.rs`) with `VSERVO_ROS_DOMAIN` set, one test at a time (each runs its own robot
//! and node; in parallel on two cores they would slow each other down).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::atomic::{AtomicBool, Ordering};
use vservo_ros::config::RosConfig;
use vservo_ros::live::{SimSpec, run_sim};
use vservo_ros::servo_node::{ServoSpec, run_servo};
use vservo_run::Scenario;
use vservo_sim::World;

fn config(offset: u16) -> RosConfig {
    let domain: u16 = std::env::var("VSERVO_ROS_DOMAIN")
        .ok()
        .and_then(|d| d.parse().ok())
        .unwrap_or(42);
    RosConfig {
        domain_id: domain + offset,
        ..Default::default()
    }
}

/// The simulated robot on DDS for `seconds` of simulation (real time).
fn robot(cfg: &RosConfig, seconds: f64, stop: &AtomicBool) -> vservo_ros::live::SimSummary {
    let spec = SimSpec {
        config: cfg.clone(),
        seconds: Some(seconds),
        command_timeout: 1.0,
        ..Default::default()
    };
    run_sim(
        World::default_world(None).unwrap(),
        &spec,
        stop,
        &mut |_| {},
    )
    .unwrap()
}

#[test]
#[ignore = "needs DDS multicast: run inside `unshare -n` (see .ci/run)"]
fn servo_centres_the_target_over_dds() {
    let cfg = config(1);
    let stop = AtomicBool::new(false);
    let (sim, servo) = std::thread::scope(|scope| {
        let sim = scope.spawn(|| robot(&cfg, 12.0, &stop));
        let servo = scope.spawn(|| {
            let mut sc = Scenario::preset("static").unwrap();
            // The simulator's boxes are whole pixels: the last pixel comes and goes.
            sc.phases.converged_px = 1.5;
            let mut spec = ServoSpec::new(sc);
            spec.config = cfg.clone();
            // It converges in about 2 s; 3 s more of holding the target in the track phase.
            spec.seconds = Some(5.0);
            let s = run_servo(&spec, &stop).unwrap();
            // The robot stops once the last commands in flight had time to arrive.
            std::thread::sleep(std::time::Duration::from_millis(300));
            stop.store(true, Ordering::Relaxed);
            s
        });
        (sim.join().unwrap(), servo.join().unwrap())
    });
    eprintln!(
        "servo: {}",
        serde_json::to_string_pretty(&servo).unwrap_or_default()
    );
    eprintln!("sim: {} commands, {} holds", sim.commands, sim.holds);
    assert!(servo.stopped.is_none(), "{:?}", servo.stopped);
    assert!(servo.commands > 50, "{} commands", servo.commands);
    assert!(
        servo.first_error_px.unwrap() > 50.0,
        "starts off centre: {:?}",
        servo.first_error_px
    );
    let last = servo.final_error_px.unwrap();
    assert!(last <= 1.5, "final error {last} px");
    assert!(servo.converged_after_s.is_some(), "reached the track phase");
    assert_eq!(servo.dropped, 0);
    assert_eq!(sim.bad_commands, 0);
    // Reliable loopback loses nothing: every command sent is applied (296 of 296 measured),
    // but for at most the two in flight when the servo node stops.
    assert!(
        servo.commands.saturating_sub(sim.commands) <= 2,
        "{} of {} commands applied",
        sim.commands,
        servo.commands
    );
    assert!(servo.latency_ms.count as u64 == servo.commands);
}

#[test]
#[ignore = "needs DDS multicast: run inside `unshare -n` (see .ci/run)"]
fn servo_holds_then_stops_without_a_robot() {
    let mut spec = ServoSpec::new(Scenario::preset("static").unwrap());
    spec.config = config(2);
    spec.hold_after = 0.2;
    spec.stop_after = 1.0;
    let s = run_servo(&spec, &AtomicBool::new(false)).unwrap();
    let why = s.stopped.expect("stops");
    assert!(why.contains("no joint states"), "{why}");
    assert_eq!(s.commands, 0);
    // One hold a control period from `hold_after` until the stop at `stop_after`: 16 here
    // (counted, not timed: the count follows from the watchdog's period; ±1 at either end).
    let period = spec.scenario.clocks.control_period;
    let want = ((spec.stop_after - spec.hold_after) / period).round() as u64;
    assert!(
        s.holds.abs_diff(want) <= 2,
        "{} holds, {want} expected",
        s.holds
    );
}

#[test]
#[ignore = "needs DDS multicast: run inside `unshare -n` (see .ci/run)"]
fn latency_bench_answers_every_frame() {
    let mut spec = ServoSpec::new(Scenario::preset("static").unwrap());
    spec.config = config(3);
    let r = vservo_ros::bench::latency_bench(World::default_world(None).unwrap(), &spec, 60, 30.0)
        .unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&r.end_to_end).unwrap());
    assert_eq!(r.frames, 60);
    assert!(r.answered >= 55, "{} of 60 frames answered", r.answered);
    let l = r.end_to_end;
    assert!(l.median_ms > 0.0 && l.median_ms <= l.p99_ms && l.p99_ms <= l.max_ms);
    assert!(
        r.in_node.median_ms <= l.median_ms,
        "the node's share is part of the round trip"
    );
}

#[test]
#[ignore = "needs DDS multicast: run inside `unshare -n` (see .ci/run)"]
fn trajectory_commands_and_servo_outputs_reach_a_subscriber() {
    use vservo_ros::msg::geometry_msgs::TwistStamped;
    use vservo_ros::msg::std_msgs::Float64MultiArray;
    use vservo_ros::msg::trajectory_msgs::JointTrajectory;
    use vservo_ros::node::DdsNode;
    use vservo_ros::servo_node::CommandKind;
    use vservo_ros::sim::TopicClass;
    let cfg = config(4);
    let stop = AtomicBool::new(false);
    let mut node = DdsNode::new("vservo_test_listener", &cfg).unwrap();
    let t = cfg.topics.clone();
    let traj = node
        .subscribe::<JointTrajectory>(&t.trajectory_command, TopicClass::Command)
        .unwrap();
    let twist = node
        .subscribe::<TwistStamped>(&t.camera_twist, TopicClass::State)
        .unwrap();
    let error = node
        .subscribe::<Float64MultiArray>(&t.feature_error, TopicClass::State)
        .unwrap();
    let (mut trajs, mut twists, mut errors) = (Vec::new(), 0, Vec::new());
    std::thread::scope(|scope| {
        scope.spawn(|| robot(&cfg, 4.0, &stop));
        scope.spawn(|| {
            let mut spec = ServoSpec::new(Scenario::preset("static").unwrap());
            spec.config = cfg.clone();
            spec.command = CommandKind::Trajectory;
            spec.seconds = Some(3.0);
            run_servo(&spec, &stop).unwrap()
        });
        let t0 = std::time::Instant::now();
        while t0.elapsed().as_secs_f64() < 3.5 {
            while let Ok(Some(m)) = traj.try_take() {
                trajs.push(m);
            }
            while let Ok(Some(_)) = twist.try_take() {
                twists += 1;
            }
            while let Ok(Some(m)) = error.try_take() {
                errors.push(m);
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
    });
    assert!(trajs.len() > 10, "{} trajectories", trajs.len());
    let chain = vservo_robot::Chain::er20_1780(0.104).unwrap();
    let names: Vec<String> = chain.joints().iter().map(|j| j.name.clone()).collect();
    for m in &trajs {
        assert_eq!(m.joint_names, names);
        assert_eq!(m.points.len(), 1);
        let p = &m.points[0];
        assert_eq!((p.positions.len(), p.velocities.len()), (6, 6));
        assert!(
            p.positions
                .iter()
                .chain(&p.velocities)
                .all(|v| v.is_finite())
        );
        assert_eq!(
            p.time_from_start.seconds(),
            0.05,
            "one control period ahead"
        );
    }
    assert!(
        trajs
            .iter()
            .any(|m| m.points[0].velocities.iter().any(|v| *v != 0.0))
    );
    assert!(twists >= trajs.len() / 2, "{twists} twists");
    assert!(!errors.is_empty() && errors.iter().all(|e| e.data.len() == 8));
}

#[test]
#[ignore = "needs DDS multicast: run inside `unshare -n` (see .ci/run)"]
fn a_detr_node_takes_the_fragmented_images() {
    // The parity fixture's random-weight DETR: it runs on every image it takes but does not find
    // the target, so the node holds, then stops, and says why.
    use vservo_ros::servo_node::NodeDetector;
    let cfg = config(5);
    let stop = AtomicBool::new(false);
    let fixture = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../detect/tests/fixtures/basic_resize");
    let s = std::thread::scope(|scope| {
        scope.spawn(|| robot(&cfg, 4.0, &stop));
        let servo = scope.spawn(|| {
            let mut spec = ServoSpec::new(Scenario::preset("static").unwrap());
            spec.config = cfg.clone();
            spec.detector = NodeDetector::Detr(fixture.clone());
            spec.stop_after = 2.5;
            let s = run_servo(&spec, &stop).unwrap();
            stop.store(true, Ordering::Relaxed);
            s
        });
        servo.join().unwrap()
    });
    assert!(s.frames > 5, "{} images taken", s.frames);
    assert_eq!(s.bad_messages, 0);
    assert_eq!(s.commands, 0);
    assert!(s.holds > 0);
    let why = s.stopped.expect("stops without the target");
    assert!(why.contains("detections of the target"), "{why}");
}

/// Payloads of `M`'s type name that are not an `M` (issue 32 item 11): empty, a huge string or
/// sequence length, seeded random bytes, a valid message cut short. Each one checked here to
/// be refused by vservo's decoder, so that the test's premise holds.
fn garbage<M: vservo_ros::Message>(valid: &M, seed: u64) -> Vec<Vec<u8>> {
    let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut random = |n: usize| -> Vec<u8> {
        (0..n)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x >> 56) as u8
            })
            .collect()
    };
    let whole = vservo_ros::cdr::encode(valid).unwrap();
    let header = whole[..4].to_vec();
    let mut out = vec![
        header.clone(),
        [header.clone(), vec![0xff; 12]].concat(),
        [
            header.clone(),
            vec![0, 0, 0, 0, 0, 0, 0, 0, 0xf0, 0xff, 0xff, 0x7f],
        ]
        .concat(),
        whole[..whole.len() / 2].to_vec(),
    ];
    for n in [4, 40, 200] {
        let mut r = random(n);
        r[0] = 0xff; // no string or sequence of this length fits
        r[3] = 0xff;
        out.push([header.clone(), r].concat());
    }
    for p in &out {
        assert!(vservo_ros::cdr::decode::<M>(p).is_err(), "{p:?} decodes");
    }
    out
}

#[test]
#[ignore = "needs DDS multicast: run inside `unshare -n` (see .ci/run)"]
fn servo_keeps_serving_through_garbage() {
    // A third participant publishes undecodable samples of the right type names on every topic
    // the node subscribes to, and decodable but unusable ones (NaN joints, a camera without
    // intrinsics, a depth image in the wrong encoding), all the while the robot runs: the node
    // still converges, counts every bad sample that reached it and keeps serving.
    use vservo_ros::Message;
    use vservo_ros::msg::builtin_interfaces::Time;
    use vservo_ros::msg::sensor_msgs::{CameraInfo, Image, JointState};
    use vservo_ros::msg::std_msgs::{Float64MultiArray, Header};
    use vservo_ros::msg::vision_msgs::Detection2DArray;
    use vservo_ros::node::DdsNode;
    use vservo_ros::sim::{Outgoing, Sink, TopicClass};
    let cfg = config(6);
    let t = cfg.topics.clone();
    let header = || Header::new(Time::default(), "hand_camera_optical_frame");
    let nan_joints = JointState {
        header: header(),
        name: (1..=6).map(|i| format!("joint_{i}")).collect(),
        position: vec![f64::NAN; 6],
        velocity: Vec::new(),
        effort: Vec::new(),
    };
    let blind = CameraInfo {
        header: header(),
        width: 640,
        height: 480,
        ..Default::default()
    };
    let wrong_depth = Image {
        header: header(),
        height: 2,
        width: 2,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 6,
        data: vec![0; 12],
    };
    let detections = Detection2DArray {
        header: header(),
        detections: Vec::new(),
    };
    let mut samples: Vec<Outgoing> = Vec::new();
    let mut add = |topic: &str, class, payloads: Vec<Vec<u8>>, def| {
        for payload in payloads {
            samples.push(Outgoing {
                topic: topic.to_string(),
                def,
                class,
                stamp: Time::default(),
                payload,
            });
        }
    };
    let cam = &t.hand_camera;
    let state = TopicClass::State;
    add(
        &t.joint_states,
        state,
        garbage(&nan_joints, 1),
        JointState::DEF,
    );
    add(&cam.camera_info, state, garbage(&blind, 2), CameraInfo::DEF);
    add(
        &cam.depth,
        TopicClass::Image,
        garbage(&wrong_depth, 3),
        Image::DEF,
    );
    add(
        &t.detections,
        state,
        garbage(&detections, 4),
        Detection2DArray::DEF,
    );
    let unusable = [
        Outgoing::new(&t.joint_states, state, Time::default(), &nan_joints).unwrap(),
        Outgoing::new(&cam.camera_info, state, Time::default(), &blind).unwrap(),
        Outgoing::new(&cam.depth, TopicClass::Image, Time::default(), &wrong_depth).unwrap(),
    ];
    samples.extend(unusable);
    let stop = AtomicBool::new(false);
    let (servo, sent) = std::thread::scope(|scope| {
        scope.spawn(|| robot(&cfg, 12.0, &stop));
        let servo = scope.spawn(|| {
            let mut sc = Scenario::preset("static").unwrap();
            sc.phases.converged_px = 1.5;
            let mut spec = ServoSpec::new(sc);
            spec.config = cfg.clone();
            spec.seconds = Some(10.0);
            run_servo(&spec, &stop).unwrap()
        });
        let mut peer = DdsNode::new("vservo_test_garbage", &cfg).unwrap();
        for s in &samples {
            peer.advertise(&s.topic, s.def, s.class).unwrap();
        }
        // Reliable and volatile: only what is sent after the node's readers matched ours reaches
        // it. ros2-client's subscription_count needs a spinner this node does not have, so the
        // node's first output means discovery is done (its endpoints are announced together).
        let outputs = peer
            .subscribe::<Float64MultiArray>(&t.feature_error, TopicClass::State)
            .unwrap();
        let t0 = std::time::Instant::now();
        while !matches!(outputs.try_take(), Ok(Some(_))) {
            assert!(t0.elapsed().as_secs_f64() < 8.0, "the node never published");
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        std::thread::sleep(std::time::Duration::from_millis(1500));
        let mut sent = 0_u64;
        for round in 0..20 {
            for s in &samples {
                peer.send(s).unwrap();
                sent += 1;
            }
            std::thread::sleep(std::time::Duration::from_millis(if round < 10 {
                50
            } else {
                300
            }));
        }
        // The last round had 300 ms to arrive; node and robot stop (the node's 10 s are a bound).
        stop.store(true, Ordering::Relaxed);
        (servo.join().unwrap(), sent)
    });
    eprintln!(
        "servo: {}",
        serde_json::to_string_pretty(&servo).unwrap_or_default()
    );
    assert!(servo.stopped.is_none(), "{:?}", servo.stopped);
    let last = servo.final_error_px.unwrap();
    assert!(last <= 1.5, "final error {last} px");
    assert!(servo.converged_after_s.is_some(), "reached the track phase");
    assert_eq!(servo.dropped, 0);
    // Every bad sample is counted once and nothing of the robot's: reliable loopback loses
    // none, but a first-round sample may still beat the endpoints' matching (620 of 620 counted
    // with the 1.5 s wait, 616 with 0.5 s).
    let round = samples.len() as u64;
    assert!(
        servo.bad_messages <= sent && servo.bad_messages + round >= sent,
        "{} bad messages counted, {sent} sent",
        servo.bad_messages
    );
}
