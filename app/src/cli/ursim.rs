//! `p2pt ursim`: the UR controller emulator backed by the simulator (RTDE, Dashboard,
//! secondary interface, Robotiq socket), until stopped (Ctrl-C) or for `--seconds`.

use std::time::{Duration, Instant};

use anyhow::anyhow;
use clap::Args;

use p2pt_engine::teleop::ursim::{Ursim, UrsimConfig};

use super::output::{Failure, bad_input, other};
use super::sim::sim_error;

/// Where a UR controller is: the address and ports `p2pt ursim` listens on and
/// `p2pt record --driver ur` connects to.
#[derive(Debug, Args)]
pub struct UrEndpoint {
    /// The controller's address.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// RTDE port.
    #[arg(long, default_value_t = 30004)]
    pub rtde_port: u16,
    /// Dashboard server port.
    #[arg(long, default_value_t = 29999)]
    pub dashboard_port: u16,
    /// Secondary interface port (URScript).
    #[arg(long, default_value_t = 30002)]
    pub secondary_port: u16,
    /// Robotiq URCap socket port (0: `ursim` picks a free one, `record` drives no gripper).
    #[arg(long, default_value_t = 63352)]
    pub gripper_port: u16,
}

/// Arguments of `ursim`.
#[derive(Debug, Args)]
pub struct UrsimArgs {
    /// Where to listen (0 as a port: a free one).
    #[command(flatten)]
    pub endpoint: UrEndpoint,
    /// The task whose scene the simulated arm stands in.
    #[arg(long, default_value = "hammer")]
    pub task: String,
    /// Its seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    pub seconds: Option<f64>,
}

/// Runs `ursim`.
pub fn run(args: UrsimArgs, quiet: bool) -> Result<(), Failure> {
    let task = args.task.parse().map_err(sim_error)?;
    if let Some(s) = args.seconds
        && !(s.is_finite() && s > 0.0)
    {
        return Err(bad_input(anyhow!("--seconds {s}: must be positive")));
    }
    let assets = p2pt_engine::sim::SimAssets::load().map_err(sim_error)?;
    let e = &args.endpoint;
    let config = UrsimConfig {
        host: e.host.clone(),
        rtde_port: e.rtde_port,
        dashboard_port: e.dashboard_port,
        secondary_port: e.secondary_port,
        gripper_port: e.gripper_port,
        task,
        seed: args.seed,
        ..UrsimConfig::default()
    };
    let sim = Ursim::start(assets, &config).map_err(|e| match e {
        p2pt_engine::teleop::TeleopError::Protocol { .. } => bad_input(e),
        other_error => other(other_error),
    })?;
    let p = sim.ports();
    if !quiet {
        eprintln!(
            "ursim on {}: RTDE {}, dashboard {}, secondary {}, gripper {} (a simulated UR10e + 2F-140, {}); Ctrl-C stops",
            e.host, p.rtde, p.dashboard, p.secondary, p.gripper, args.task
        );
    }
    // Printed on stdout for scripts that wait for it.
    println!(
        "ready rtde={} dashboard={} secondary={} gripper={}",
        p.rtde, p.dashboard, p.secondary, p.gripper
    );
    let started = Instant::now();
    let mut last = Instant::now();
    loop {
        if args.seconds.is_some_and(|s| started.elapsed().as_secs_f64() >= s) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
        if !quiet && last.elapsed() >= Duration::from_secs(5) {
            last = Instant::now();
            let q = sim.q();
            eprintln!(
                "t = {:.1} s  mode {:?}  {}  q = [{:.3}, {:.3}, {:.3}, {:.3}, {:.3}, {:.3}]",
                sim.time(),
                sim.mode(),
                sim.safety(),
                q[0],
                q[1],
                q[2],
                q[3],
                q[4],
                q[5]
            );
        }
    }
    Ok(())
}
