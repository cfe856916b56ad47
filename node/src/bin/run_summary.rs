//! `run_summary`: scores a recorded run (the node's outputs, recorded with `bag_record`)
//! against the ground truth of the bag that was replayed into it, and prints the demo's
//! summary table (frames, latency, mIoU, depth AbsRel, ATE).

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use scenefilter_node::summary::{summarise, SummaryTopics};

#[derive(Parser, Debug)]
#[command(about = "Score a recorded scenefilter run against its input bag's ground truth")]
struct Args {
    /// The input bag (with /ground_truth/* topics).
    #[arg(long)]
    truth: PathBuf,
    /// The bag of recorded outputs.
    #[arg(long)]
    outputs: PathBuf,
    /// Also write the summary as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// The node's name (its outputs are under /NAME/...).
    #[arg(long, default_value = "scenefilter")]
    node_name: String,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let n = &args.node_name;
    let topics = SummaryTopics {
        segmentation: format!("/{n}/segmentation"),
        depth: format!("/{n}/depth"),
        odom: format!("/{n}/odom"),
        ..SummaryTopics::default()
    };
    let summary = summarise(&args.truth, &args.outputs, &topics)?;
    print!("{}", summary.table());
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&summary)?)?;
    }
    Ok(())
}
