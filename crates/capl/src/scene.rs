//! What Foxglove's 3D panel (or RViz) draws of a demonstration or a run: the robot from its
//! URDF, every link's transform at every joint-state message (computed here by
//! capl-kinematics' [`LinkTree`], as a robot-state publisher would), and markers — the
//! surface, the tool's path, the wiped loop, the learnt constraint's normal at the tool and
//! the measured force. [`RobotScene`] is the [`Scene`] that capl-dataset's writer stamps and
//! writes (topics in [`capl_dataset::scene`]).

use std::collections::BTreeMap;

use capl_constraint::{ConstraintRegressor, PlanarNormals};
use capl_control::Mode;
use capl_dataset::ros2::{
    ColorRgba, Header, Marker, Pose, Quaternion, Transform, TransformStamped, Vector3 as Vec3Msg,
    marker,
};
use capl_dataset::scene::Scene;
use capl_dataset::{Dataset, Demonstration};
use capl_kinematics::nalgebra::{Isometry3, Vector3};
use capl_kinematics::{ChainData, LinkTree, SerialChain, TreeBinding};
use capl_policy::LearnedPolicy;
use capl_sim::{Plane, Surface};

use crate::error::Result;
use crate::pipeline::plane_basis;
use crate::pipeline::{LoopFit, RunLog};

/// The frame of a chain's tool when it is not a URDF link (a tool transform set after the
/// tip): a child of the tip link.
pub const TOOL_FRAME: &str = "capl_tool";

/// Most points of a drawn path: longer demonstrations are drawn through every k-th sample.
pub const PATH_POINTS: usize = 20_000;

/// Metres of arrow per newton of measured force.
pub const FORCE_ARROW_M_PER_N: f64 = 0.01;

/// Length of the drawn normal (m).
pub const NORMAL_ARROW_M: f64 = 0.15;

/// Colours of the markers.
mod colour {
    use capl_dataset::ros2::ColorRgba;
    pub(super) const SURFACE: ColorRgba = ColorRgba {
        r: 0.55,
        g: 0.6,
        b: 0.7,
        a: 0.6,
    };
    pub(super) const PATH: ColorRgba = ColorRgba {
        r: 0.2,
        g: 0.45,
        b: 0.95,
        a: 1.0,
    };
    pub(super) const LOOP: ColorRgba = ColorRgba {
        r: 0.95,
        g: 0.55,
        b: 0.1,
        a: 1.0,
    };
    pub(super) const NORMAL: ColorRgba = ColorRgba {
        r: 0.1,
        g: 0.75,
        b: 0.3,
        a: 1.0,
    };
    pub(super) const FORCE: ColorRgba = ColorRgba {
        r: 0.9,
        g: 0.15,
        b: 0.15,
        a: 1.0,
    };
}

fn point(p: &Vector3<f64>) -> Vec3Msg {
    Vec3Msg {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

fn transform_msg(pose: &Isometry3<f64>) -> Transform {
    let t = pose.translation.vector;
    let r = pose.rotation.coords;
    Transform {
        translation: point(&t),
        rotation: Quaternion {
            x: r.x,
            y: r.y,
            z: r.z,
            w: r.w,
        },
    }
}

fn stamped(parent: &str, child: &str, pose: &Isometry3<f64>) -> TransformStamped {
    TransformStamped {
        header: Header {
            frame_id: parent.to_owned(),
            ..Header::default()
        },
        child_frame_id: child.to_owned(),
        transform: transform_msg(pose),
    }
}

/// A marker of `kind` in `frame`, named `ns`/`id`, with scale `(x, y, z)` and `color`; the
/// writer stamps it.
pub fn marker(
    frame: &str,
    ns: &str,
    id: i32,
    kind: i32,
    scale: [f64; 3],
    color: ColorRgba,
) -> Marker {
    Marker {
        header: Header {
            frame_id: frame.to_owned(),
            ..Header::default()
        },
        ns: ns.to_owned(),
        id,
        kind,
        action: marker::ADD,
        pose: Pose::default(),
        scale: Vec3Msg {
            x: scale[0],
            y: scale[1],
            z: scale[2],
        },
        color,
        ..Marker::default()
    }
}

/// A polyline through `points` in `frame` (line width 5 mm).
pub fn line_strip(frame: &str, ns: &str, points: &[[f64; 3]], color: ColorRgba) -> Marker {
    let mut m = marker(frame, ns, 0, marker::LINE_STRIP, [0.005, 0.0, 0.0], color);
    m.points = points
        .iter()
        .map(|p| Vec3Msg {
            x: p[0],
            y: p[1],
            z: p[2],
        })
        .collect();
    m
}

/// The circle of `fit` as a closed polyline of 181 points, in `frame`.
pub fn loop_marker(frame: &str, fit: &LoopFit) -> Marker {
    let n = Vector3::from(fit.normal);
    let (e1, e2) = plane_basis(&n);
    let c = Vector3::from(fit.centre);
    let points: Vec<[f64; 3]> = (0..=180)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 180.0;
            (c + fit.radius * (a.cos() * e1 + a.sin() * e2)).into()
        })
        .collect();
    let mut m = line_strip(frame, "wiped loop", &points, colour::LOOP);
    m.text = format!("wiped loop, radius {:.4} m", fit.radius);
    m
}

/// A patch of `surface` around the point of it closest to `centre`, `2 half_size` wide, as
/// a triangle list in `frame`: a grid in the tangent plane there, each point moved to its
/// closest point on the surface.
pub fn surface_marker(
    frame: &str,
    surface: &dyn Surface,
    centre: [f64; 3],
    half_size: f64,
) -> Marker {
    const N: usize = 24;
    let sp = surface.closest(&Vector3::from(centre));
    let n = sp.normal;
    let (e1, e2) = plane_basis(&n);
    let grid: Vec<Vector3<f64>> = (0..=N)
        .flat_map(|i| (0..=N).map(move |j| (i, j)))
        .map(|(i, j)| {
            let a = half_size * (2.0 * i as f64 / N as f64 - 1.0);
            let b = half_size * (2.0 * j as f64 / N as f64 - 1.0);
            surface.closest(&(sp.point + a * e1 + b * e2)).point
        })
        .collect();
    let at = |i: usize, j: usize| point(&grid[i * (N + 1) + j]);
    let mut m = marker(
        frame,
        "surface",
        0,
        marker::TRIANGLE_LIST,
        [1.0, 1.0, 1.0],
        colour::SURFACE,
    );
    for i in 0..N {
        for j in 0..N {
            m.points.extend([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
            m.points.extend([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
        }
    }
    m.text = surface.describe();
    m
}

/// A demonstration's joint order mapped onto a chain's: `index[k]` is the demonstration's
/// index of chain joint `k`.
fn chain_order(chain: &SerialChain, d: &Demonstration) -> std::result::Result<Vec<usize>, String> {
    chain
        .joint_names()
        .map(|name| {
            d.joint_names()
                .iter()
                .position(|n| n == name)
                .ok_or_else(|| {
                    format!(
                        "the demonstration has no joint '{name}' of the chain (it has {})",
                        d.joint_names().join(", ")
                    )
                })
        })
        .collect()
}

/// Per demonstration: what [`RobotScene::start`] worked out.
#[derive(Debug, Clone)]
struct DemoScene {
    binding: TreeBinding,
    order: Vec<usize>,
    /// The wrench frame when it is a frame of the tree (the force arrow is drawn in it).
    force_frame: Option<String>,
}

/// A robot's [`Scene`]: its URDF on `/robot_description`, every joint of the URDF on `/tf`
/// (moving) and `/tf_static` (fixed), the tool's path through each demonstration, and the
/// markers given with [`with_markers`](Self::with_markers), the learnt normal
/// ([`with_normal`](Self::with_normal)) and the measured force at every sample.
#[derive(Debug, Clone)]
pub struct RobotScene {
    urdf: String,
    tree: LinkTree,
    chain: SerialChain,
    data: ChainData,
    q: Vec<f64>,
    extra: BTreeMap<usize, Vec<Marker>>,
    normal: Option<Vector3<f64>>,
    demos: Vec<Option<DemoScene>>,
    links: std::collections::HashSet<String>,
    /// Per sample of demonstration 0: a run's mode, normal force (N), misalignment (deg).
    status: Vec<(Mode, f64, f64)>,
}

impl RobotScene {
    /// The scene of `chain`, a chain of the robot `urdf` describes.
    ///
    /// # Errors
    /// Kinematic errors of the URDF (see [`LinkTree::from_urdf_str`]);
    /// [`crate::PipelineError::Invalid`] when the chain's base or tip is not a link of the URDF.
    pub fn new(urdf: &str, chain: &SerialChain) -> Result<Self> {
        let tree = LinkTree::from_urdf_str(urdf)?;
        let links: std::collections::HashSet<String> = tree.links().map(str::to_owned).collect();
        for link in [chain.base_link(), chain.tip_link()] {
            if !links.contains(link) {
                return Err(crate::PipelineError::Invalid(format!(
                    "link '{link}' of the chain is not a link of robot '{}': give the URDF the \
                     chain was loaded from",
                    tree.robot_name()
                )));
            }
        }
        Ok(Self {
            urdf: urdf.to_owned(),
            tree,
            chain: chain.clone(),
            data: chain.data(),
            q: vec![0.0; chain.dof()],
            extra: BTreeMap::new(),
            normal: None,
            demos: Vec::new(),
            links,
            status: Vec::new(),
        })
    }

    /// Adds markers of what does not move to demonstration `demo`'s scene (a surface, a loop).
    pub fn with_markers(mut self, demo: usize, markers: Vec<Marker>) -> Self {
        self.extra.entry(demo).or_default().extend(markers);
        self
    }

    /// Draws `normal` (world, the chain's base frame) at the tool at every sample, pointing
    /// out of the surface (against the tool's `z`): a learnt constraint's normal.
    pub fn with_normal(mut self, normal: [f64; 3]) -> Self {
        self.normal = Vector3::from(normal).try_normalize(1e-12);
        self
    }
}

/// FK of sample `t` of `d` (joints in the demonstration's order, `order` mapping them onto
/// the chain's) into `data`.
fn tool_at(
    chain: &SerialChain,
    data: &mut ChainData,
    q_chain: &mut [f64],
    d: &Demonstration,
    order: &[usize],
    t: usize,
) -> std::result::Result<(), String> {
    let n = d.dof();
    let q = &d.q()[t * n..(t + 1) * n];
    for (dst, &k) in q_chain.iter_mut().zip(order) {
        *dst = q[k];
    }
    chain
        .forward_kinematics(q_chain, data)
        .map_err(|e| e.to_string())
}

impl Scene for RobotScene {
    fn robot_description(&self) -> Option<&str> {
        Some(&self.urdf)
    }

    fn root_frame(&self) -> &str {
        self.tree.root()
    }

    fn start(
        &mut self,
        demo: usize,
        d: &Demonstration,
        tf_static: &mut Vec<TransformStamped>,
        markers: &mut Vec<Marker>,
    ) -> std::result::Result<(), String> {
        let binding = self.tree.bind(d.joint_names());
        self.tree.for_each_fixed(&binding, |x| {
            tf_static.push(stamped(x.parent, x.child, &x.pose))
        });
        let tool = *self.chain.tool();
        if tool != Isometry3::identity() {
            tf_static.push(stamped(self.chain.tip_link(), TOOL_FRAME, &tool));
        }
        let order = chain_order(&self.chain, d)?;
        let step = d.len().div_ceil(PATH_POINTS).max(1);
        let mut path = Vec::with_capacity(d.len() / step + 1);
        for t in (0..d.len()).step_by(step) {
            tool_at(&self.chain, &mut self.data, &mut self.q, d, &order, t)?;
            path.push((*self.data.tool_position()).into());
        }
        let base = self.chain.base_link().to_owned();
        let mut m = line_strip(&base, "tool path", &path, colour::PATH);
        m.text = format!("tool path of '{}'", d.name());
        markers.push(m);
        markers.extend(self.extra.get(&demo).into_iter().flatten().cloned());
        let force_frame = d
            .wrench()
            .map(|w| w.frame.clone())
            .filter(|f| self.links.contains(f));
        if self.demos.len() <= demo {
            self.demos.resize(demo + 1, None);
        }
        self.demos[demo] = Some(DemoScene {
            binding,
            order,
            force_frame,
        });
        Ok(())
    }

    fn sample(
        &mut self,
        demo: usize,
        d: &Demonstration,
        t: usize,
        tf: &mut Vec<TransformStamped>,
        tool_markers: &mut Vec<Marker>,
    ) -> std::result::Result<(), String> {
        let Some(Some(scene)) = self.demos.get(demo) else {
            return Err(format!("demonstration {demo} was not started"));
        };
        let n = d.dof();
        let q = &d.q()[t * n..(t + 1) * n];
        self.tree
            .for_each_moving(&scene.binding, q, |x| {
                tf.push(stamped(x.parent, x.child, &x.pose));
            })
            .map_err(|e| e.to_string())?;
        if let (Some(frame), Some(w)) = (&scene.force_frame, d.wrench()) {
            let f = &w.data[6 * t..6 * t + 3];
            let mut m = marker(
                frame,
                "measured force",
                0,
                marker::ARROW,
                [0.008, 0.016, 0.02],
                colour::FORCE,
            );
            m.points = vec![
                Vec3Msg::default(),
                Vec3Msg {
                    x: f[0] * FORCE_ARROW_M_PER_N,
                    y: f[1] * FORCE_ARROW_M_PER_N,
                    z: f[2] * FORCE_ARROW_M_PER_N,
                },
            ];
            tool_markers.push(m);
        }
        if let Some(normal) = self.normal {
            tool_at(&self.chain, &mut self.data, &mut self.q, d, &scene.order, t)?;
            let p = *self.data.tool_position();
            let out = if normal.dot(&self.data.z_t()) > 0.0 {
                -normal
            } else {
                normal
            };
            let mut m = marker(
                self.chain.base_link(),
                "learnt normal",
                0,
                marker::ARROW,
                [0.008, 0.016, 0.02],
                colour::NORMAL,
            );
            m.points = vec![point(&p), point(&(p + NORMAL_ARROW_M * out))];
            tool_markers.push(m);
        }
        Ok(())
    }

    fn status(&mut self, demo: usize, t: usize) -> Option<serde_json::Value> {
        let &(mode, force, misalignment) = self.status.get(t).filter(|_| demo == 0)?;
        Some(serde_json::json!({
            "mode": format!("{mode:?}"),
            "mode_index": mode as u8,
            "normal_force_n": force,
            "misalignment_deg": misalignment,
        }))
    }
}

/// The surface normal (world) a model's learnt constraint implies: the position row's
/// normal of a planar-surface constraint ([`PlanarNormals`]), `None` for other constraints
/// (a constant one, or locally weighted models, whose normal varies over the state).
///
/// # Errors
/// The model's robot or parameters do not fit `chain`.
pub fn learnt_normal(model: &LearnedPolicy, chain: &SerialChain) -> Result<Option<[f64; 3]>> {
    let cm = model.constraint_model(chain)?;
    if !cm.regressor().is_planar_surface() {
        return Ok(None);
    }
    Ok(Some(PlanarNormals::of(cm.w_a())?.position))
}

impl RobotScene {
    /// The scene of a closed-loop run on `surface`: a patch of the surface around where the
    /// tool went, the wiped loop, (with `normal`) the learnt normal at the tool, and per
    /// logged sample the controller's mode, the true normal force and the misalignment on
    /// `/capl/status`.
    ///
    /// # Errors
    /// As [`RobotScene::new`].
    pub fn for_run(
        urdf: &str,
        chain: &SerialChain,
        log: &RunLog,
        surface: &dyn Surface,
        normal: Option<[f64; 3]>,
    ) -> Result<Self> {
        let base = chain.base_link();
        let mut markers = Vec::new();
        let path = log.path_after(0.0);
        let path = if path.is_empty() {
            &log.tool[..]
        } else {
            &path[..]
        };
        if !path.is_empty() {
            let count = path.len() as f64;
            let centre = path
                .iter()
                .fold(Vector3::zeros(), |a, p| a + Vector3::from(*p) / count);
            let reach = path
                .iter()
                .map(|p| (Vector3::from(*p) - centre).norm())
                .fold(0.0, f64::max);
            markers.push(surface_marker(
                base,
                surface,
                centre.into(),
                (reach + 0.1).max(0.15),
            ));
        }
        if let Some(fit) = log.wiped_loop() {
            markers.push(loop_marker(base, &fit));
        }
        let mut scene = Self::new(urdf, chain)?.with_markers(0, markers);
        scene.status = log
            .mode
            .iter()
            .zip(&log.force)
            .zip(&log.misalignment_deg)
            .map(|((m, f), a)| (*m, *f, *a))
            .collect();
        Ok(match normal {
            Some(n) => scene.with_normal(n),
            None => scene,
        })
    }
}

/// A patch of `surface` covering `path` (its centroid, out to its farthest point and 0.1 m
/// more, at least 0.15 m); `None` for an empty path.
fn patch_under(frame: &str, surface: &dyn Surface, path: &[[f64; 3]]) -> Option<Marker> {
    if path.is_empty() {
        return None;
    }
    let count = path.len() as f64;
    let centre = path
        .iter()
        .fold(Vector3::zeros(), |a, p| a + Vector3::from(*p) / count);
    let reach = path
        .iter()
        .map(|p| (Vector3::from(*p) - centre).norm())
        .fold(0.0, f64::max);
    Some(surface_marker(
        frame,
        surface,
        centre.into(),
        (reach + 0.1).max(0.15),
    ))
}

impl RobotScene {
    /// The scene of a dataset of `chain`'s robot: with, for every annotation whose ground
    /// truth names a plane (`plane_normal` and `plane_point`, as capl-sim's generators write
    /// them), a patch of that plane under the tool's path during the annotation.
    ///
    /// # Errors
    /// As [`RobotScene::new`]; a demonstration without the chain's joints.
    pub fn for_dataset(urdf: &str, chain: &SerialChain, dataset: &Dataset) -> Result<Self> {
        let mut scene = Self::new(urdf, chain)?;
        let base = chain.base_link().to_owned();
        for (i, d) in dataset.demonstrations.iter().enumerate() {
            let order = chain_order(chain, d).map_err(crate::PipelineError::Invalid)?;
            let mut markers = Vec::new();
            for (k, a) in d.annotations().iter().enumerate() {
                let (Some(n), Some(p)) = (a.truth.get("plane_normal"), a.truth.get("plane_point"))
                else {
                    continue;
                };
                let (&[nx, ny, nz], &[px, py, pz]) = (&n[..], &p[..]) else {
                    continue;
                };
                let Ok(plane) = Plane::new([px, py, pz], [nx, ny, nz]) else {
                    continue;
                };
                let t0 = d.stamps_ns().first().copied().unwrap_or(0);
                let (from, to) = (t0 as f64 + a.start_s * 1e9, t0 as f64 + a.end_s * 1e9);
                let mut path = Vec::new();
                for (t, &stamp) in d.stamps_ns().iter().enumerate() {
                    if (from..=to).contains(&(stamp as f64)) {
                        tool_at(chain, &mut scene.data, &mut scene.q, d, &order, t)
                            .map_err(crate::PipelineError::Invalid)?;
                        path.push((*scene.data.tool_position()).into());
                    }
                }
                if let Some(mut m) = patch_under(&base, &plane, &path) {
                    m.ns = format!("surface: {}", a.label);
                    m.id = k as i32;
                    markers.push(m);
                }
            }
            scene = scene.with_markers(i, markers);
        }
        Ok(scene)
    }
}

/// Writes a closed-loop run of `model` on `surface` to `path` (atomically) as a capl dataset
/// of one demonstration with its scene ([`RobotScene::for_run`]): what `capl simulate -o`
/// and Python's `simulate(output=...)` write. `generator` says what made it.
///
/// # Errors
/// Dataset, kinematic or model errors, naming the file.
pub fn write_run(
    path: &std::path::Path,
    robot: &crate::pipeline::robots::Robot,
    model: &LearnedPolicy,
    log: &RunLog,
    surface: &dyn Surface,
    generator: &str,
    seed: u64,
) -> Result<()> {
    let chain = &robot.chain;
    let demo = log.to_demonstration(&format!("run on {}", surface.describe()), chain)?;
    let mut meta = capl_dataset::DatasetMetadata::new(chain.robot_name());
    meta.urdf_file = Some(robot.info.urdf_file.clone());
    meta.urdf_sha256 = Some(robot.info.urdf_sha256.clone());
    meta.generator = Some(generator.to_owned());
    meta.seed = Some(seed);
    let normal = learnt_normal(model, chain)?;
    let mut scene = RobotScene::for_run(&robot.urdf, chain, log, surface, normal)?;
    capl_dataset::write_dataset_with_scene(
        path,
        &Dataset {
            metadata: meta,
            demonstrations: vec![demo],
        },
        &mut scene,
    )?;
    Ok(())
}
