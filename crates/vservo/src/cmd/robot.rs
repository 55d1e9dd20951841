//! `vservo robot …`: kinematics of the arm.

use crate::args::{floats, non_negative};
use crate::out;
use anyhow::{Context, bail};
use clap::{Args, Subcommand, ValueEnum};
use serde::Serialize;
use std::path::PathBuf;
use vservo_robot::math::{JointVec, Pose, Vec3, pose_from_tu, pose_rows, tu_of};
use vservo_robot::{Chain, Frame, workspace};

/// Which robot, and what hangs on its flange.
#[derive(Args, Debug, Clone)]
pub struct RobotArgs {
    /// A preset (er20-1780) or a URDF file of a six-revolute-joint arm.
    #[arg(long, default_value = "er20-1780", value_name = "NAME|FILE.urdf")]
    pub robot: String,
    /// Flange offset d6 of the ER20 preset (m): 0.104 in the paper, 0.124 in ESTUN's URDF.
    #[arg(long, default_value_t = 0.104, value_parser = non_negative, allow_negative_numbers = true)]
    pub d6: f64,
    /// URDF only: the link to treat as the flange (default: followed from the root).
    #[arg(long, value_name = "LINK")]
    pub tip: Option<String>,
    /// Flange-to-tool transform x,y,z,tux,tuy,tuz (m, rad; degrees with --deg).
    #[arg(long, allow_hyphen_values = true, value_name = "POSE")]
    pub tool: Option<String>,
    /// Flange-to-camera transform x,y,z,tux,tuy,tuz (default 0.08,0,0.04,0,0,0).
    #[arg(long, allow_hyphen_values = true, value_name = "POSE")]
    pub camera: Option<String>,
    /// Angles on the command line and in the output are in degrees.
    #[arg(long, global = true)]
    pub deg: bool,
}

impl RobotArgs {
    /// The chain these flags describe.
    pub fn chain(&self) -> anyhow::Result<Chain> {
        let mut chain = Chain::load(&self.robot, self.d6, self.tip.as_deref())?;
        if let Some(t) = &self.tool {
            chain = chain.with_tool(self.pose(t, "--tool")?);
        }
        if let Some(c) = &self.camera {
            chain = chain.with_camera(self.pose(c, "--camera")?);
        }
        Ok(chain)
    }

    /// Parses `x,y,z,tux,tuy,tuz`, θu in degrees when `--deg`.
    pub fn pose(&self, s: &str, what: &str) -> anyhow::Result<Pose> {
        let v = floats(s, 6, what)?;
        let k = self.angle_in();
        Ok(pose_from_tu(
            Vec3::new(v[0], v[1], v[2]),
            Vec3::new(v[3], v[4], v[5]) * k,
        ))
    }

    /// Parses six joint angles.
    pub fn joints(&self, s: &str, what: &str) -> anyhow::Result<JointVec> {
        Ok(JointVec::from_column_slice(&floats(s, 6, what)?) * self.angle_in())
    }

    fn angle_in(&self) -> f64 {
        if self.deg { 1f64.to_radians() } else { 1.0 }
    }

    fn angle_out(&self) -> f64 {
        if self.deg { 1f64.to_degrees() } else { 1.0 }
    }
}

/// A frame on the flange, for --frame.
#[derive(Copy, Clone, Debug, ValueEnum)]
pub enum FrameArg {
    /// The flange (DH frame 6).
    Flange,
    /// The tool centre point.
    Tool,
    /// The eye-in-hand camera.
    Camera,
}

impl From<FrameArg> for Frame {
    fn from(f: FrameArg) -> Self {
        match f {
            FrameArg::Flange => Frame::Flange,
            FrameArg::Tool => Frame::Tool,
            FrameArg::Camera => Frame::Camera,
        }
    }
}

/// The frame a Jacobian is expressed in.
#[derive(Copy, Clone, Debug, ValueEnum)]
pub enum Expressed {
    /// The base frame (roboticstoolbox `jacob0`).
    Base,
    /// The chosen frame itself (`jacobe` for the flange).
    Local,
}

/// `vservo robot` subcommands.
#[derive(Subcommand)]
pub enum RobotCommand {
    /// Forward kinematics: the 4×4 pose of a frame for joint angles q.
    ///
    /// Example: vservo robot fk --q 0,0,0,0,0,0   (flange at 1.084, 0, 1.430 m)
    Fk {
        /// Joint angles q1,…,q6.
        #[arg(long, allow_hyphen_values = true, value_name = "Q")]
        q: String,
        /// Frame to report.
        #[arg(long, value_enum, default_value = "flange")]
        frame: FrameArg,
        /// Also print every link frame 1…6.
        #[arg(long)]
        links: bool,
        /// One line of JSON instead of text.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        robot: RobotArgs,
    },
    /// The 6×6 geometric Jacobian (rows vx vy vz wx wy wz), manipulability and condition number.
    Jacobian {
        /// Joint angles q1,…,q6.
        #[arg(long, allow_hyphen_values = true, value_name = "Q")]
        q: String,
        /// Frame whose velocity the Jacobian gives.
        #[arg(long, value_enum, default_value = "flange")]
        frame: FrameArg,
        /// Frame the rows are expressed in.
        #[arg(long, value_enum, default_value = "base")]
        expressed: Expressed,
        /// One line of JSON instead of text.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        robot: RobotArgs,
    },
    /// Inverse kinematics of a flange pose in the base frame.
    ///
    /// Analytic (all 8 branches) for spherical-wrist arms of the ER20 geometry, else
    /// Levenberg–Marquardt. Example: vservo robot ik --pose 1.084,0,1.43,0,1.5707963,0 --all
    Ik {
        /// Target flange pose x,y,z,tux,tuy,tuz (m, rad; θu in degrees with --deg).
        #[arg(long, allow_hyphen_values = true, value_name = "POSE")]
        pose: String,
        /// Print every branch, not only the one nearest the seed within limits.
        #[arg(long)]
        all: bool,
        /// Seed configuration the nearest branch is chosen by (default: zeros).
        #[arg(long, allow_hyphen_values = true, value_name = "Q")]
        seed: Option<String>,
        /// Use the numeric solver even when the analytic one applies.
        #[arg(long)]
        numeric: bool,
        /// One line of JSON instead of text.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        robot: RobotArgs,
    },
    /// Monte Carlo workspace (the paper's Fig. 34): CSV, PLY, a PNG of three projections, bounds.
    Workspace {
        /// Number of configurations drawn uniformly within the joint limits.
        #[arg(long, default_value_t = 200_000)]
        samples: usize,
        /// Random seed (the cloud is identical for any thread count).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Frame whose origin is sampled.
        #[arg(long, value_enum, default_value = "flange")]
        frame: FrameArg,
        /// Output folder: workspace.csv, workspace.ply, workspace.png, workspace.json.
        #[arg(long)]
        out: PathBuf,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        robot: RobotArgs,
    },
    /// The DH table, joint limits and mounts of the robot.
    Info {
        /// One line of JSON instead of text.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        robot: RobotArgs,
    },
    /// Writes the robot as URDF (ROS users load it in RViz, MoveIt or Gazebo).
    Urdf {
        /// Output file.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        robot: RobotArgs,
    },
}

#[derive(Serialize)]
struct PoseOut {
    matrix: [[f64; 4]; 4],
    position: [f64; 3],
    tu: [f64; 3],
}

fn pose_out(p: &Pose, k: f64) -> PoseOut {
    let t = p.translation.vector;
    let tu = tu_of(&p.rotation) * k;
    PoseOut {
        matrix: pose_rows(p),
        position: [t.x, t.y, t.z],
        tu: [tu.x, tu.y, tu.z],
    }
}

fn vec6(v: &JointVec, k: f64) -> [f64; 6] {
    std::array::from_fn(|i| v[i] * k)
}

/// Runs one `vservo robot` command.
pub fn run(cmd: RobotCommand) -> anyhow::Result<()> {
    match cmd {
        RobotCommand::Fk {
            q,
            frame,
            links,
            json,
            robot,
        } => {
            let chain = robot.chain()?;
            let q = robot.joints(&q, "--q")?;
            chain.check_configuration(&q).context("--q")?;
            let frame = Frame::from(frame);
            let pose = chain.fk_frame(&q, frame);
            let k = robot.angle_out();
            if json {
                #[derive(Serialize)]
                struct Fk {
                    robot: String,
                    frame: &'static str,
                    q: [f64; 6],
                    pose: PoseOut,
                    #[serde(skip_serializing_if = "Option::is_none")]
                    links: Option<Vec<PoseOut>>,
                }
                let links =
                    links.then(|| chain.fk_links(&q).iter().map(|p| pose_out(p, k)).collect());
                return out::json(&Fk {
                    robot: chain.name().into(),
                    frame: frame.name(),
                    q: vec6(&q, k),
                    pose: pose_out(&pose, k),
                    links,
                });
            }
            let p = pose_out(&pose, k);
            let unit = if robot.deg { "deg" } else { "rad" };
            let mut s = format!(
                "{} pose of the {} in the base frame:\n{}",
                chain.name(),
                frame.name(),
                out::matrix(&p.matrix)
            );
            s += &format!(
                "position {:.6} {:.6} {:.6} m, θu {:.6} {:.6} {:.6} {unit}\n",
                p.position[0], p.position[1], p.position[2], p.tu[0], p.tu[1], p.tu[2]
            );
            if links {
                for (i, l) in chain.fk_links(&q).iter().enumerate() {
                    s += &format!("frame {}:\n{}", i + 1, out::matrix(&pose_rows(l)));
                }
            }
            out::text(&s)
        }
        RobotCommand::Jacobian {
            q,
            frame,
            expressed,
            json,
            robot,
        } => {
            let chain = robot.chain()?;
            let q = robot.joints(&q, "--q")?;
            chain.check_configuration(&q).context("--q")?;
            let frame = Frame::from(frame);
            let j = match expressed {
                Expressed::Base => chain.jacobian_base(&q, frame),
                Expressed::Local => chain.jacobian_local(&q, frame),
            };
            let rows: [[f64; 6]; 6] = std::array::from_fn(|r| std::array::from_fn(|c| j[(r, c)]));
            let w = chain.manipulability(&q);
            let cond = chain.condition_number(&q);
            if json {
                #[derive(Serialize)]
                struct Jac {
                    robot: String,
                    frame: &'static str,
                    expressed: &'static str,
                    q: [f64; 6],
                    jacobian: [[f64; 6]; 6],
                    manipulability: f64,
                    condition_number: Option<f64>,
                }
                let expressed = match expressed {
                    Expressed::Base => "base",
                    Expressed::Local => frame.name(),
                };
                return out::json(&Jac {
                    robot: chain.name().into(),
                    frame: frame.name(),
                    expressed,
                    q: vec6(&q, robot.angle_out()),
                    jacobian: rows,
                    manipulability: w,
                    condition_number: cond.is_finite().then_some(cond),
                });
            }
            out::text(&format!(
                "Jacobian of the {} (rows vx vy vz wx wy wz, columns q1…q6):\n{}manipulability {w:.6e}, condition number {cond:.4e}\n",
                frame.name(),
                out::matrix(&rows)
            ))
        }
        RobotCommand::Ik {
            pose,
            all,
            seed,
            numeric,
            json,
            robot,
        } => ik(&robot, &pose, all, seed.as_deref(), numeric, json),
        RobotCommand::Workspace {
            samples,
            seed,
            frame,
            out: dir,
            json,
            robot,
        } => {
            if samples == 0 {
                bail!("--samples must be at least 1");
            }
            let chain = robot.chain()?;
            let frame = Frame::from(frame);
            let cloud = workspace::sample(&chain, samples, seed, frame)?;
            let summary = cloud.summary(chain.name(), frame, seed, &dir);
            vservo_plot::projections(
                &dir.join(workspace::FILES[2]),
                &summary.plot_title(),
                &cloud.for_plot(),
                "m",
            )?;
            cloud.write_folder(&summary, &dir)?;
            if json {
                return out::json(&summary);
            }
            out::text(&summary.to_string())
        }
        RobotCommand::Info { json, robot } => info(&robot, json),
        RobotCommand::Urdf { out: path, robot } => {
            let chain = robot.chain()?;
            vservo_io::write_atomic(&path, chain.to_urdf()?.as_bytes())?;
            out::text(&format!("wrote {}\n", path.display()))
        }
    }
}

fn ik(
    robot: &RobotArgs,
    pose: &str,
    all: bool,
    seed: Option<&str>,
    numeric: bool,
    json: bool,
) -> anyhow::Result<()> {
    let chain = robot.chain()?;
    let target = robot.pose(pose, "--pose")?;
    let seed = match seed {
        Some(s) => robot.joints(s, "--seed")?,
        None => JointVec::zeros(),
    };
    let k = robot.angle_out();
    #[derive(Serialize)]
    struct Sol {
        q: [f64; 6],
        branch: Option<vservo_robot::Branch>,
        within_limits: bool,
        position_residual: f64,
        orientation_residual: f64,
    }
    let (solver, found) = vservo_robot::solve_pose(&chain, &target, &seed, all, numeric)?;
    let solver = solver.name();
    let sols: Vec<Sol> = found
        .iter()
        .map(|s| Sol {
            q: vec6(&s.q, k),
            branch: s.branch,
            within_limits: s.within_limits,
            position_residual: s.position_residual,
            orientation_residual: s.orientation_residual,
        })
        .collect();
    if json {
        #[derive(Serialize)]
        struct Ik {
            robot: String,
            solver: &'static str,
            solutions: Vec<Sol>,
        }
        return out::json(&Ik {
            robot: chain.name().into(),
            solver,
            solutions: sols,
        });
    }
    let unit = if robot.deg { "deg" } else { "rad" };
    let mut s = format!("{} {} IK, q1…q6 in {unit}:\n", chain.name(), solver);
    for x in &sols {
        let q: Vec<String> = x.q.iter().map(|v| format!("{v:>10.6}")).collect();
        let b = x
            .branch
            .map(|b| format!("{:?}/{:?}/{:?}", b.shoulder, b.elbow, b.wrist).to_lowercase())
            .unwrap_or_default();
        s += &format!(
            "{}  {:<20} {}  residual {:.1e} m\n",
            q.join(" "),
            b,
            if x.within_limits {
                "within limits"
            } else {
                "OUT OF LIMITS"
            },
            x.position_residual
        );
    }
    out::text(&s)
}

fn info(robot: &RobotArgs, json: bool) -> anyhow::Result<()> {
    let chain = robot.chain()?;
    let k = robot.angle_out();
    let unit = if robot.deg { "deg" } else { "rad" };
    if json {
        #[derive(Serialize)]
        struct Info<'a> {
            robot: &'a str,
            dh: Option<&'a [vservo_robot::DhRow; 6]>,
            limits: [vservo_robot::JointLimits; 6],
            e_m_t: PoseOut,
            e_m_c: PoseOut,
        }
        return out::json(&Info {
            robot: chain.name(),
            dh: chain.dh(),
            limits: chain.limits(),
            e_m_t: pose_out(chain.e_m_t(), k),
            e_m_c: pose_out(chain.e_m_c(), k),
        });
    }
    let mut s = format!("{}\n", chain.name());
    if let Some(dh) = chain.dh() {
        s += &format!("joint       d (m)      a (m)   α ({unit})  offset ({unit})\n");
        for (i, r) in dh.iter().enumerate() {
            s += &format!(
                "{:>5} {:>11.4} {:>10.4} {:>10.4} {:>13.4}\n",
                i + 1,
                r.d,
                r.a,
                r.alpha * k,
                r.offset * k
            );
        }
    }
    s += &format!("joint  min ({unit})  max ({unit})  vmax ({unit}/s)  amax ({unit}/s²)\n");
    for (i, l) in chain.limits().iter().enumerate() {
        s += &format!(
            "{:>5} {:>10.4} {:>10.4} {:>13.4} {:>14.4}\n",
            i + 1,
            l.min * k,
            l.max * k,
            l.max_velocity * k,
            l.max_acceleration * k
        );
    }
    let c = pose_out(chain.e_m_c(), k);
    s += &format!(
        "camera on the flange at {:?} m, θu {:?} {unit}\n",
        c.position, c.tu
    );
    out::text(&s)
}
