//! The wiping world: an arm, a surface, the sponge and the sensor, stepped together.

use capl_kinematics::Wrench;
use capl_kinematics::nalgebra::Vector3;

use crate::contact::{Contact, FtSensor, Sponge};
use crate::error::Result;
use crate::robot::{ClampReport, KinematicRobot};
use crate::surface::Surface;

/// An arm wiping a surface: each [`step`](Self::step) integrates the joint-velocity command,
/// evaluates the kinematics, the sponge contact (with the tool's twist `J u`) and the sensor.
/// Deterministic: the only randomness is the sensor's noise, from its seed.
#[derive(Debug)]
pub struct World {
    robot: KinematicRobot,
    surface: Box<dyn Surface>,
    sponge: Sponge,
    sensor: FtSensor,
    contact: Contact,
    reading: Wrench,
}

impl World {
    /// A world; the contact and reading are evaluated at the initial state.
    pub fn new(
        robot: KinematicRobot,
        surface: Box<dyn Surface>,
        sponge: Sponge,
        sensor: FtSensor,
    ) -> Self {
        let mut w = Self {
            robot,
            surface,
            sponge,
            sensor,
            contact: Contact::default(),
            reading: Wrench::default(),
        };
        w.sense();
        w
    }

    fn sense(&mut self) {
        let d = self.robot.data();
        let (v, w) = twist(d.jacobian(), self.robot.applied_velocity());
        self.contact = self.sponge.contact(
            self.surface.as_ref(),
            d.tool_position(),
            d.tool_rotation(),
            &v,
            &w,
        );
        self.reading = self.sensor.read_oriented(
            self.robot.time(),
            &self.contact.wrench_tool,
            d.tool_rotation(),
        );
    }

    /// One control period: apply `u` for `dt`, then contact and sensor. No allocation.
    ///
    /// # Errors
    /// The robot's step errors (NaN or wrong-length command, bad `dt`).
    pub fn step(&mut self, u: &[f64], dt: f64) -> Result<&ClampReport> {
        self.robot.step(u, dt)?;
        self.sense();
        Ok(self.robot.last_clamps())
    }

    /// The arm.
    pub fn robot(&self) -> &KinematicRobot {
        &self.robot
    }

    /// The arm, mutable (e.g. to reset its pose).
    pub fn robot_mut(&mut self) -> &mut KinematicRobot {
        &mut self.robot
    }

    /// The surface.
    pub fn surface(&self) -> &dyn Surface {
        self.surface.as_ref()
    }

    /// The true contact of the last step.
    pub fn contact(&self) -> &Contact {
        &self.contact
    }

    /// The sensor reading of the last step (sensor frame, moments about the sensor origin).
    pub fn reading(&self) -> &Wrench {
        &self.reading
    }

    /// The sensor.
    pub fn sensor(&self) -> &FtSensor {
        &self.sensor
    }
}

/// The tool twist `[v; ω] = J u`.
fn twist(j: &capl_kinematics::Matrix6xN, u: &[f64]) -> (Vector3<f64>, Vector3<f64>) {
    let (mut v, mut w) = (Vector3::zeros(), Vector3::zeros());
    for (c, &uc) in u.iter().enumerate() {
        for i in 0..3 {
            v[i] += j[(i, c)] * uc;
            w[i] += j[(i + 3, c)] * uc;
        }
    }
    (v, w)
}
