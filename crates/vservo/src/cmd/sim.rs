//! `vservo sim …`: the embedded simulator.

use crate::out;
use anyhow::{Context, bail};
use clap::{Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use vservo_robot::math::JointVec;
use vservo_sim::{CameraId, SceneConfig, World, voc};

/// A camera, for --camera.
#[derive(Copy, Clone, Debug, ValueEnum)]
pub enum CameraArg {
    /// Eye-in-hand, on the flange.
    Hand,
    /// Fixed side camera.
    Side,
}

impl From<CameraArg> for CameraId {
    fn from(c: CameraArg) -> Self {
        match c {
            CameraArg::Hand => CameraId::Hand,
            CameraArg::Side => CameraId::Side,
        }
    }
}

/// `vservo sim` subcommands.
#[derive(Subcommand)]
pub enum SimCommand {
    /// Renders one RGB-D frame of a scene (the built-in one by default).
    ///
    /// Example: vservo sim render --camera side --out side.png --depth side-depth.png
    Render {
        /// Scene file (TOML); `vservo sim scene --out FILE` writes the default to start from.
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Joint angles q1,…,q6 (rad; degrees with --deg), instead of the scene's.
        #[arg(long, allow_hyphen_values = true, value_name = "Q")]
        q: Option<String>,
        /// Angles in degrees.
        #[arg(long)]
        deg: bool,
        /// Time at which moving objects are placed (s).
        #[arg(long, default_value_t = 0.0)]
        time: f64,
        /// Which camera.
        #[arg(long, value_enum, default_value = "hand")]
        camera: CameraArg,
        /// Colour image (PNG).
        #[arg(long)]
        out: PathBuf,
        /// Depth image: 16-bit PNG in millimetres (0 = no return).
        #[arg(long)]
        depth: Option<PathBuf>,
        /// Print the ground truth (boxes, visible fractions, poses) as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Plays a scene for T seconds at the cameras' rate: frames of both views and an animated PNG.
    Play {
        /// Scene file (TOML); the built-in scene when absent.
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Duration (s).
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Output folder: hand/NNNNN.png, side/NNNNN.png, play.png (APNG of both views).
        #[arg(long)]
        out: PathBuf,
    },
    /// Writes a PASCAL VOC style detection data set of random workbench scenes.
    Dataset {
        /// Number of images.
        #[arg(long, default_value_t = 500)]
        images: usize,
        /// Random seed (identical output for any thread count).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder (JPEGImages/, Annotations/, ImageSets/Main/).
        #[arg(long)]
        out: PathBuf,
        /// Lossless PNG images (`<id>.png`) instead of JPEG of quality 95 (`<id>.jpg`, what
        /// torchvision's and detectron2's VOC loaders open).
        #[arg(long)]
        png: bool,
        /// Fraction of the images seen from close up (0.4-1.1 m from one table object), as the
        /// hand camera sees its target while servoing; 0 keeps the data sets of earlier versions.
        #[arg(long, default_value_t = 0.0)]
        close_views: f64,
        /// Domain randomisation: floor, table and background colours, lights, object sizes
        /// (±30 %) and textures, 0-3 unannotated distractors, pixel noise (vservo_sim::voc).
        #[arg(long)]
        randomize: bool,
    },
    /// Writes the built-in scene as TOML, a starting point for your own.
    Scene {
        /// Output file.
        #[arg(long)]
        out: PathBuf,
    },
}

fn load(scene: Option<&Path>) -> anyhow::Result<World> {
    Ok(vservo_run::target::load_world(scene)?)
}

/// Runs one `vservo sim` command.
pub fn run(cmd: SimCommand) -> anyhow::Result<()> {
    match cmd {
        SimCommand::Render {
            scene,
            q,
            deg,
            time,
            camera,
            out: path,
            depth,
            json,
        } => {
            let mut world = load(scene.as_deref())?;
            if let Some(q) = q {
                let v = crate::args::floats(&q, 6, "--q")?;
                let k = if deg { 1f64.to_radians() } else { 1.0 };
                world
                    .set_joints(&(JointVec::from_column_slice(&v) * k))
                    .context("--q")?;
            }
            world.set_time(time)?;
            let shot = vservo_sim::play::snapshot(
                &mut world,
                CameraId::from(camera),
                &path,
                depth.as_deref(),
            )?;
            if json {
                return out::json(&shot);
            }
            let mut s = format!(
                "wrote {} ({}×{})\n",
                path.display(),
                shot.width,
                shot.height
            );
            for t in &shot.objects {
                match t.bbox {
                    Some(b) => {
                        s += &format!(
                            "  {:<12} {:<12} box [{}, {}, {}, {}] px, {:>5.1}% visible, Z {:.3} m\n",
                            t.name,
                            t.class,
                            b[0],
                            b[1],
                            b[2],
                            b[3],
                            100.0 * t.visible_fraction,
                            t.c_t_o[2]
                        )
                    }
                    None => s += &format!("  {:<12} {:<12} not visible\n", t.name, t.class),
                }
            }
            out::text(&s)
        }
        SimCommand::Play {
            scene,
            seconds,
            out: dir,
        } => {
            if !(seconds > 0.0 && seconds.is_finite()) {
                bail!("--seconds must be positive, got {seconds}");
            }
            let mut world = load(scene.as_deref())?;
            let bar = ProgressBar::new(0).with_style(
                ProgressStyle::with_template(
                    "{spinner} rendering {pos}/{len} frames [{elapsed_precise}] {wide_bar}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            let summary = vservo_sim::play::play(&mut world, seconds, &dir, &|done, total| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
            })?;
            bar.finish_and_clear();
            let n = summary.frames;
            out::text(&format!(
                "wrote {n} frames of each camera under {} and the animation {}\n",
                dir.display(),
                summary.animation.display()
            ))
        }
        SimCommand::Dataset {
            images,
            seed,
            out: dir,
            png,
            close_views,
            randomize,
        } => {
            if images == 0 {
                bail!("--images must be at least 1");
            }
            let bar = ProgressBar::new(images as u64).with_style(
                ProgressStyle::with_template("{spinner} rendering {pos}/{len} images [{elapsed_precise}, eta {eta}] {wide_bar}").unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            let cfg = voc::DatasetConfig {
                images,
                seed,
                format: if png {
                    voc::ImageFormat::Png
                } else {
                    voc::ImageFormat::Jpeg
                },
                variation: voc::Variation {
                    close_views,
                    domain_randomization: randomize,
                },
            };
            let summary = voc::write_dataset(&dir, &cfg, &|_| bar.inc(1))?;
            bar.finish_and_clear();
            let per: Vec<String> = summary
                .objects
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect();
            out::text(&format!(
                "wrote {} images to {} (train/val/test {}/{}/{}); objects: {}; difficult {}\n",
                summary.images,
                dir.display(),
                summary.split[0],
                summary.split[1],
                summary.split[2],
                per.join(", "),
                summary.difficult
            ))
        }
        SimCommand::Scene { out: path } => {
            vservo_io::write_atomic(&path, SceneConfig::default().to_toml()?.as_bytes())?;
            out::text(&format!("wrote {}\n", path.display()))
        }
    }
}
