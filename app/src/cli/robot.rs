//! `p2pt robot …`: kinematics and checks on a URDF (the UR10e + 2F-140 by default).

use std::path::PathBuf;

use anyhow::{Context, anyhow};
use clap::{Args, Subcommand, ValueEnum};
use serde::Serialize;

use p2pt_engine::collision::{CollisionFilter, Environment, RobotCollider};
use p2pt_engine::pose::{DecodeTolerance, Pose};
use p2pt_engine::robot::ik::{DlsSolver, IkError};
use p2pt_engine::robot::ur::{UrIk, UrParams};
use p2pt_engine::robot::{RobotError, RobotModel, SerialChain, gripper, ur10e};

use super::output::{Failure, bad_input, fmt_numbers, other, parse_numbers, print_json};

/// Robot subcommands.
#[derive(Debug, Subcommand)]
pub enum RobotCommand {
    /// Forward kinematics: joint angles (rad, or deg with --deg) to the flange pose.
    #[command(allow_negative_numbers = true)]
    Fk(FkArgs),
    /// Inverse kinematics: a pose to every joint solution (closed form for UR arms, else DLS).
    #[command(allow_negative_numbers = true)]
    Ik(IkArgs),
    /// Limits, self-collision, table collision and clearance of a configuration.
    #[command(allow_negative_numbers = true)]
    Check(CheckArgs),
    /// Links, joints, degrees of freedom and limits of the model.
    Info(ModelArgs),
    /// Regenerate the project's UR10e URDFs (assets/robots/ur10e/).
    WriteUrdf(WriteUrdfArgs),
    /// Scripted pick-and-move: pick a tool from the table and carry it along an arc.
    Demo(super::demo::DemoArgs),
}

/// Which model and chain to use.
#[derive(Debug, Args)]
pub struct ModelArgs {
    /// URDF to load (default: the project's UR10e + Robotiq 2F-140).
    #[arg(long)]
    pub urdf: Option<PathBuf>,
    /// Chain base link (default: the URDF's root).
    #[arg(long)]
    pub base: Option<String>,
    /// Chain tip link.
    #[arg(long, default_value = "tool0")]
    pub tip: String,
    /// Print JSON (poses as the 16 numbers of the row-major 4x4 matrix).
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `robot fk`.
#[derive(Debug, Args)]
pub struct FkArgs {
    /// Joint values of the chain, base first (space or comma separated).
    #[arg(required = true, num_args = 1..)]
    pub q: Vec<String>,
    /// The joint values are in degrees.
    #[arg(long)]
    pub deg: bool,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// How the pose for `robot ik` is written.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PoseFormat {
    /// 16 numbers if given 16, else x y z rx ry rz (teach pendant: m and rotation vector, rad).
    Auto,
    /// 16 numbers: the row-major 4x4 matrix vec(P).
    Vec16,
    /// x y z rx ry rz: metres and a rotation vector (rad), as the UR teach pendant shows.
    Pendant,
    /// x y z roll pitch yaw: metres and URDF fixed-axis angles (rad).
    Rpy,
}

/// IK method.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum IkMethod {
    /// Closed form when the chain is a UR10e, else damped least squares.
    Auto,
    /// The UR closed-form solution (all 8 branches).
    ClosedForm,
    /// Damped least squares from the seed (any chain).
    Dls,
}

/// Arguments of `robot ik`.
#[derive(Debug, Args)]
pub struct IkArgs {
    /// The target pose of the tip in the base frame (see --format).
    #[arg(required = true, num_args = 1..)]
    pub pose: Vec<String>,
    /// How the pose is written.
    #[arg(long, value_enum, default_value_t = PoseFormat::Auto)]
    pub format: PoseFormat,
    /// Seed configuration, comma separated: solutions are sorted by distance to it (default: zeros).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub seed: Vec<f64>,
    /// IK method.
    #[arg(long, value_enum, default_value_t = IkMethod::Auto)]
    pub method: IkMethod,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Arguments of `robot check`.
#[derive(Debug, Args)]
pub struct CheckArgs {
    /// Values of every actuated joint of the model (for the default model: 6 arm joints, then
    /// optionally the gripper's finger_joint).
    #[arg(required = true, num_args = 1..)]
    pub q: Vec<String>,
    /// The joint values are in degrees.
    #[arg(long)]
    pub deg: bool,
    /// Height of the table top in the base frame (m); the base stands on it.
    #[arg(long, default_value_t = 0.0)]
    pub table_height: f64,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Arguments of `robot write-urdf`.
#[derive(Debug, Args)]
pub struct WriteUrdfArgs {
    /// Output folder.
    #[arg(short, long, default_value = "assets/robots/ur10e")]
    pub out: PathBuf,
}

/// Runs a robot subcommand.
pub fn run(cmd: RobotCommand, quiet: bool) -> Result<(), Failure> {
    match cmd {
        RobotCommand::Fk(args) => fk(args),
        RobotCommand::Ik(args) => ik(args),
        RobotCommand::Check(args) => check(args),
        RobotCommand::Info(args) => info(args),
        RobotCommand::WriteUrdf(args) => write_urdf(args),
        RobotCommand::Demo(args) => super::demo::run(args, quiet),
    }
}

/// Every robot-model error comes from the user's URDF or joint values: bad input.
fn robot_failure(e: RobotError) -> Failure {
    bad_input(e)
}

fn load(args: &ModelArgs) -> Result<(RobotModel, SerialChain), Failure> {
    let path = args.urdf.clone().unwrap_or_else(p2pt_engine::assets::ur10e_urdf);
    let model = RobotModel::from_urdf_file(&path).map_err(robot_failure)?;
    let base = args
        .base
        .clone()
        .unwrap_or_else(|| model.links[model.root].name.clone());
    let chain = SerialChain::new(&model, &base, &args.tip).map_err(robot_failure)?;
    Ok((model, chain))
}

/// A pose in every form the CLI prints.
#[derive(Debug, Serialize)]
struct PoseReport {
    /// Row-major 4x4, 16 numbers.
    matrix: [f64; 16],
    xyz: [f64; 3],
    rotation_vector: [f64; 3],
    rpy: [f64; 3],
    quaternion_wxyz: [f64; 4],
}

impl PoseReport {
    fn new(p: &Pose) -> Self {
        let t = p.translation();
        let r = p.axis_angle();
        let e = p.euler();
        Self {
            matrix: p.to_vec16(),
            xyz: [t.x, t.y, t.z],
            rotation_vector: [r.x, r.y, r.z],
            rpy: [e.roll, e.pitch, e.yaw],
            quaternion_wxyz: p.quaternion_wxyz(),
        }
    }

    fn print(&self, name: &str) {
        println!("{name}");
        println!("  xyz (m)              {}", fmt_numbers(&self.xyz, 6));
        println!("  rotation vector (rad) {}", fmt_numbers(&self.rotation_vector, 6));
        println!("  rpy (rad)            {}", fmt_numbers(&self.rpy, 6));
        println!("  quaternion w x y z   {}", fmt_numbers(&self.quaternion_wxyz, 6));
        println!("  matrix (row-major)");
        for row in self.matrix.chunks(4) {
            println!("    {}", fmt_numbers(row, 6));
        }
    }
}

fn joint_values(raw: &[String], deg: bool) -> Result<Vec<f64>, Failure> {
    let q = parse_numbers(raw, "joint values")?;
    Ok(if deg {
        q.iter().map(|v| v.to_radians()).collect()
    } else {
        q
    })
}

fn fk(args: FkArgs) -> Result<(), Failure> {
    let (_, chain) = load(&args.model)?;
    let q = joint_values(&args.q, args.deg)?;
    let pose = chain.forward_kinematics(&q).map_err(robot_failure)?;
    let report = PoseReport::new(&pose);
    let name = format!("{}_from_{}", chain.base(), chain.tip());
    if args.model.json {
        #[derive(Serialize)]
        struct Out<'a> {
            joints: &'a [String],
            q: &'a [f64],
            frame: &'a str,
            pose: PoseReport,
        }
        print_json(&Out {
            joints: chain.dof_names(),
            q: &q,
            frame: &name,
            pose: report,
        })
    } else {
        println!("q (rad) = {}  [{}]", fmt_numbers(&q, 6), chain.dof_names().join(", "));
        report.print(&name);
        Ok(())
    }
}

fn parse_pose(raw: &[String], format: PoseFormat) -> Result<Pose, Failure> {
    let v = parse_numbers(raw, "pose")?;
    let format = match (format, v.len()) {
        (PoseFormat::Auto, 16) => PoseFormat::Vec16,
        (PoseFormat::Auto, 6) => PoseFormat::Pendant,
        (PoseFormat::Auto, n) => {
            return Err(bad_input(anyhow!(
                "pose: expected 16 numbers (row-major 4x4) or 6 (x y z rx ry rz), got {n}"
            )));
        }
        (f, _) => f,
    };
    let need = if matches!(format, PoseFormat::Vec16) { 16 } else { 6 };
    if v.len() != need {
        return Err(bad_input(anyhow!(
            "pose: expected {need} numbers for this --format, got {}",
            v.len()
        )));
    }
    if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(bad_input(anyhow!("pose value {i} is not finite ({x})")));
    }
    match format {
        PoseFormat::Vec16 => {
            let decoded = Pose::from_vec16_projected(&v, DecodeTolerance::STRICT).map_err(bad_input)?;
            Ok(decoded.pose)
        }
        PoseFormat::Pendant => Ok(Pose::from_translation_axis_angle(
            nalgebra::Vector3::new(v[0], v[1], v[2]),
            nalgebra::Vector3::new(v[3], v[4], v[5]),
        )),
        PoseFormat::Rpy | PoseFormat::Auto => Ok(Pose::from_xyz_rpy([v[0], v[1], v[2]], [v[3], v[4], v[5]])),
    }
}

/// True when the chain reproduces the UR10e's DH kinematics (so the closed form applies).
fn matches_ur10e(chain: &SerialChain) -> bool {
    if chain.dof() != 6 {
        return false;
    }
    let params = UrParams::UR10E;
    let samples = [
        [0.0; 6],
        [0.3, -1.1, 1.4, -0.7, 1.9, 0.5],
        [-2.0, 0.4, -0.9, 2.2, -1.3, 3.0],
    ];
    samples.iter().all(|q| {
        chain
            .forward_kinematics(q)
            .map(|p| {
                let reference = params.forward_kinematics(q);
                p.translation_distance(&reference) < 1e-9 && p.rotation_distance_deg(&reference) < 1e-7
            })
            .unwrap_or(false)
    })
}

#[derive(Debug, Serialize)]
struct IkSolutionOut {
    q: Vec<f64>,
    branch: Option<String>,
    position_error: f64,
    rotation_error_deg: f64,
}

fn ik(args: IkArgs) -> Result<(), Failure> {
    let (_, chain) = load(&args.model)?;
    let target = parse_pose(&args.pose, args.format)?;
    let seed = if args.seed.is_empty() {
        vec![0.0; chain.dof()]
    } else {
        args.seed.clone()
    };
    if seed.len() != chain.dof() {
        return Err(bad_input(anyhow!(
            "--seed needs {} values ({}), got {}",
            chain.dof(),
            chain.dof_names().join(", "),
            seed.len()
        )));
    }
    let closed_form = match args.method {
        IkMethod::Dls => false,
        IkMethod::ClosedForm => {
            if !matches_ur10e(&chain) {
                return Err(bad_input(anyhow!(
                    "--method closed-form needs a UR10e chain; {} -> {} is not one (use --method dls)",
                    chain.base(),
                    chain.tip()
                )));
            }
            true
        }
        IkMethod::Auto => matches_ur10e(&chain),
    };
    let ik_failure = |e: IkError| match e {
        IkError::Robot(r) => robot_failure(r),
        other => bad_input(other),
    };
    let solutions: Vec<IkSolutionOut> = if closed_form {
        let solver = UrIk::new(UrParams::UR10E);
        let seed6: [f64; 6] = std::array::from_fn(|i| seed[i]);
        solver.solve_nearest(&target, &seed6).map_err(ik_failure)?;
        solver
            .solve_all(&target, &seed6)
            .into_iter()
            .map(|s| {
                let reached = solver.forward_kinematics(&s.q);
                IkSolutionOut {
                    q: s.q.to_vec(),
                    branch: Some(format!(
                        "{} {} {}{}",
                        if s.branch.shoulder_left {
                            "shoulder-left"
                        } else {
                            "shoulder-right"
                        },
                        if s.branch.wrist_up { "wrist-up" } else { "wrist-down" },
                        if s.branch.elbow_up { "elbow-up" } else { "elbow-down" },
                        if s.wrist_singular { " (wrist singular)" } else { "" }
                    )),
                    position_error: reached.translation_distance(&target),
                    rotation_error_deg: reached.rotation_distance_deg(&target),
                }
            })
            .collect()
    } else {
        let s = DlsSolver::default().solve(&chain, &target, &seed).map_err(ik_failure)?;
        vec![IkSolutionOut {
            q: s.q,
            branch: None,
            position_error: s.position_error,
            rotation_error_deg: s.rotation_error.to_degrees(),
        }]
    };
    if args.model.json {
        #[derive(Serialize)]
        struct Out<'a> {
            joints: &'a [String],
            method: &'a str,
            target: [f64; 16],
            solutions: Vec<IkSolutionOut>,
        }
        print_json(&Out {
            joints: chain.dof_names(),
            method: if closed_form { "closed-form" } else { "dls" },
            target: target.to_vec16(),
            solutions,
        })
    } else {
        println!(
            "{} solution(s) for {}_from_{} ({}), nearest to the seed first; joints [{}] in rad:",
            solutions.len(),
            chain.base(),
            chain.tip(),
            if closed_form {
                "closed form"
            } else {
                "damped least squares"
            },
            chain.dof_names().join(", ")
        );
        for (i, s) in solutions.iter().enumerate() {
            println!(
                "  {i}: {}   {}  err {:.1e} m {:.1e} deg",
                fmt_numbers(&s.q, 6),
                s.branch.as_deref().unwrap_or(""),
                s.position_error,
                s.rotation_error_deg
            );
        }
        Ok(())
    }
}

fn check(args: CheckArgs) -> Result<(), Failure> {
    let (model, _) = load(&args.model)?;
    let mut q = joint_values(&args.q, args.deg)?;
    if q.len() + 1 == model.dof() && model.dof_index(gripper::DRIVEN_JOINT).is_ok() {
        q.push(0.0); // gripper open when not given
    }
    model.check_dof(&q).map_err(robot_failure)?;
    let limits = model.check_limits(&q).err().map(|e| e.to_string());
    let filter = if args.model.urdf.is_none() {
        CollisionFilter::ur10e_2f140()
    } else {
        CollisionFilter::default()
    };
    let collider = RobotCollider::new(&model, &filter).map_err(bad_input)?;
    let poses = model.forward_kinematics(&q).map_err(robot_failure)?;
    let root = model.links[model.root].name.clone();
    let env = Environment::default().with_table(args.table_height, [0.0, 0.0], [3.0, 3.0], &root);
    let self_contacts = collider.self_collisions(&poses);
    let env_contacts = collider.environment_collisions(&poses, &env);
    let clearance = collider.min_distance(&poses, &env);
    let ok = limits.is_none() && self_contacts.is_empty() && env_contacts.is_empty();
    if args.model.json {
        #[derive(Serialize)]
        struct Out<'a> {
            q: &'a [f64],
            ok: bool,
            limits: Option<String>,
            self_collisions: Vec<p2pt_engine::collision::Contact>,
            environment_collisions: Vec<p2pt_engine::collision::Contact>,
            clearance: Option<p2pt_engine::collision::Clearance>,
        }
        print_json(&Out {
            q: &q,
            ok,
            limits,
            self_collisions: self_contacts,
            environment_collisions: env_contacts,
            clearance,
        })
    } else {
        println!("q = {}  [{}]", fmt_numbers(&q, 4), model.dof_names().join(", "));
        println!("limits:          {}", limits.as_deref().unwrap_or("ok"));
        println!(
            "self-collision:  {}",
            if self_contacts.is_empty() {
                "none".to_owned()
            } else {
                self_contacts
                    .iter()
                    .map(|c| format!("{}-{} ({:.1} mm)", c.a, c.b, c.depth * 1e3))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        );
        println!(
            "table:           {}",
            if env_contacts.is_empty() {
                "clear".to_owned()
            } else {
                env_contacts
                    .iter()
                    .map(|c| format!("{} ({:.1} mm)", c.a, c.depth * 1e3))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        );
        if let Some(c) = clearance {
            println!("min clearance:   {:.1} mm ({} - {})", c.distance * 1e3, c.a, c.b);
        }
        println!("{}", if ok { "OK" } else { "NOT OK" });
        Ok(())
    }
}

fn info(args: ModelArgs) -> Result<(), Failure> {
    let (model, chain) = load(&args)?;
    #[derive(Serialize)]
    struct JointOut<'a> {
        name: &'a str,
        kind: p2pt_engine::robot::JointKind,
        parent: &'a str,
        child: &'a str,
        lower: f64,
        upper: f64,
        velocity: f64,
        mimic: Option<String>,
    }
    let joints: Vec<JointOut> = model
        .joints
        .iter()
        .map(|j| JointOut {
            name: &j.name,
            kind: j.kind,
            parent: &model.links[j.parent].name,
            child: &model.links[j.child].name,
            lower: j.limits.lower,
            upper: j.limits.upper,
            velocity: j.limits.velocity,
            mimic: j
                .mimic
                .map(|m| format!("{} x{} {:+}", model.joints[m.joint].name, m.multiplier, m.offset)),
        })
        .collect();
    if args.json {
        #[derive(Serialize)]
        struct Out<'a> {
            name: &'a str,
            source: Option<&'a std::path::Path>,
            links: Vec<&'a str>,
            dofs: Vec<&'a str>,
            chain: Vec<String>,
            mass_kg: f64,
            joints: Vec<JointOut<'a>>,
        }
        print_json(&Out {
            name: &model.name,
            source: model.source.as_deref(),
            links: model.links.iter().map(|l| l.name.as_str()).collect(),
            dofs: model.dof_names(),
            chain: chain.dof_names().to_vec(),
            mass_kg: model.total_mass(),
            joints,
        })
    } else {
        println!(
            "{} ({} links, {} joints, {} DoF, {:.2} kg)",
            model.name,
            model.links.len(),
            model.joints.len(),
            model.dof(),
            model.total_mass()
        );
        if let Some(src) = &model.source {
            println!("from {}", src.display());
        }
        println!(
            "chain {} -> {}: {}",
            chain.base(),
            chain.tip(),
            chain.dof_names().join(", ")
        );
        for j in joints {
            let range = if j.lower.is_finite() {
                format!("[{:.4}, {:.4}]", j.lower, j.upper)
            } else {
                "unlimited".into()
            };
            println!(
                "  {:<28} {:<10} {} -> {}  {}  v {:.3}{}",
                j.name,
                format!("{:?}", j.kind).to_lowercase(),
                j.parent,
                j.child,
                range,
                j.velocity,
                j.mimic.map(|m| format!("  mimics {m}")).unwrap_or_default()
            );
        }
        Ok(())
    }
}

fn write_urdf(args: WriteUrdfArgs) -> Result<(), Failure> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))
        .map_err(other)?;
    for (name, text) in ur10e::generated_files().map_err(|e| other(anyhow!(e)))? {
        let path = args.out.join(name);
        std::fs::write(&path, text)
            .with_context(|| format!("writing {}", path.display()))
            .map_err(other)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
