//! `p2pt doctor`: checks that the installation works.

use clap::Args;
use serde::Serialize;

use p2pt_engine::robot::RobotModel;

use super::output::{Failure, bad_input, other, print_json};

/// Arguments of `doctor`.
#[derive(Debug, Args)]
pub struct DoctorArgs {
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the checks.
pub fn run(args: DoctorArgs) -> Result<(), Failure> {
    let assets = p2pt_engine::assets::asset_dir();
    let urdf = p2pt_engine::assets::ur10e_urdf();
    let model = RobotModel::from_urdf_file(&urdf).map_err(bad_input)?;
    let torch = p2pt_engine::device::selftest(p2pt_engine::device::best_device(), 300).map_err(other)?;
    #[derive(Serialize)]
    struct Out {
        version: &'static str,
        assets: String,
        robot: String,
        robot_dof: usize,
        libtorch: p2pt_engine::device::SelfTest,
        rayon_threads: usize,
    }
    let out = Out {
        version: p2pt_engine::VERSION,
        assets: assets.display().to_string(),
        robot: model.name.clone(),
        robot_dof: model.dof(),
        libtorch: torch,
        rayon_threads: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
    };
    if args.json {
        return print_json(&out);
    }
    println!("p2pt {}", out.version);
    println!("assets     {}", out.assets);
    println!(
        "robot      {} ({} DoF) from {}",
        out.robot,
        out.robot_dof,
        urdf.display()
    );
    println!(
        "libtorch   ok on {} (CUDA {}; {} threads): probe loss {:.2e} -> {:.2e} in {} steps",
        out.libtorch.device,
        if out.libtorch.cuda_available {
            "available"
        } else {
            "not available"
        },
        out.libtorch.threads,
        out.libtorch.initial_loss,
        out.libtorch.final_loss,
        out.libtorch.steps
    );
    Ok(())
}
