//! The run's own configuration: the shipped controller and planner files with the run's IPC
//! prefix, place and grasp height written into its report folder, and the mock robot's settings
//! on free loopback ports.

use std::net::UdpSocket;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::rig::error::RigError;
use crate::rig::paths::RigPaths;
use crate::rig::report;
use crate::robot::config_error::HilConfigError;
use crate::robot::HilConfig;
use crate::world::scene::ObjectKind;
use crate::world::SceneFileConfig;

/// A run-unique iceoryx2 prefix (≤ 64 characters of `[A-Za-z0-9_.-]`).
pub fn ipc_prefix(name: &str) -> String {
    let clean: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    let mut p = format!("lbrhil-{}-{clean}", std::process::id());
    p.truncate(64);
    p.trim_end_matches('-').to_string()
}

/// A loopback UDP port that is free right now (bound and released; the small race with other
/// processes is acceptable on a test host).
pub(crate) fn free_udp_port() -> Result<u16, RigError> {
    let s = UdpSocket::bind("127.0.0.1:0").map_err(RigError::NoUdpPort)?;
    s.local_addr()
        .map(|a| a.port())
        .map_err(RigError::NoUdpPort)
}

pub(crate) fn read_table(path: &Path) -> Result<toml::Table, RigError> {
    let text = std::fs::read_to_string(path).map_err(RigError::io(path))?;
    text.parse::<toml::Table>()
        .map_err(|source| RigError::Toml {
            path: path.to_path_buf(),
            source,
        })
}

fn sub_table<'a>(t: &'a mut toml::Table, key: &str) -> Result<&'a mut toml::Table, RigError> {
    let v = t
        .entry(key.to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    v.as_table_mut()
        .ok_or_else(|| RigError::Config(format!("`{key}` must be a table")))
}

pub(crate) fn floats(v: Option<&toml::Value>) -> Option<Vec<f64>> {
    v?.as_array()?
        .iter()
        .map(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64)))
        .collect()
}

/// The run's configuration files and what the rig needs from them.
pub(crate) struct RunConfigs {
    pub(crate) controller_toml: PathBuf,
    pub(crate) planner_toml: PathBuf,
    /// TCP in the flange frame (the planner's `[tcp]`).
    pub(crate) flange_t_tcp: Isometry3<f64>,
    /// The planner's re-target distance in m (`task.retarget_position_m`): a target step at
    /// least this large during the approach is one closed-loop replan.
    pub(crate) retarget_m: f64,
}

/// The place a run's planner puts `object` at (object origin, m, base frame): the scene's place
/// box, 2 cm above its floor — released, not pressed into it (a wrist that sags under the load
/// brings the object lower than planned).
pub fn run_place_m(scene: &SceneFileConfig, object: ObjectKind) -> [f64; 3] {
    let [cx, cy, cz] = scene.scene.place.center_m;
    [cx, cy, cz + 0.5 * object.spec().size_m[2] + 0.02]
}

/// The grasp height above the object origin (m) a run's planner gets for `object`. It comes
/// from the object's model (FoundationPose needs the CAD model anyway; its grasp annotation
/// travels with it). The planner has no per-object horizontal grasp offset, so that part of the
/// grasp frame stays unknown to it.
pub fn run_grasp_height_m(object: ObjectKind) -> f64 {
    object.spec().grasp.offset_m[2]
}

fn vec3(v: [f64; 3]) -> toml::Value {
    toml::Value::Array(v.iter().map(|x| toml::Value::from(*x)).collect())
}

/// A scene with a post: the post (capsule) and the place box's four walls (thin boxes) as the
/// planner's `[[obstacles]]`, and the object as the planner's held-object sphere (its bounding
/// sphere about its centre, seen from the TCP: the planner's collision model of what it carries).
fn add_obstacles(plan: &mut toml::Table, scene: &SceneFileConfig, object: ObjectKind) {
    let mut list = Vec::new();
    let mut entry = |name: &str, kind: &str, fields: Vec<(&str, toml::Value)>| {
        let mut t = toml::Table::new();
        t.insert("name".into(), name.into());
        t.insert("kind".into(), kind.into());
        for (k, v) in fields {
            t.insert(k.into(), v);
        }
        list.push(toml::Value::Table(t));
    };
    let s = &scene.scene;
    if let Some(post) = &s.post {
        let [x, y] = post.xy_m;
        let z = s.table.top_z_m;
        entry(
            "post",
            "capsule",
            vec![
                ("a_m", vec3([x, y, z])),
                ("b_m", vec3([x, y, z + post.height_m])),
                ("radius_m", post.radius_m.into()),
            ],
        );
    }
    let [cx, cy, cz] = s.place.center_m;
    let [hx, hy] = s.place.half_extent_m;
    let (wall, hz) = (0.005, 0.5 * s.place.wall_height_m);
    for (name, c, h) in [
        (
            "box wall -x",
            [cx - hx - wall, cy, cz + hz],
            [wall, hy + 2.0 * wall, hz],
        ),
        (
            "box wall +x",
            [cx + hx + wall, cy, cz + hz],
            [wall, hy + 2.0 * wall, hz],
        ),
        ("box wall -y", [cx, cy - hy - wall, cz + hz], [hx, wall, hz]),
        ("box wall +y", [cx, cy + hy + wall, cz + hz], [hx, wall, hz]),
    ] {
        if hz > 0.0 {
            entry(
                name,
                "box",
                vec![("center_m", vec3(c)), ("half_extent_m", vec3(h))],
            );
        }
    }
    plan.insert("obstacles".into(), toml::Value::Array(list));
    let spec = object.spec();
    let [sx, sy, sz] = spec.size_m;
    let [ox, oy, oz] = spec.grasp.offset_m;
    if let Ok(c) = sub_table(plan, "collision") {
        // The object's centre lies `oz` beyond the TCP along the tool axis (top-down grasp) and
        // `(ox, oy)` across it.
        let radius = 0.5 * (sx * sx + sy * sy + sz * sz).sqrt() + ox.hypot(oy);
        c.insert("held_object_radius_m".into(), radius.into());
        c.insert("held_object_drop_m".into(), oz.into());
    }
}

/// Writes the run's `controller.toml` and `planner.toml` into `dir`.
pub(crate) fn write_run_configs(
    paths: &RigPaths,
    dir: &Path,
    prefix: &str,
    scene: &SceneFileConfig,
    object: ObjectKind,
) -> Result<RunConfigs, RigError> {
    // Controller: the shipped file (all keys optional) with the run's prefix.
    let shipped = paths.config_dir.join("controller.toml");
    let mut ctrl = if shipped.is_file() {
        read_table(&shipped)?
    } else {
        toml::Table::new()
    };
    sub_table(&mut ctrl, "ipc")?.insert("prefix".into(), prefix.into());
    let controller_toml = dir.join("controller.toml");
    report::write_atomic(&controller_toml, ctrl.to_string().as_bytes())?;

    // Planner: prefix, and the place box of this scene as the default place (object origin
    // just above the box floor, so the release height is within the box's drop tolerance).
    let mut plan = read_table(&paths.config_dir.join("planner.toml"))?;
    plan.insert("prefix".into(), prefix.into());
    let default_place = plan
        .get("default_place")
        .and_then(toml::Value::as_str)
        .ok_or_else(|| RigError::Config("planner.toml: `default_place` missing".into()))?
        .to_string();
    let [cx, cy, z] = run_place_m(scene, object);
    let places = sub_table(&mut plan, "places")?;
    let place = sub_table(places, &default_place)?;
    place.insert(
        "position".into(),
        toml::Value::Array(vec![cx.into(), cy.into(), z.into()]),
    );
    place.insert("yaw".into(), 0.0.into());
    let grasp_z = run_grasp_height_m(object);
    sub_table(&mut plan, "task")?.insert("grasp_height_m".into(), grasp_z.into());
    if scene.scene.post.is_some() {
        add_obstacles(&mut plan, scene, object);
    }
    let tcp = plan.get("tcp").and_then(toml::Value::as_table);
    let pos = floats(tcp.and_then(|t| t.get("position"))).unwrap_or(vec![0.0, 0.0, 0.15]);
    let yaw = tcp
        .and_then(|t| t.get("yaw"))
        .and_then(toml::Value::as_float)
        .unwrap_or(0.0);
    let [px, py, pz] = <[f64; 3]>::try_from(pos.as_slice())
        .map_err(|_| RigError::Config("planner.toml: tcp.position needs 3 numbers".into()))?;
    let retarget_m = plan
        .get("task")
        .and_then(|t| t.get("retarget_position_m"))
        .and_then(toml::Value::as_float)
        .unwrap_or(0.01);
    let planner_toml = dir.join("planner.toml");
    report::write_atomic(&planner_toml, plan.to_string().as_bytes())?;
    Ok(RunConfigs {
        controller_toml,
        planner_toml,
        flange_t_tcp: Isometry3::from_parts(
            Translation3::new(px, py, pz),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        ),
        retarget_m,
    })
}

/// Mock robot settings of a run: the shipped `[mock_fri]` on free loopback ports, overlay
/// started by the rig, recorder without bytes (latencies only).
pub(crate) fn robot_config(
    paths: &RigPaths,
    controller_port: u16,
    quality_window_ms: Option<u32>,
    plant: Option<crate::robot::plant::PlantKind>,
) -> Result<HilConfig, RigError> {
    let p = paths.config_dir.join("hil.toml");
    let mut cfg = if p.is_file() {
        let text = std::fs::read_to_string(&p).map_err(RigError::io(&p))?;
        HilConfig::from_toml(&text).map_err(|e| match e {
            HilConfigError::Parse(source) => RigError::Toml {
                path: p.clone(),
                source,
            },
            HilConfigError::Invalid(source) => RigError::RobotConfig {
                path: p.clone(),
                source,
            },
        })?
    } else {
        HilConfig::default()
    };
    let m = &mut cfg.mock_fri;
    m.listen = "127.0.0.1:0".into();
    m.client = format!("127.0.0.1:{controller_port}");
    m.session.auto_overlay_after_ms = None;
    m.recorder.keep_bytes = false;
    m.recorder.capacity = 200_000;
    if let Some(w) = quality_window_ms {
        m.quality.window_ms = w;
    }
    if let Some(p) = plant {
        m.dynamics.plant = p;
    }
    m.validate()?;
    Ok(cfg)
}
