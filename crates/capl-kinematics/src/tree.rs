//! Every joint of a URDF as a transform from its parent link to its child link: what a
//! robot-state publisher computes for `/tf` and `/tf_static`, for a viewer to draw each link
//! (a [`SerialChain`](crate::SerialChain) keeps only the movable joints between two links).

use std::collections::{HashMap, HashSet};

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::chain::{check_urdf_text, iso};
use crate::error::{KinematicsError, Result};

/// How a joint of a [`LinkTree`] moves.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    /// Never (fixed, and the floating and planar joints a tree draws at their origin).
    Fixed,
    /// Rotation about the unit axis (revolute, continuous).
    Rotation(Unit<Vector3<f64>>),
    /// Translation along the unit axis.
    Translation(Unit<Vector3<f64>>),
}

/// One joint of a [`LinkTree`].
#[derive(Debug, Clone)]
struct TreeJoint {
    name: String,
    parent: String,
    child: String,
    origin: Isometry3<f64>,
    motion: Motion,
    /// `(mimicked joint's index, multiplier, offset)`.
    mimic: Option<(usize, f64, f64)>,
}

/// The links and joints of a URDF as a tree: each joint the pose of its child link in its
/// parent link at a joint value. Immutable; [`TreeBinding`] maps a recording's joint order
/// onto it.
#[derive(Debug, Clone)]
pub struct LinkTree {
    robot: String,
    root: String,
    joints: Vec<TreeJoint>,
}

/// Which value of a joint-state vector moves each joint of a [`LinkTree`] (from
/// [`LinkTree::bind`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TreeBinding {
    /// Per tree joint: the index in the joint-state vector, `None` when it does not move.
    index: Vec<Option<usize>>,
    /// Movable joints of the tree that the names do not give (drawn at zero).
    pub missing: Vec<String>,
}

/// One transform of a [`LinkTree`]: the pose of `child` in `parent`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkTransform<'a> {
    /// Parent link.
    pub parent: &'a str,
    /// Child link.
    pub child: &'a str,
    /// Pose of the child link's frame in the parent link's frame.
    pub pose: Isometry3<f64>,
}

impl LinkTree {
    /// The tree of a URDF document.
    ///
    /// # Errors
    /// [`KinematicsError::UrdfParse`]; as [`LinkTree::from_robot`].
    pub fn from_urdf_str(urdf: &str) -> Result<Self> {
        check_urdf_text(urdf).map_err(|message| KinematicsError::UrdfParse { message })?;
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| KinematicsError::UrdfParse {
            message: e.to_string(),
        })?;
        Self::from_robot(&robot)
    }

    /// The tree of a parsed URDF. Floating and planar joints are drawn at their origin (their
    /// state is not a joint value); a mimic joint follows its mimicked joint.
    ///
    /// # Errors
    /// [`KinematicsError::DuplicateName`] for a link that is the child of two joints,
    /// [`KinematicsError::NonFiniteUrdf`], [`KinematicsError::ZeroAxis`],
    /// [`KinematicsError::LinkNotFound`] for a joint naming a link the URDF lacks,
    /// [`KinematicsError::UrdfParse`] for a mimic naming no joint or a URDF with no single
    /// root link (a cycle, or several trees).
    pub fn from_robot(robot: &urdf_rs::Robot) -> Result<Self> {
        let links: HashSet<&str> = robot.links.iter().map(|l| l.name.as_str()).collect();
        let not_found = |link: &str| KinematicsError::LinkNotFound {
            link: link.to_owned(),
            robot: robot.name.clone(),
            available: robot
                .links
                .iter()
                .take(12)
                .map(|l| l.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        };
        let mut children = HashSet::new();
        let by_name: HashMap<&str, usize> = robot
            .joints
            .iter()
            .enumerate()
            .map(|(i, j)| (j.name.as_str(), i))
            .collect();
        let mut joints = Vec::with_capacity(robot.joints.len());
        for j in &robot.joints {
            for link in [&j.parent.link, &j.child.link] {
                if !links.contains(link.as_str()) {
                    return Err(not_found(link));
                }
            }
            if !children.insert(j.child.link.as_str()) {
                return Err(KinematicsError::DuplicateName {
                    robot: robot.name.clone(),
                    kind: "child link",
                    name: j.child.link.clone(),
                });
            }
            let (xyz, rpy) = (j.origin.xyz.0, j.origin.rpy.0);
            for (field, v) in [("origin xyz", xyz), ("origin rpy", rpy)] {
                if v.iter().any(|v| !v.is_finite()) {
                    return Err(KinematicsError::NonFiniteUrdf {
                        joint: j.name.clone(),
                        field,
                    });
                }
            }
            let axis = || {
                let a = j.axis.xyz.0;
                let v = Vector3::new(a[0], a[1], a[2]);
                match v.try_normalize(1e-12) {
                    Some(u) if u.iter().all(|x| x.is_finite()) => Ok(Unit::new_unchecked(u)),
                    _ => Err(KinematicsError::ZeroAxis {
                        joint: j.name.clone(),
                        axis: a,
                    }),
                }
            };
            let motion = match j.joint_type {
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    Motion::Rotation(axis()?)
                }
                urdf_rs::JointType::Prismatic => Motion::Translation(axis()?),
                _ => Motion::Fixed,
            };
            let mimic = match &j.mimic {
                Some(m) if motion != Motion::Fixed => {
                    let Some(&k) = by_name.get(m.joint.as_str()) else {
                        return Err(KinematicsError::UrdfParse {
                            message: format!(
                                "joint '{}' mimics '{}', which robot '{}' does not have",
                                j.name, m.joint, robot.name
                            ),
                        });
                    };
                    let (mult, off) = (m.multiplier.unwrap_or(1.0), m.offset.unwrap_or(0.0));
                    if !(mult.is_finite() && off.is_finite()) {
                        return Err(KinematicsError::NonFiniteUrdf {
                            joint: j.name.clone(),
                            field: "mimic",
                        });
                    }
                    Some((k, mult, off))
                }
                _ => None,
            };
            joints.push(TreeJoint {
                name: j.name.clone(),
                parent: j.parent.link.clone(),
                child: j.child.link.clone(),
                origin: iso(xyz, rpy),
                motion,
                mimic,
            });
        }
        let roots: Vec<&str> = robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|l| !children.contains(l))
            .collect();
        let [root] = roots[..] else {
            return Err(KinematicsError::UrdfParse {
                message: format!(
                    "robot '{}' has {} root links ({}): a URDF is one tree",
                    robot.name,
                    roots.len(),
                    roots.join(", ")
                ),
            });
        };
        Ok(Self {
            robot: robot.name.clone(),
            root: root.to_owned(),
            joints,
        })
    }

    /// The robot's name.
    pub fn robot_name(&self) -> &str {
        &self.robot
    }

    /// Every link: the root, then each joint's child in URDF order.
    pub fn links(&self) -> impl Iterator<Item = &str> {
        std::iter::once(self.root.as_str()).chain(self.joints.iter().map(|j| j.child.as_str()))
    }

    /// The root link (the parent of the tree).
    pub fn root(&self) -> &str {
        &self.root
    }

    /// Maps `joint_names` (a joint-state vector's order) onto the tree's joints. Names the tree
    /// lacks are ignored; movable joints the names lack are listed in
    /// [`TreeBinding::missing`] and drawn at zero.
    pub fn bind<S: AsRef<str>>(&self, joint_names: &[S]) -> TreeBinding {
        let at: HashMap<&str, usize> = joint_names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.as_ref(), i))
            .collect();
        let mut missing = Vec::new();
        let index = self
            .joints
            .iter()
            .map(|j| {
                if j.motion == Motion::Fixed {
                    return None;
                }
                let own = at.get(j.name.as_str()).copied();
                let via_mimic = j
                    .mimic
                    .and_then(|(k, _, _)| at.get(self.joints[k].name.as_str()).copied());
                if own.is_none() && via_mimic.is_none() {
                    missing.push(j.name.clone());
                }
                own.or(via_mimic)
            })
            .collect();
        TreeBinding { index, missing }
    }

    /// The joint's value at `q` under `binding` (a mimic joint's from its mimicked joint's
    /// value, unless `q` gives it directly).
    fn value(&self, i: usize, binding: &TreeBinding, q: &[f64]) -> Option<f64> {
        let j = &self.joints[i];
        let k = binding.index.get(i).copied().flatten()?;
        let v = *q.get(k)?;
        match j.mimic {
            Some((m, mult, off)) if binding.index.get(m).copied().flatten() == Some(k) => {
                Some(mult * v + off)
            }
            _ => Some(v),
        }
    }

    /// Calls `f` with the transform of every joint that `q` does not move under `binding`:
    /// fixed joints, and movable ones no joint value is bound to (at zero).
    pub fn for_each_fixed(&self, binding: &TreeBinding, mut f: impl FnMut(LinkTransform<'_>)) {
        for (i, j) in self.joints.iter().enumerate() {
            if binding.index.get(i).copied().flatten().is_none() {
                f(self.transform(j, 0.0));
            }
        }
    }

    /// Calls `f` with the transform of every joint that `q` moves under `binding`.
    ///
    /// # Errors
    /// [`KinematicsError::DofMismatch`] when `q` is shorter than the bound names,
    /// [`KinematicsError::NonFiniteJoint`] for a non-finite value of a bound joint.
    pub fn for_each_moving(
        &self,
        binding: &TreeBinding,
        q: &[f64],
        mut f: impl FnMut(LinkTransform<'_>),
    ) -> Result<()> {
        let needed = binding.index.iter().flatten().map(|k| k + 1).max();
        if let Some(n) = needed.filter(|&n| q.len() < n) {
            return Err(KinematicsError::DofMismatch {
                what: "joint positions",
                expected: n,
                found: q.len(),
                joints: format!("robot '{}'", self.robot),
            });
        }
        for (i, j) in self.joints.iter().enumerate() {
            if let Some(v) = self.value(i, binding, q) {
                if !v.is_finite() {
                    return Err(KinematicsError::NonFiniteJoint {
                        index: binding.index[i].unwrap_or(0),
                        joint: j.name.clone(),
                        value: v,
                    });
                }
                f(self.transform(j, v));
            }
        }
        Ok(())
    }

    fn transform<'a>(&'a self, j: &'a TreeJoint, v: f64) -> LinkTransform<'a> {
        let motion = match j.motion {
            Motion::Fixed => Isometry3::identity(),
            Motion::Rotation(a) => Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&a, v),
            ),
            Motion::Translation(a) => Isometry3::from_parts(
                Translation3::from(a.into_inner() * v),
                UnitQuaternion::identity(),
            ),
        };
        LinkTransform {
            parent: &j.parent,
            child: &j.child,
            pose: j.origin * motion,
        }
    }
}
