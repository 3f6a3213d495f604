//! `p2pt tools …`: the tool library.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use serde::Serialize;

use p2pt_engine::mesh::{LengthUnit, write_mesh};
use p2pt_engine::symmetry::SymmetryKind;
use p2pt_engine::tool::{MeshToolOptions, Tool, ToolCategory, ToolLibrary};

use super::output::{Failure, bad_input, fmt_numbers, other, print_json};

/// Tool subcommands.
#[derive(Debug, Subcommand)]
pub enum ToolsCommand {
    /// One line per tool category: size, mass, symmetry, functional frame.
    List(ListArgs),
    /// Everything about one tool: frames, symmetry, mass, mesh; optionally export its mesh.
    Show(ShowArgs),
}

/// Arguments of `tools list`.
#[derive(Debug, Args)]
pub struct ListArgs {
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `tools show`.
#[derive(Debug, Args)]
pub struct ShowArgs {
    /// Tool category (e.g. hammer, screwdriver) — or, with --mesh, the category to give a user mesh.
    pub name: String,
    /// Load this mesh file (OBJ, STL, PLY, GLB) instead of the built-in model.
    #[arg(long)]
    pub mesh: Option<PathBuf>,
    /// Units of --mesh (m, cm, mm, in).
    #[arg(long, default_value = "m")]
    pub unit: LengthUnit,
    /// Write the tool's mesh (in the tool frame) to this .obj or .stl file.
    #[arg(long)]
    pub export: Option<PathBuf>,
    /// Print JSON (frames as the 16 numbers of the row-major 4x4 matrix).
    #[arg(long)]
    pub json: bool,
}

/// Runs a tools subcommand.
pub fn run(cmd: ToolsCommand) -> Result<(), Failure> {
    match cmd {
        ToolsCommand::List(args) => list(args),
        ToolsCommand::Show(args) => show(args),
    }
}

#[derive(Debug, Serialize)]
struct Summary<'a> {
    category: ToolCategory,
    name: &'a str,
    extent_m: [f64; 3],
    mass_kg: f64,
    grasp_width_m: f64,
    functional_frame: &'a str,
    symmetry: SymmetryKind,
    triangles: usize,
}

fn summary(tool: &Tool) -> Summary<'_> {
    let extent = tool.mesh.bounds().map(|b| b.extents()).unwrap_or_default();
    Summary {
        category: tool.category,
        name: &tool.name,
        extent_m: [extent.x, extent.y, extent.z],
        mass_kg: tool.mass_kg,
        grasp_width_m: tool.grasp_width_m,
        functional_frame: &tool.functional_name,
        symmetry: tool.symmetry.kind(),
        triangles: tool.mesh.triangles.len(),
    }
}

fn list(args: ListArgs) -> Result<(), Failure> {
    let library = ToolLibrary::try_builtin().map_err(other)?;
    let rows: Vec<Summary> = library.iter().map(summary).collect();
    if args.json {
        return print_json(&rows);
    }
    println!(
        "{:<12} {:<22} {:>20} {:>8} {:>8}  {:<11} functional frame",
        "category", "name", "extent (mm)", "mass kg", "grasp mm", "symmetry"
    );
    for r in rows {
        let e = r.extent_m.map(|v| (v * 1e3).round());
        println!(
            "{:<12} {:<22} {:>20} {:>8.3} {:>8.1}  {:<11} {}",
            r.category.to_string(),
            r.name,
            format!("{:.0}x{:.0}x{:.0}", e[0], e[1], e[2]),
            r.mass_kg,
            r.grasp_width_m * 1e3,
            r.symmetry.to_string(),
            r.functional_frame
        );
    }
    Ok(())
}

fn show(args: ShowArgs) -> Result<(), Failure> {
    let category: ToolCategory = args.name.parse().map_err(bad_input)?;
    let tool = match &args.mesh {
        Some(path) => Tool::from_mesh_file(
            path,
            args.unit,
            category,
            format!("{category} ({})", path.display()),
            &MeshToolOptions::default(),
        )
        .map_err(bad_input)?,
        None => Tool::builtin(category).map_err(other)?,
    };
    if let Some(path) = &args.export {
        write_mesh(&tool.mesh, path).map_err(bad_input)?;
    }
    let s = summary(&tool);
    if args.json {
        #[derive(Serialize)]
        struct Out<'a> {
            #[serde(flatten)]
            summary: Summary<'a>,
            description: &'static str,
            tool_from_grasp: [f64; 16],
            tool_from_function: [f64; 16],
            table_from_tool_rest: [f64; 16],
            center_of_mass_in_tool: [f64; 3],
            symmetry: serde_json::Value,
            parts: Vec<&'a str>,
        }
        let mut symmetry = serde_json::to_value(&tool.symmetry).map_err(other)?;
        if let Some(map) = symmetry.as_object_mut() {
            map.insert(
                "kind".into(),
                serde_json::to_value(tool.symmetry.kind()).map_err(other)?,
            );
        }
        let com = tool.center_of_mass_in_tool;
        return print_json(&Out {
            summary: s,
            description: category.description(),
            tool_from_grasp: tool.tool_from_grasp.to_vec16(),
            tool_from_function: tool.tool_from_function.to_vec16(),
            table_from_tool_rest: tool.table_from_tool_rest.to_vec16(),
            center_of_mass_in_tool: [com.x, com.y, com.z],
            symmetry,
            parts: tool.parts.iter().map(|p| p.name.as_str()).collect(),
        });
    }
    println!("{} — {} ({})", tool.name, category.description(), category);
    let e = s.extent_m.map(|v| v * 1e3);
    println!(
        "  extent            {:.1} x {:.1} x {:.1} mm (tool frame)",
        e[0], e[1], e[2]
    );
    println!(
        "  mass              {:.3} kg, centre of mass {} m",
        tool.mass_kg,
        fmt_numbers(tool.center_of_mass_in_tool.coords.as_slice(), 4)
    );
    println!(
        "  grasp width       {:.1} mm (2F-140 stroke 140 mm)",
        tool.grasp_width_m * 1e3
    );
    for (name, pose) in [
        ("tool_from_grasp", &tool.tool_from_grasp),
        ("tool_from_function", &tool.tool_from_function),
        ("table_from_tool_rest", &tool.table_from_tool_rest),
    ] {
        let t = pose.translation();
        let r = pose.euler();
        println!(
            "  {name:<18} xyz {} m, rpy {} rad",
            fmt_numbers(t.as_slice(), 4),
            fmt_numbers(&[r.roll, r.pitch, r.yaw], 3)
        );
    }
    println!("  functional frame  {}", tool.functional_name);
    println!("  symmetry          {}", describe_symmetry(&tool));
    println!(
        "  mesh              {} vertices, {} triangles, diameter {:.1} mm",
        tool.mesh.vertices.len(),
        tool.mesh.triangles.len(),
        tool.diameter() * 1e3
    );
    println!(
        "  parts             {}",
        tool.parts
            .iter()
            .map(|p| p.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    if let Some(path) = &args.export {
        println!("  exported mesh     {}", path.display());
    }
    Ok(())
}

fn describe_symmetry(tool: &Tool) -> String {
    let s = &tool.symmetry;
    let mut parts = Vec::new();
    for c in &s.continuous {
        parts.push(format!(
            "continuous about axis {} through {}",
            fmt_numbers(&c.axis, 3),
            fmt_numbers(&c.offset, 3)
        ));
    }
    if !s.discrete.is_empty() {
        parts.push(format!("{} discrete transform(s)", s.discrete.len()));
    }
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join("; ")
    }
}
