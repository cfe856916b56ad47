//! `perception_node`: the scenefilter ROS 2 node (camera + flow in; segmentation, depth,
//! pose, odometry, tf and diagnostics out), or with `--bag IN --out OUT` the same pipeline
//! offline over a bag. `--help` lists every parameter.

use anyhow::Context as _;
use scenefilter_node::params::CommandLine;

fn main() -> std::process::ExitCode {
    let tuned = scenefilter_net::allocator::keep_freed_memory();
    scenefilter_node::logging::init("info");
    if tuned {
        tracing::debug!("malloc: freed memory is kept for the next frame (see allocator.rs)");
    }
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("perception_node: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<()> {
    let cl = CommandLine::parse(std::env::args().skip(1))?;
    if cl.help {
        print!(
            "{}",
            CommandLine::help_text(&scenefilter_net::device::BackendKind::built_names())
        );
        return Ok(());
    }
    let params = cl.node_params()?;
    if params.threads > 0 {
        rayon::ThreadPoolBuilder::new()
            .num_threads(params.threads)
            .build_global()
            .context("setting the compute thread count")?;
    }
    if let Some(bag) = cl.bag.clone() {
        let out = cl
            .out
            .clone()
            .context("--bag needs --out OUT (the output bag directory)")?;
        let summary = scenefilter_node::offline::run(&cl, &params, &bag, &out)?;
        println!("{}", summary.to_text());
        return Ok(());
    }
    if cl.out.is_some() {
        anyhow::bail!("--out is only for offline mode (--bag IN --out OUT)");
    }
    scenefilter_node::live::run_blocking(cl, params)
}
