//! `vservo run`: the closed loop, one run or the benchmark suite.

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use vservo_run::suite::{Shard, SuiteConfig};
use vservo_run::{DetectorChoice, Observer, PredictorChoice, RunSpec, Scenario};

/// The closed loop: camera → detector → box features → IBVS law → joints, with prediction.
///
/// The arm retracts to a viewing pose, the side camera finds the target, the arm turns the hand
/// camera to it, servoes until the target's box matches the desired box (taught at the desired
/// view), then tracks it while it moves. By default the committed DETR (small-detr) sees every
/// frame, its boxes refined on the depth image, as in the paper's loop; `--detector oracle`
/// reads the renderer's ground truth instead (fast, exact). Writes a run folder: report.json, trace.json, PNG plots
/// (error, twist, joints, image paths, prediction) and hand_side.png (animated).
///
/// Examples:
///   vservo run                                     # static target, the committed DETR
///   vservo run --detector oracle                   # the renderer's ground truth instead
///   vservo run --scenario moving --predictor kalman --latency 2 --out out/moving
///   vservo run --detector small-detr --latency auto # the learned detector, its time as delay
///   vservo run --record out/run.mcap               # also a ROS 2 bag (Foxglove, rerun, ros2 bag)
///   vservo run --suite --seeds 3 --out out/suite   # the benchmark matrix (suite.md, suite.json)
///   vservo run --suite --shard 2/8 --out out/s2    # one slice of it, for a cluster job array
///   vservo run --merge out/s1 out/s2 … --out out/suite
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct RunArgs {
    /// Scenario: a preset (static, moving, moving-fast) or a TOML file.
    #[arg(long, default_value = "static")]
    scenario: String,
    /// Detector: small-detr (the committed servo detector, trained here from scratch and built
    /// into vservo; how well it does: docs/results/detection.md), any DETR folder in Hugging
    /// Face layout, or oracle (renderer ground truth with the scenario's corruption). A DETR
    /// looks where the target is: a window around it while servoing, native-resolution tiles
    /// when the side camera searches (`[detection.roi]` of the scenario); its boxes are refined
    /// on the depth image (`[detection.refine]`).
    #[arg(long, default_value = "small-detr")]
    detector: String,
    /// Predictor: none, hold, const-vel, const-acc, kalman, ridge, bilstm-kan (models/), or a
    /// model folder.
    #[arg(long, default_value = "none")]
    predictor: String,
    /// Frames between a frame's capture and its detection reaching the law (overrides the
    /// scenario), or `auto`: the detector's measured time per frame in camera frames, rounded up
    /// (so a slow detector shows its cost in the loop).
    #[arg(long, value_parser = parse_latency)]
    latency: Option<Latency>,
    /// Simulated seconds (overrides the scenario).
    #[arg(long)]
    seconds: Option<f64>,
    /// Seed of the start configuration, the target's offset and its trajectory.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long, default_value = "out/run")]
    out: PathBuf,
    /// Folder to look for named models in first (small-detr, bilstm-kan, …); then
    /// $VSERVO_MODELS, then the copies built into vservo.
    #[arg(long)]
    models: Option<PathBuf>,
    /// Also record the run as a ROS 2 bag (MCAP): joint states, tf, the hand camera's image,
    /// depth and camera info, and the detections, per camera frame, stamped in simulation time.
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Skip the animation (faster).
    #[arg(long)]
    no_animation: bool,
    /// Print the report as JSON instead of the summary.
    #[arg(long)]
    json: bool,
    /// Print the scenario as TOML and exit (a file to start from).
    #[arg(long)]
    print_scenario: bool,
    /// Run the benchmark matrix instead of one run.
    #[arg(long)]
    suite: bool,
    /// Seeds per combination in the suite (the static convergence row runs max(20, this)).
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Suite scenarios (comma-separated presets or files; default all presets).
    #[arg(long, value_delimiter = ',')]
    scenarios: Vec<String>,
    /// Suite latencies in frames (default 0,1,2,4).
    #[arg(long, value_delimiter = ',')]
    latencies: Vec<u32>,
    /// Suite predictors (default none,hold,const-vel,kalman,ridge and bilstm-kan when present).
    #[arg(long, value_delimiter = ',')]
    predictors: Vec<String>,
    /// Suite detectors over the whole matrix (comma-separated: oracle, small-detr, DETR
    /// folders). Default: oracle and small-detr (when present); `--detectors oracle` is about
    /// ten times faster.
    #[arg(long, value_delimiter = ',')]
    detectors: Vec<String>,
    /// Seeds of the static convergence row (predictor none).
    #[arg(long, default_value_t = 20)]
    static_seeds: u64,
    /// Run only slice K of N of the suite (1-based), e.g. 2/8.
    #[arg(long)]
    shard: Option<String>,
    /// Merge the suite.json of these folders into one table (written to --out).
    #[arg(long, num_args = 1..)]
    merge: Vec<PathBuf>,
}

fn bar(len: u64, unit: &str) -> ProgressBar {
    let pb = ProgressBar::new(len).with_style(
        ProgressStyle::with_template(&format!(
            "{{bar:40}} {{pos}}/{{len}} {unit} ({{elapsed}}, eta {{eta}})"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    if std::env::var_os("CI").is_some() {
        pb.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    pb
}

/// Runs the command.
pub fn run(a: RunArgs) -> anyhow::Result<()> {
    if !a.merge.is_empty() {
        let res = vservo_run::suite::merge_folders(&a.merge, &a.out)?;
        crate::out::text(&format!(
            "merged {} cases into {} ({} rows)\n",
            res.cases.len(),
            a.out.join("suite.md").display(),
            res.rows.len()
        ))?;
        return Ok(());
    }
    if a.suite {
        let mut cfg = SuiteConfig::standard(a.models.as_deref());
        cfg.seeds = a.seeds;
        cfg.static_seeds = a.static_seeds;
        if !a.scenarios.is_empty() {
            cfg.scenarios = a.scenarios.clone();
        }
        if !a.latencies.is_empty() {
            cfg.latencies = a.latencies.clone();
        }
        if !a.predictors.is_empty() {
            cfg.predictors = a
                .predictors
                .iter()
                .map(|p| PredictorChoice::parse(p, a.models.as_deref()))
                .collect::<Result<_, _>>()?;
        }
        if !a.detectors.is_empty() {
            cfg.detectors = a
                .detectors
                .iter()
                .map(|d| DetectorChoice::parse(d, a.models.as_deref()))
                .collect::<Result<_, _>>()?;
            cfg.probe_detectors.clear();
        }
        let shard = a.shard.as_deref().map(Shard::parse).transpose()?;
        let pb = bar(0, "runs");
        let res = vservo_run::suite::suite_to_folder(&cfg, shard, &a.out, &|d, n| {
            pb.set_length(n as u64);
            pb.set_position(d as u64);
        })?;
        pb.finish_and_clear();
        crate::out::text(&format!(
            "{} runs ({} failed) → {} and suite.json\n",
            res.cases.len(),
            res.cases.iter().filter(|c| c.report.is_none()).count(),
            a.out.join("suite.md").display()
        ))?;
        return Ok(());
    }
    let mut scenario = Scenario::load(&a.scenario)?;
    match a.latency {
        Some(Latency::Frames(l)) => {
            scenario.clocks.latency_frames = l;
            scenario.clocks.latency_auto = false;
        }
        Some(Latency::Auto) => scenario.clocks.latency_auto = true,
        None => {}
    }
    if let Some(s) = a.seconds {
        scenario.seconds = s;
    }
    scenario.validate()?;
    if a.print_scenario {
        return crate::out::text(&scenario.to_toml()?);
    }
    let spec = RunSpec {
        predictor: PredictorChoice::parse(&a.predictor, a.models.as_deref())?,
        detector: DetectorChoice::parse(&a.detector, a.models.as_deref())?,
        scenario,
        seed: a.seed,
        animate: !a.no_animation,
    };
    let pb = bar(
        (spec.scenario.seconds * 10.0).round() as u64,
        "× 0.1 s simulated",
    );
    let mut bag = a
        .record
        .as_ref()
        .map(|p| {
            vservo_ros::run_bag::RunBag::create(p, vservo_ros::config::RosConfig::default().topics)
        })
        .transpose()?;
    let mut none = vservo_run::NoObserver;
    let observer: &mut dyn Observer = match bag.as_mut() {
        Some(b) => b,
        None => &mut none,
    };
    let (report, files) = vservo_run::run_to_folder_observed(
        &spec,
        &a.out,
        &mut |t, _| {
            pb.set_position((t * 10.0) as u64);
        },
        observer,
    )?;
    pb.finish_and_clear();
    let recorded = bag.map(|b| b.finish()).transpose()?;
    if a.json {
        return crate::out::json(&report);
    }
    let mut text = format!(
        "{}\n  wrote {} files to {}\n",
        report.summary(),
        files.len(),
        a.out.display()
    );
    if let Some(r) = recorded {
        text.push_str(&format!(
            "  recorded {} messages on {} topics ({} bytes) to {}\n",
            r.messages.values().sum::<u64>(),
            r.messages.len(),
            r.bytes,
            r.path.display()
        ));
    }
    crate::out::text(&text)
}

/// `--latency`: frames or `auto`.
#[derive(Debug, Clone, Copy)]
enum Latency {
    Frames(u32),
    Auto,
}

fn parse_latency(s: &str) -> Result<Latency, String> {
    if s == "auto" {
        return Ok(Latency::Auto);
    }
    s.parse()
        .map(Latency::Frames)
        .map_err(|_| format!("{s:?} is neither a number of frames nor `auto`"))
}
