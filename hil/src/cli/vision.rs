//! `lbr-hil vision`: the vision stand-in as its own process that talks only zenoh (ROS 2 wire
//! format, as a vision host would); see `world::vision::zenoh_node`. The rig starts it for
//! `run --vision-transport zenoh`; started by hand it needs the scene's seed and origin.
//! Needs the `zenoh` feature (`cargo build --release -p lbrgrasp-hil --features zenoh`).

use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `vision`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The scene configuration (the rig's `config/scene.toml`).
    #[arg(long, default_value = "config/scene.toml")]
    pub scene_config: PathBuf,
    /// The trial's object, motion, speed and seed (the rig's).
    #[command(flatten)]
    pub scene: crate::cli::rig_args::SceneArgs,
    /// CLOCK_MONOTONIC in ns at scene time 0 (default: now).
    #[arg(long)]
    pub origin_ns: Option<u64>,
    /// zenoh endpoint to connect to (the bridge's); repeatable.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub connect: Vec<String>,
    /// TLS: the CA certificate (PEM) for `tls/` endpoints.
    #[arg(long, requires_all = ["tls_cert", "tls_key"])]
    pub tls_ca: Option<PathBuf>,
    /// TLS: this host's certificate (PEM; common name as the bridge's `vision_common_names`).
    #[arg(long)]
    pub tls_cert: Option<PathBuf>,
    /// TLS: this host's private key (PEM).
    #[arg(long)]
    pub tls_key: Option<PathBuf>,
    /// ROS_DOMAIN_ID.
    #[arg(long, default_value_t = 0)]
    pub domain_id: u32,
    /// Detections topic (the bridge's `topics.detections`).
    #[arg(long, default_value = "/lbr/detections")]
    pub detections_topic: String,
    /// Do not read the rig's truth feed on stdin (free objects only; stdin is ignored).
    #[arg(long)]
    pub no_truth: bool,
    /// Also publish this many arrays per second of detections nobody asked for (flood test).
    #[arg(long, default_value_t = 0.0)]
    pub flood_hz: f64,
    /// Detections per flood array.
    #[arg(long, default_value_t = 32)]
    pub flood_detections: usize,
}

/// Runs `lbr-hil vision`.
#[cfg(not(feature = "zenoh"))]
pub fn run(_a: Args) -> ExitCode {
    eprintln!(
        "lbr-hil vision: this lbr-hil was built without zenoh; build it with \
         `cargo build --release -p lbrgrasp-hil --features zenoh`"
    );
    ExitCode::from(2)
}

/// Runs `lbr-hil vision`.
#[cfg(feature = "zenoh")]
pub fn run(a: Args) -> ExitCode {
    match start(a) {
        Ok(stats) => {
            eprintln!(
                "lbr-hil vision: exit counters: {}",
                serde_json::to_string(&stats).unwrap_or_default()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("lbr-hil vision: {e}");
            ExitCode::from(2)
        }
    }
}

#[cfg(feature = "zenoh")]
fn start(a: Args) -> Result<crate::world::vision::zenoh_node::NodeStats, String> {
    use crate::world::scene::Scene;
    use crate::world::vision::zenoh_node::{run_node, Flood, NodeSetup, RosNames, ZenohLink};
    use crate::world::vision::VisionSim;
    use crate::world::SceneFileConfig;

    let (object, motion) = a.scene.parse()?;
    if !(a.flood_hz.is_finite() && a.flood_hz >= 0.0) {
        return Err("--flood-hz must be ≥ 0".into());
    }
    let cfg = SceneFileConfig::load(&a.scene_config).map_err(|e| e.to_string())?;
    let scene = Scene::single(&cfg.scene, object, motion, a.scene.speed, a.scene.seed);
    let sim = VisionSim::new(cfg.vision, a.scene.seed);
    let origin = a
        .origin_ns
        .unwrap_or_else(|| lbrgrasp_shared::time::MonoNs::now().as_nanos());
    let tls = match (a.tls_ca, a.tls_cert, a.tls_key) {
        (Some(ca), Some(cert), Some(key)) => Some([ca, cert, key]),
        _ => None,
    };
    let link = ZenohLink {
        connect: a.connect,
        tls,
    };
    let names = RosNames {
        domain_id: a.domain_id,
        detections_topic: a.detections_topic,
        ..RosNames::default()
    };
    let flood = Flood {
        hz: a.flood_hz,
        detections: a.flood_detections,
    };
    let stop = crate::cli::rig_args::stop_flag();
    let setup = NodeSetup {
        sim,
        scene,
        origin_ns: origin,
        link,
        names,
        flood,
        read_stdin: !a.no_truth,
    };
    run_node(setup, &stop).map_err(|e| e.to_string())
}
