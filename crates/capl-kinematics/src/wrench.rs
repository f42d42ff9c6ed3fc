//! Wrenches (force and torque) and their change of reference point and frame (§7.1: from the
//! force/torque sensor to the contact point).

use nalgebra::{Isometry3, Vector3};

/// A wrench: force `f` (N) and torque `m` (N m) about a reference point, both expressed in one
/// frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wrench {
    /// Force.
    pub force: Vector3<f64>,
    /// Torque about the reference point.
    pub torque: Vector3<f64>,
}

impl Wrench {
    /// A wrench from force and torque.
    pub fn new(force: Vector3<f64>, torque: Vector3<f64>) -> Self {
        Self { force, torque }
    }

    /// A wrench from `[fx, fy, fz, mx, my, mz]` (force first, the ROS `WrenchStamped` order).
    pub fn from_array(w: [f64; 6]) -> Self {
        Self::new(
            Vector3::new(w[0], w[1], w[2]),
            Vector3::new(w[3], w[4], w[5]),
        )
    }

    /// `[fx, fy, fz, mx, my, mz]`.
    pub fn to_array(&self) -> [f64; 6] {
        [
            self.force.x,
            self.force.y,
            self.force.z,
            self.torque.x,
            self.torque.y,
            self.torque.z,
        ]
    }

    /// The same wrench about the point `r` (same frame, relative to the current reference
    /// point): `m' = m - r × f`.
    pub fn shifted(&self, r: &Vector3<f64>) -> Self {
        Self::new(self.force, self.torque - r.cross(&self.force))
    }

    /// The same physical wrench expressed in frame `B`, given the pose `a_to_b` of `B` in the
    /// current frame `A`: `f_B = Rᵀ f_A`, `m_B = Rᵀ (m_A - p × f_A)`, taking moments about
    /// `B`'s origin.
    pub fn in_frame(&self, a_to_b: &Isometry3<f64>) -> Self {
        let shifted = self.shifted(&a_to_b.translation.vector);
        let inv = a_to_b.rotation.inverse();
        Self::new(inv * shifted.force, inv * shifted.torque)
    }

    /// A sensor wrench moved to the contact point at distance `d_s` along the sensor's `z` axis
    /// (the tool axis), as in §7.1: same axes, moments about the contact point.
    pub fn sensor_to_contact(&self, d_s: f64) -> Self {
        self.shifted(&Vector3::new(0.0, 0.0, d_s))
    }

    /// `true` when all six components are finite.
    pub fn is_finite(&self) -> bool {
        self.force
            .iter()
            .chain(self.torque.iter())
            .all(|v| v.is_finite())
    }
}
