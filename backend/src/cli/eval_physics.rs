//! `zeroscene eval-physics SCENE.glb [--json] [--seconds 2] [--out REPORT.json]`: the drop test
//! of a scene GLB ([`crate::physics_sim::drop_test`]): per object its support, the static
//! contact metrics and its drift after the simulated seconds, as a table (or JSON on stdout
//! with `--json`). A measurement: the exit status is 0 whatever the numbers; it is non-zero only
//! when the scene cannot be read or has no objects.
//!
//! Provenance: a GLB does not say which meshes were lifted from one view (relief) and which are
//! models; the pipeline's document beside it (`SCENE.json`, or `--document`) does, in its
//! physics section. Without one every object counts as a model (its collider is the hull of its
//! mesh, not filled down to its support).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use zeroscene_core::physics::Provenance;
use zeroscene_core::scene::Asset;

use crate::physics_sim::{drop_test, format_table, DropConfig, DropReport};

#[derive(Debug, Clone, clap::Args)]
pub struct EvalPhysicsArgs {
    /// Scene GLB written by ZeroScene (`zeroscene generate`, the page's download).
    pub scene: PathBuf,
    /// Print the report as JSON on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Simulated time (seconds).
    #[arg(long, default_value_t = 2.0)]
    pub seconds: f32,
    /// Also write the JSON report here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The pipeline's scene document (for which meshes are generated); default `SCENE.json`
    /// beside the GLB when it exists.
    #[arg(long)]
    pub document: Option<PathBuf>,
}

/// Provenance per asset id from a scene document's physics section (`physics.objects[]`).
fn provenance_from_document(path: &Path) -> anyhow::Result<Vec<(String, Provenance)>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let doc: serde_json::Value =
        serde_json::from_slice(&bytes).with_context(|| format!("{} is not JSON", path.display()))?;
    let mut out = Vec::new();
    for o in doc.pointer("/physics/objects").and_then(|v| v.as_array()).into_iter().flatten() {
        let (Some(id), Some(p)) = (o.get("id").and_then(|v| v.as_str()), o.get("provenance").and_then(|v| v.as_str()))
        else {
            continue;
        };
        let p = if p == "generated" { Provenance::Generated } else { Provenance::Model };
        out.push((id.to_owned(), p));
    }
    Ok(out)
}

/// Reads the scene and runs the drop test.
///
/// # Errors
/// A missing or corrupt GLB, an unreadable `--document`, a scene without foreground objects.
pub fn evaluate(args: &EvalPhysicsArgs) -> anyhow::Result<DropReport> {
    let bytes = std::fs::read(&args.scene).with_context(|| format!("reading {}", args.scene.display()))?;
    if bytes.len() < 12 || &bytes[..4] != b"glTF" {
        bail!("{} is not a GLB file (no glTF header)", args.scene.display());
    }
    let scene = zeroscene_core::formats::gltf::import_scene_glb(&bytes)
        .map_err(|e| anyhow::anyhow!("{}: not a readable scene GLB: {e}", args.scene.display()))?;
    let sibling = args.scene.with_extension("json");
    let provenances = match &args.document {
        Some(p) => provenance_from_document(p)?,
        None if sibling.is_file() => provenance_from_document(&sibling).unwrap_or_default(),
        None => Vec::new(),
    };
    let provenance =
        |a: &Asset| provenances.iter().find(|(id, _)| *id == a.id).map(|(_, p)| *p).unwrap_or(Provenance::Model);
    let config = DropConfig { seconds: args.seconds, ..DropConfig::default() };
    drop_test(&scene, &provenance, &config).map_err(|e| anyhow::anyhow!("{}: {e}", args.scene.display()))
}

/// `zeroscene eval-physics`.
///
/// # Errors
/// As [`evaluate`], and failing to write `--out`.
pub fn run(args: EvalPhysicsArgs) -> anyhow::Result<()> {
    let report = evaluate(&args)?;
    let json = serde_json::to_string_pretty(&report)?;
    if let Some(out) = &args.out {
        std::fs::write(out, &json).with_context(|| format!("writing {}", out.display()))?;
    }
    if args.json {
        println!("{json}");
    } else {
        print!("{}", format_table(&report));
    }
    Ok(())
}
